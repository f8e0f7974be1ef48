// Run-folder file writing.
#include "run/run_io.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <stdexcept>

namespace critiq {

void Validate(const RunOptions& run) {
  if (run.threads < 1 || run.threads > 256) {
    throw std::invalid_argument("threads must be in 1..256, got " + std::to_string(run.threads));
  }
  if (run.extend_rounds < 0) throw std::invalid_argument("extend_rounds must be >= 0");
}

std::string CheckpointPath(const std::string& out_dir) { return out_dir + "/checkpoint.bin"; }

bool PrepareRunDir(const std::string& dir, const nlohmann::json& config, bool overwrite) {
  namespace fs = std::filesystem;
  bool same_run = false;
  if (!overwrite && fs::exists(dir + "/config.json") && !fs::exists(CheckpointPath(dir)) &&
      !fs::exists(dir + "/final.json")) {
    try {
      same_run = ReadJsonFile(dir + "/config.json") == config;
    } catch (const std::runtime_error&) {
      same_run = false;  // a damaged config.json is not this run's: refused below
    }
  }
  PrepareOutDir(dir, {"config.json", "metrics.csv", "final.json", "policy.bin", "checkpoint.bin"},
                overwrite || same_run);
  return same_run;
}

void RemoveTemporaryCheckpoints(const std::string& out_dir) {
  for (const auto& e : std::filesystem::directory_iterator(out_dir)) {
    if (e.path().filename().string().rfind("checkpoint.bin.tmp.", 0) == 0) std::filesystem::remove(e.path());
  }
}

RunFolderLock::RunFolderLock(const std::string& dir) {
  const std::string path = dir + "/.lock";
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error("cannot open '" + path + "': " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    char pid[32] = "";
    const ssize_t n = ::pread(fd_, pid, sizeof(pid) - 1, 0);
    ::close(fd_);
    fd_ = -1;
    std::string owner(pid, n > 0 ? static_cast<size_t>(n) : 0);
    while (!owner.empty() && (owner.back() == '\n' || owner.back() == ' ')) owner.pop_back();
    throw std::runtime_error("'" + dir + "' is in use by another run" + (owner.empty() ? "" : " (pid " + owner + ")"));
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  // The pid is only what the error message shows: the lock holds without it.
  if (::ftruncate(fd_, 0) == 0) (void)!::pwrite(fd_, pid.data(), pid.size(), 0);
}

RunFolderLock::~RunFolderLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
}

}  // namespace critiq
