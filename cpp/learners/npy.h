// NumPy .npy files (format 1.0: magic, a little-endian header dict, C-order data), so that
// Python reads traces and datasets with np.load(path, mmap_mode="r"), no parsing.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace critiq {

// The dtype string of T ("<f4", "<f8", "<i4", "<i8", "|u1").
template <typename T>
const char* NpyDtype();

// Writes shape-many values from `data` (C order) to `path` atomically. Throws on failure.
template <typename T>
void WriteNpy(const std::string& path, const T* data, const std::vector<int64_t>& shape);

// A 2-D float32 array read back (np.save of a float32 matrix, or WriteNpy's): rows x cols
// values in C order.
struct NpyMatrix {
  int64_t rows = 0, cols = 0;
  std::vector<float> data;
};
// Reads format 1.0 / 2.0, dtype '<f4', C order, two dimensions (or one: n values read as n x 1);
// anything else (or a truncated file) is a one-line std::runtime_error naming the file.
NpyMatrix ReadNpyMatrix(const std::string& path);

// The header alone (tests and readers of the format): magic, version, padded dict.
std::string NpyHeader(const char* dtype, const std::vector<int64_t>& shape);

}  // namespace critiq
