// What several test files need: whole files as bytes, fresh temporary folders, a run's
// final.json without its wall-clock fields.
#pragma once

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

namespace critiq::testutil {

namespace fs = std::filesystem;

inline std::string ReadAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// An empty folder of that name under the system's temporary directory.
inline fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

inline nlohmann::json FinalWithoutTimes(const fs::path& dir) {
  nlohmann::json j = nlohmann::json::parse(ReadAll(dir / "final.json"));
  for (const char* k : {"wall_time_s", "train_wall_time_s", "train_steps_per_s"}) j.erase(k);
  return j;
}

// A shell command's exit status (-1 when it did not exit) and what it wrote to stdout.
struct ShellResult {
  int status;
  std::string output;
};
inline ShellResult Shell(const std::string& cmd) {
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int st = pclose(p);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

}  // namespace critiq::testutil
