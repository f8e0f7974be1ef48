#include "npy.h"

#include <stdexcept>

#include "run_io.h"

namespace critiq {

template <> const char* NpyDtype<float>() { return "<f4"; }
template <> const char* NpyDtype<double>() { return "<f8"; }
template <> const char* NpyDtype<int32_t>() { return "<i4"; }
template <> const char* NpyDtype<int64_t>() { return "<i8"; }
template <> const char* NpyDtype<uint8_t>() { return "|u1"; }

std::string NpyHeader(const char* dtype, const std::vector<int64_t>& shape) {
  std::string dims;
  for (size_t i = 0; i < shape.size(); ++i) dims += (i ? ", " : "") + std::to_string(shape[i]);
  if (shape.size() == 1) dims += ",";  // "(3,)", as Python writes a 1-tuple
  std::string dict = std::string("{'descr': '") + dtype + "', 'fortran_order': False, 'shape': (" + dims + "), }";
  // magic (6) + version (2) + length (2) + dict + padding + '\n', a multiple of 64 bytes.
  const size_t total = (10 + dict.size() + 1 + 63) / 64 * 64;
  dict.append(total - 10 - dict.size() - 1, ' ');
  dict += '\n';
  std::string h = "\x93NUMPY";
  h += '\x01';
  h += '\x00';
  h += static_cast<char>(dict.size() & 0xff);
  h += static_cast<char>((dict.size() >> 8) & 0xff);
  return h + dict;
}

template <typename T>
void WriteNpy(const std::string& path, const T* data, const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0) throw std::invalid_argument("WriteNpy: negative dimension");
    n *= d;
  }
  std::string bytes = NpyHeader(NpyDtype<T>(), shape);
  bytes.append(reinterpret_cast<const char*>(data), static_cast<size_t>(n) * sizeof(T));
  WriteFileAtomic(path, bytes);
}

template void WriteNpy<float>(const std::string&, const float*, const std::vector<int64_t>&);
template void WriteNpy<double>(const std::string&, const double*, const std::vector<int64_t>&);
template void WriteNpy<int32_t>(const std::string&, const int32_t*, const std::vector<int64_t>&);
template void WriteNpy<int64_t>(const std::string&, const int64_t*, const std::vector<int64_t>&);
template void WriteNpy<uint8_t>(const std::string&, const uint8_t*, const std::vector<int64_t>&);

}  // namespace critiq
