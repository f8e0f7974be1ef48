// Output files: JSON read with errors that name the file and written atomically
// (WriteFileAtomic), and output folders that keep what a previous run wrote.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace critiq {

// Reads a JSON file; throws std::runtime_error "'path': cannot read" or "'path': not JSON (...)".
nlohmann::json ReadJsonFile(const std::string& path);

// `j` as indented JSON, through WriteFileAtomic (binary_io.h).
void WriteJsonAtomic(const std::string& path, const nlohmann::json& j);

// Creates `dir` (and parents). Unless `overwrite`, throws if any of `files` already exists there.
void PrepareOutDir(const std::string& dir, const std::vector<std::string>& files, bool overwrite);

}  // namespace critiq
