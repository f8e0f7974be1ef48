#include "io/live_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'L', 'I', 'V', 'E', '\0'};
constexpr uint32_t kVersion = 1;
constexpr size_t kState = 16, kColumns = 20, kCapacity = 24, kRows = 32, kSeq = 40, kCounters = 48, kPid = 112,
                 kNames = 128;

template <typename T>
T* At(unsigned char* base, size_t offset) {
  return reinterpret_cast<T*>(base + offset);
}

}  // namespace

LiveFile::LiveFile(const std::string& path, const std::vector<std::string>& columns, uint64_t capacity)
    : columns_(static_cast<uint32_t>(columns.size())), capacity_(capacity) {
  if (columns.empty() || columns.size() > kMaxColumns) throw std::invalid_argument("live file: 1..120 columns");
  size_ = kHeaderBytes + capacity * columns.size() * sizeof(double);
  const std::string tmp = path + ".tmp";
  // Failures remove the temporary file. The pages are allocated up front: on a full disk a
  // mapped file that only looks its size would fault (SIGBUS) at its first row instead.
  auto fail = [&](const char* what, int err, int fd) {
    if (fd >= 0) ::close(fd);
    ::unlink(tmp.c_str());
    throw std::runtime_error(std::string("cannot ") + what + " '" + path + "': " + std::strerror(err));
  };
  const int fd = ::open(tmp.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("cannot create '" + path + "': " + std::strerror(errno));
  if (const int err = ::posix_fallocate(fd, 0, static_cast<off_t>(size_)); err != 0) fail("allocate", err, fd);
  void* p = ::mmap(nullptr, size_, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  if (p == MAP_FAILED) fail("map", errno, fd);
  ::close(fd);
  base_ = static_cast<unsigned char*>(p);
  std::memcpy(base_, kMagic, 8);
  *At<uint32_t>(base_, 8) = kVersion;
  *At<uint32_t>(base_, 12) = kHeaderBytes;
  *At<uint32_t>(base_, kState) = static_cast<uint32_t>(LiveState::kRunning);
  *At<uint32_t>(base_, kColumns) = columns_;
  *At<uint64_t>(base_, kCapacity) = capacity_;
  *At<uint32_t>(base_, kPid) = static_cast<uint32_t>(::getpid());
  for (size_t i = 0; i < columns.size(); ++i) {
    std::strncpy(reinterpret_cast<char*>(base_ + kNames + i * kNameBytes), columns[i].c_str(), kNameBytes - 1);
  }
  // Readers find the whole header or no file: the rename comes after it is written.
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    Close();
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot rename a new '" + path + "': " + std::strerror(err));
  }
}

LiveFile::~LiveFile() { Close(); }

LiveFile::LiveFile(LiveFile&& o) noexcept { *this = std::move(o); }

LiveFile& LiveFile::operator=(LiveFile&& o) noexcept {
  if (this != &o) {
    Close();
    base_ = o.base_;
    size_ = o.size_;
    columns_ = o.columns_;
    capacity_ = o.capacity_;
    o.base_ = nullptr;
  }
  return *this;
}

void LiveFile::Close() {
  if (base_) ::munmap(base_, size_);
  base_ = nullptr;
}

void LiveFile::SetCounters(const LiveCounters& c) {
  if (!base_) return;
  auto* seq = At<uint64_t>(base_, kSeq);
  const uint64_t s = *seq;
  *seq = s + 1;  // odd: being written
  std::atomic_thread_fence(std::memory_order_release);
  const double v[8] = {c.fraction, c.env_steps,   c.teacher_env_steps, c.updates,
                       c.episodes, c.wall_time_s, c.recent_return,     c.recent_success};
  std::memcpy(base_ + kCounters, v, sizeof v);
  std::atomic_thread_fence(std::memory_order_release);
  *seq = s + 2;
}

void LiveFile::AppendRow(const std::vector<double>& values) {
  if (!base_) return;
  auto* rows = At<uint64_t>(base_, kRows);
  if (*rows >= capacity_ || values.size() != columns_) return;
  std::memcpy(base_ + kHeaderBytes + *rows * columns_ * sizeof(double), values.data(), columns_ * sizeof(double));
  std::atomic_thread_fence(std::memory_order_release);
  *rows += 1;
}

void LiveFile::SetState(LiveState s) {
  if (base_) *At<uint32_t>(base_, kState) = static_cast<uint32_t>(s);
}

uint64_t LiveFile::rows() const { return base_ ? *At<uint64_t>(base_, kRows) : 0; }

}  // namespace critiq
