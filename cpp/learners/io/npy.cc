#include "io/npy.h"

#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {

template <> const char* NpyDtype<float>() { return "<f4"; }
template <> const char* NpyDtype<double>() { return "<f8"; }
template <> const char* NpyDtype<int32_t>() { return "<i4"; }
template <> const char* NpyDtype<int64_t>() { return "<i8"; }
template <> const char* NpyDtype<uint8_t>() { return "|u1"; }

namespace {
template <typename T> const char* TypeName();
template <> const char* TypeName<float>() { return "float32"; }
template <> const char* TypeName<double>() { return "float64"; }
template <> const char* TypeName<int32_t>() { return "int32"; }
template <> const char* TypeName<int64_t>() { return "int64"; }
template <> const char* TypeName<uint8_t>() { return "uint8"; }
}  // namespace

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

template <typename T>
NpyArray<T> ReadNpy(const std::string& path) {
  auto fail = [&](const std::string& what) -> void {
    throw std::runtime_error("cannot read '" + path + "': " + what);
  };
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("no such file or not readable");
  std::ostringstream ss;
  ss << in.rdbuf();
  const std::string b = ss.str();
  if (b.size() < 10 || b.compare(0, 6, "\x93NUMPY") != 0) fail("not a .npy file");
  const int major = static_cast<unsigned char>(b[6]);
  size_t len = 0, start = 0;
  if (major == 1) {
    len = static_cast<unsigned char>(b[8]) | static_cast<size_t>(static_cast<unsigned char>(b[9])) << 8;
    start = 10;
  } else if (major == 2 || major == 3) {
    if (b.size() < 12) fail("truncated header");
    for (int i = 0; i < 4; ++i) len |= static_cast<size_t>(static_cast<unsigned char>(b[8 + i])) << (8 * i);
    start = 12;
  } else {
    fail(".npy format version " + std::to_string(major));
  }
  if (b.size() < start + len) fail("truncated header");
  const std::string dict = b.substr(start, len);
  std::smatch m;
  if (!std::regex_search(dict, m, std::regex("'descr'\\s*:\\s*'([^']*)'")) || m[1] != NpyDtype<T>()) {
    fail(std::string("dtype is not ") + TypeName<T>() + " ('" + NpyDtype<T>() + "')");
  }
  if (!std::regex_search(dict, m, std::regex("'fortran_order'\\s*:\\s*False"))) fail("not C order");
  // Two dimensions, or one: (n,) reads as n x 1.
  if (!std::regex_search(dict, m, std::regex("'shape'\\s*:\\s*\\(\\s*(\\d+)\\s*,\\s*(\\d+)\\s*,?\\s*\\)")) &&
      !std::regex_search(dict, m, std::regex("'shape'\\s*:\\s*\\(\\s*(\\d+)\\s*,\\s*\\)()"))) {
    fail("not a 1-D or 2-D array");
  }
  NpyArray<T> out;
  try {
    out.rows = std::stoll(m[1]);
    out.cols = m[2].length() ? std::stoll(m[2]) : 1;
  } catch (const std::exception&) {
    fail("shape out of range");
  }
  const size_t data_start = start + len;
  const size_t avail = (b.size() - data_start) / sizeof(T);
  if (out.cols > 0 && static_cast<uint64_t>(out.rows) > avail / static_cast<uint64_t>(out.cols)) {
    fail("truncated data");
  }
  const size_t n = static_cast<size_t>(out.rows) * static_cast<size_t>(out.cols);
  if (b.size() - data_start != n * sizeof(T)) fail("data size does not match the shape");
  out.data.resize(n);
  if (n > 0) std::memcpy(out.data.data(), b.data() + data_start, n * sizeof(T));
  return out;
}

template void WriteNpy<float>(const std::string&, const float*, const std::vector<int64_t>&);
template void WriteNpy<double>(const std::string&, const double*, const std::vector<int64_t>&);
template void WriteNpy<int32_t>(const std::string&, const int32_t*, const std::vector<int64_t>&);
template void WriteNpy<int64_t>(const std::string&, const int64_t*, const std::vector<int64_t>&);
template void WriteNpy<uint8_t>(const std::string&, const uint8_t*, const std::vector<int64_t>&);
template NpyArray<float> ReadNpy<float>(const std::string&);
template NpyArray<double> ReadNpy<double>(const std::string&);
template NpyArray<int32_t> ReadNpy<int32_t>(const std::string&);
template NpyArray<int64_t> ReadNpy<int64_t>(const std::string&);
template NpyArray<uint8_t> ReadNpy<uint8_t>(const std::string&);

}  // namespace critiq
