// Framed files: checksum, atomic replacement, and the errors that name what is wrong.
#include "io/binary_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <cstring>
#include <fstream>
#include <sstream>

namespace critiq {
namespace {
constexpr size_t kFrameHeader = 8 + 4 + 8 + 8;  // magic, version, payload bytes, FNV-1a
}  // namespace

uint64_t Fnv1a(const char* p, size_t n) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(p[i]);
    h *= 0x100000001b3ull;
  }
  return h;
}

void WriteFramedFile(const std::string& path, const Magic& magic, uint32_t version,
                     const std::string& payload) {
  std::string header(kFrameHeader, '\0');
  const uint64_t size = payload.size(), hash = Fnv1a(payload.data(), payload.size());
  std::memcpy(&header[0], magic, 8);
  std::memcpy(&header[8], &version, 4);
  std::memcpy(&header[12], &size, 8);
  std::memcpy(&header[20], &hash, 8);
  WriteFileAtomic(path, {header, payload});
}

void WriteFileAtomic(const std::string& path, std::initializer_list<std::string_view> parts) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  // Every failure removes the temporary file, so a full disk keeps nothing of the failed write.
  auto fail = [&](const char* what, int err, int fd) {
    if (fd >= 0) ::close(fd);
    ::unlink(tmp.c_str());
    throw std::runtime_error(std::string("cannot ") + what + " '" + path + "': " + std::strerror(err));
  };
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("cannot write '" + path + "': " + std::strerror(errno));
  for (const std::string_view s : parts) {
    size_t done = 0;
    while (done < s.size()) {
      const ssize_t k = ::write(fd, s.data() + done, s.size() - done);
      if (k < 0 && errno == EINTR) continue;
      if (k <= 0) fail("write", k < 0 ? errno : ENOSPC, fd);
      done += static_cast<size_t>(k);
    }
  }
  if (::fsync(fd) != 0) fail("flush", errno, fd);
  if (::close(fd) != 0) fail("flush", errno, -1);
  if (::rename(tmp.c_str(), path.c_str()) != 0) fail("rename a new", errno, -1);
}

std::string ReadFramedFile(const std::string& path, const Magic& magic, uint32_t version,
                           const std::string& what) {
  return ReadFramedFileVersions(path, magic, version, version, what).payload;
}

FramedPayload ReadFramedFileVersions(const std::string& path, const Magic& magic, uint32_t oldest,
                                     uint32_t newest, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("no " + what + " to resume: cannot read '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  const std::string name = what + " '" + path + "'";
  auto truncated = [&](size_t have) {
    return std::runtime_error(name + " is truncated (" + std::to_string(have) + " bytes)");
  };
  if (bytes.size() < 8 || std::memcmp(bytes.data(), magic, 8) != 0) {
    if (bytes.size() < 8 && std::memcmp(bytes.data(), magic, bytes.size()) == 0) throw truncated(bytes.size());
    throw std::runtime_error("'" + path + "' is not a " + what + " (bad magic)");
  }
  if (bytes.size() < kFrameHeader) throw truncated(bytes.size());
  uint32_t got_version;
  uint64_t size, hash;
  std::memcpy(&got_version, &bytes[8], 4);
  std::memcpy(&size, &bytes[12], 8);
  std::memcpy(&hash, &bytes[20], 8);
  if (got_version < oldest || got_version > newest) {
    throw std::runtime_error(name + " has format version " + std::to_string(got_version) +
                             "; this build reads version " +
                             (oldest == newest ? std::to_string(newest)
                                               : std::to_string(oldest) + " to " + std::to_string(newest)));
  }
  if (bytes.size() - kFrameHeader != size) {
    throw std::runtime_error(name + " is truncated (" + std::to_string(bytes.size() - kFrameHeader) +
                             " of " + std::to_string(size) + " payload bytes)");
  }
  if (Fnv1a(bytes.data() + kFrameHeader, size) != hash) {
    throw std::runtime_error(name + " is corrupt (checksum mismatch)");
  }
  return {got_version, bytes.substr(kFrameHeader)};
}

}  // namespace critiq
