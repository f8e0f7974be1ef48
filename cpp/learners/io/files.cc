// Output files and folders.
#include "io/files.h"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {

nlohmann::json ReadJsonFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("'" + path + "': cannot read");
  std::stringstream ss;
  ss << in.rdbuf();
  try {
    return nlohmann::json::parse(ss.str());
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error("'" + path + "': not JSON (" + std::string(e.what()) + ")");
  }
}

void WriteJsonAtomic(const std::string& path, const nlohmann::json& j) {
  WriteFileAtomic(path, {j.dump(2), "\n"});
}

void PrepareOutDir(const std::string& dir, const std::vector<std::string>& files, bool overwrite) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) throw std::runtime_error("cannot create directory '" + dir + "'");
  if (overwrite) return;
  for (const auto& f : files) {
    if (fs::exists(fs::path(dir) / f)) {
      throw std::runtime_error("'" + (fs::path(dir) / f).string() +
                               "' exists (a previous run's); pass --overwrite to replace it");
    }
  }
}

}  // namespace critiq
