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

// A 2-D array read back (np.save of a matrix, or WriteNpy's): rows x cols values in C order.
template <typename T>
struct NpyArray {
  int64_t rows = 0, cols = 0;
  std::vector<T> data;
};
using NpyMatrix = NpyArray<float>;
// Reads format 1.0 / 2.0, dtype NpyDtype<T>() exactly, C order, two dimensions (or one: n values
// read as n x 1); anything else (or a truncated file) is a one-line std::runtime_error naming the
// file. T is one of WriteNpy's types.
template <typename T>
NpyArray<T> ReadNpy(const std::string& path);
// float32, the datasets' observations and actions.
inline NpyMatrix ReadNpyMatrix(const std::string& path) { return ReadNpy<float>(path); }

// The header alone (tests and readers of the format): magic, version, padded dict.
std::string NpyHeader(const char* dtype, const std::vector<int64_t>& shape);

}  // namespace critiq
