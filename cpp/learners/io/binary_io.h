// The one binary Writer/Reader every file format uses (weights, optimiser and SAC state, replay
// buffer, policy.bin, the ReTRy checkpoint): little-endian PODs, length-prefixed arrays, 8-byte
// magics and versions, reads that are length-checked and fail naming the file; and a framed
// file (magic, version, payload length, FNV-1a checksum, payload) written atomically.
#pragma once

#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <istream>
#include <ostream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the file formats are little-endian");

namespace critiq {

using Magic = char[8];

class BinaryWriter {
 public:
  explicit BinaryWriter(std::ostream& out) : out_(out) {}
  template <typename T>
  void Put(const T& v) {
    static_assert(std::is_trivially_copyable<T>::value, "PODs only");
    out_.write(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  template <typename T>
  void PutArray(const T* p, size_t n) {
    static_assert(std::is_trivially_copyable<T>::value, "PODs only");
    out_.write(reinterpret_cast<const char*>(p), static_cast<std::streamsize>(sizeof(T) * n));
  }
  // uint64 length, then the elements.
  template <typename T>
  void PutVec(const std::vector<T>& v) {
    Put(static_cast<uint64_t>(v.size()));
    PutArray(v.data(), v.size());
  }
  void PutString(const std::string& s) {
    Put(static_cast<uint64_t>(s.size()));
    PutArray(s.data(), s.size());
  }
  void PutMagic(const Magic& m) { PutArray(m, 8); }
  // Throws naming `what` when the stream failed.
  void Check(const std::string& what) const {
    if (!out_) throw std::runtime_error("cannot write " + what + ": stream error");
  }
  std::ostream& stream() { return out_; }

 private:
  std::ostream& out_;
};

// Every failure throws std::runtime_error(prefix + problem), e.g. "cannot load MLP from 'f': ".
class BinaryReader {
 public:
  BinaryReader(std::istream& in, std::string prefix) : in_(in), prefix_(std::move(prefix)) {}
  [[noreturn]] void Fail(const std::string& problem) const { throw std::runtime_error(prefix_ + problem); }

  template <typename T>
  T Get() {
    T v;
    GetArray(&v, 1);
    return v;
  }
  template <typename T>
  void GetArray(T* p, size_t n) {
    static_assert(std::is_trivially_copyable<T>::value, "PODs only");
    const auto bytes = static_cast<std::streamsize>(sizeof(T) * n);
    in_.read(reinterpret_cast<char*>(p), bytes);
    if (in_.gcount() != bytes) {
      Fail(truncated_ + (n > 1 ? ": expected " + std::to_string(bytes) + " bytes, found " +
                                     std::to_string(in_.gcount())
                               : std::string()));
    }
  }
  // A uint64 length (refused above max_size), then the elements.
  // A uint64 length (refused above max_size, or above what the stream still holds: no
  // allocation is sized from an unchecked field), then the elements.
  template <typename T>
  void GetVec(std::vector<T>* v, uint64_t max_size) {
    const auto n = Get<uint64_t>();
    if (n > max_size || n > Remaining() / sizeof(T)) Fail("corrupt: a length of " + std::to_string(n));
    v->resize(n);
    GetArray(v->data(), n);
  }
  std::string GetString(uint64_t max_size) {
    std::vector<char> v;
    GetVec(&v, max_size);
    return std::string(v.begin(), v.end());
  }
  // A short stream that starts like `m` is truncated; anything else is not this format.
  void ExpectMagic(const Magic& m, const std::string& not_ours) {
    char got[8];
    in_.read(got, 8);
    const auto n = static_cast<size_t>(in_.gcount());
    if (std::memcmp(got, m, n) != 0) Fail("bad magic (" + not_ours + ")");
    if (n < 8) Fail(truncated_);
  }
  // A uint32 version that must be one of [oldest, newest]; returns it.
  uint32_t ExpectVersion(uint32_t newest, uint32_t oldest) {
    const auto v = Get<uint32_t>();
    if (v < oldest || v > newest) {
      Fail("unsupported format version " + std::to_string(v) + " (this build reads version " +
           (oldest == newest ? std::to_string(newest)
                             : std::to_string(oldest) + " to " + std::to_string(newest)) + ")");
    }
    return v;
  }
  void ExpectEnd(const Magic& end) {
    char got[8];
    in_.read(got, 8);
    if (in_.gcount() != 8 || std::memcmp(got, end, 8) != 0) Fail("missing end marker");
  }
  void ExpectEof(const std::string& what) {
    if (in_.peek() != std::char_traits<char>::eof()) Fail("trailing bytes after " + what);
  }
  // Bytes left in a seekable stream (the maximum for one that is not).
  uint64_t Remaining() {
    const auto pos = in_.tellg();
    if (pos < 0) return std::numeric_limits<uint64_t>::max();
    in_.seekg(0, std::ios::end);
    const auto end = in_.tellg();
    in_.seekg(pos);
    return end < pos ? 0 : static_cast<uint64_t>(end - pos);
  }
  // What a short read reports (default "truncated").
  void set_truncated_message(std::string m) { truncated_ = std::move(m); }
  std::istream& stream() { return in_; }

 private:
  std::istream& in_;
  std::string prefix_;
  std::string truncated_ = "truncated";
};

uint64_t Fnv1a(const char* p, size_t n);

// Replaces `path` with the parts written one after another: to path.tmp.PID, flushed to disk,
// renamed over it, so a kill at any moment leaves the previous file or the new one. A failure
// (a full disk, say) removes the temporary file and throws, naming `path` and the reason.
void WriteFileAtomic(const std::string& path, std::initializer_list<std::string_view> parts);
inline void WriteFileAtomic(const std::string& path, std::string_view text) { WriteFileAtomic(path, {text}); }

// A framed file: magic, uint32 version, uint64 payload bytes, uint64 FNV-1a of the payload, the
// payload, written by WriteFileAtomic.
void WriteFramedFile(const std::string& path, const Magic& magic, uint32_t version,
                     const std::string& payload);
// Reads and checks a whole framed file; returns its payload. Errors name `what` ("checkpoint")
// and the path: missing, bad magic, other version, truncated, checksum mismatch.
std::string ReadFramedFile(const std::string& path, const Magic& magic, uint32_t version,
                           const std::string& what);
// The same for a format this build reads in versions oldest..newest; the payload and its version.
struct FramedPayload {
  uint32_t version = 0;
  std::string payload;
};
FramedPayload ReadFramedFileVersions(const std::string& path, const Magic& magic, uint32_t oldest,
                                     uint32_t newest, const std::string& what);

}  // namespace critiq
