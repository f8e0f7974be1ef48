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

// The header alone (tests and readers of the format): magic, version, padded dict.
std::string NpyHeader(const char* dtype, const std::vector<int64_t>& shape);

}  // namespace critiq
