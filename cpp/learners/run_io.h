// Run folders: atomic writes and the rule that nothing a previous run wrote is overwritten
// unless asked.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace critiq {

// Writes `text` to `path` through a temporary file and a rename. Throws on failure.
void WriteFileAtomic(const std::string& path, const std::string& text);
void WriteJsonAtomic(const std::string& path, const nlohmann::json& j);

// Creates `dir` (and parents). Unless `overwrite`, throws if any of `files` already exists there.
void PrepareOutDir(const std::string& dir, const std::vector<std::string>& files, bool overwrite);

}  // namespace critiq
