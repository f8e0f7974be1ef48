// Shared by the libFuzzer targets: the input as a file (the loaders read paths, as users hand
// them in), in a per-process temporary directory on tmpfs when there is one.
#pragma once

#include <sys/stat.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace critiq {

// This process's scratch folder (created on first use).
inline const std::string& FuzzDir() {
  static const std::string dir = [] {
    const char* base = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
    std::string d = std::string(base) + "/critiq_fuzz_" + std::to_string(getpid());
    mkdir(d.c_str(), 0755);
    return d;
  }();
  return dir;
}

inline std::string FuzzInputFile(const uint8_t* data, size_t size, const char* name) {
  const std::string path = FuzzDir() + "/" + name;
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size) std::fwrite(data, 1, size, f);
  std::fclose(f);
  return path;
}

}  // namespace critiq
