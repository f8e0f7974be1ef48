// MuJoCo plumbing: handlers, model loading through a virtual file system, name lookups.
#include "mujoco_util.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace critiq {
namespace {

void ErrorHandler(const char* msg) {
  // mju_error is not recoverable inside MuJoCo: report on one line and stop.
  std::fprintf(stderr, "error: mujoco: %s\n", msg);
  std::exit(3);
}

void WarningHandler(const char*) {}

std::string OneLine(std::string s) {
  for (char& c : s) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

bool ReadFile(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::ostringstream ss;
  ss << in.rdbuf();
  *out = ss.str();
  return true;
}

// Replaces the "<!-- @KEY@ -->" markers; throws on an unknown one.
std::string Substitute(const std::string& path, std::string text,
                       const std::map<std::string, std::string>& subs) {
  static const std::regex kMarker("<!--\\s*@([A-Z_]+)@\\s*-->");
  std::string out;
  auto begin = std::sregex_iterator(text.begin(), text.end(), kMarker);
  size_t last = 0;
  for (auto it = begin; it != std::sregex_iterator(); ++it) {
    const std::string key = (*it)[1];
    auto found = subs.find(key);
    if (found == subs.end()) {
      throw std::runtime_error("model '" + path + "': no value for marker @" + key + "@");
    }
    out.append(text, last, it->position() - last);
    out += found->second;
    last = it->position() + it->length();
  }
  out.append(text, last, std::string::npos);
  return out;
}

}  // namespace

void InstallMujocoHandlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = ErrorHandler;
    mju_user_warning = WarningHandler;
  });
}

std::string DefaultModelsDir() {
  const char* env = std::getenv("CRITIQ_MODELS_DIR");
  if (env && *env) return env;
  // An installed binary (cmake --install): PREFIX/bin/x finds PREFIX/share/critiq_retry/models.
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const std::filesystem::path installed = exe.parent_path().parent_path() / CRITIQ_INSTALLED_MODELS_DIR;
    if (std::filesystem::is_regular_file(installed / "stretch.xml", ec)) return installed.string();
  }
  return CRITIQ_MODELS_DIR;
}

UniqueMjModel LoadModel(const std::string& dir, const std::string& file,
                        const std::map<std::string, std::string>& substitutions) {
  InstallMujocoHandlers();
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  struct VfsGuard {
    mjVFS* v;
    ~VfsGuard() { mj_deleteVFS(v); }
  } guard{vfs.get()};

  // The main file and everything it includes go into the VFS, markers replaced.
  std::vector<std::string> pending = {file};
  static const std::regex kInclude("<include\\s+file\\s*=\\s*\"([^\"]+)\"");
  while (!pending.empty()) {
    const std::string name = pending.back();
    pending.pop_back();
    if (mj_findFileVFS(vfs.get(), name.c_str()) >= 0) continue;
    const std::string path = dir + "/" + name;
    std::string text;
    if (!ReadFile(path, &text)) throw std::runtime_error("cannot read model file '" + path + "'");
    text = Substitute(path, text, substitutions);
    for (auto it = std::sregex_iterator(text.begin(), text.end(), kInclude);
         it != std::sregex_iterator(); ++it) {
      pending.push_back((*it)[1]);
    }
    if (mj_makeEmptyFileVFS(vfs.get(), name.c_str(), static_cast<int>(text.size())) != 0) {
      throw std::runtime_error("model '" + path + "': cannot add to the virtual file system");
    }
    const int i = mj_findFileVFS(vfs.get(), name.c_str());
    std::memcpy(vfs->filedata[i], text.data(), text.size());
  }

  char error[1024] = "";
  mjModel* m = mj_loadXML(file.c_str(), vfs.get(), error, sizeof(error));
  if (!m) {
    throw std::runtime_error("model '" + dir + "/" + file + "': " + OneLine(error));
  }
  return UniqueMjModel(m);
}

namespace {
int Lookup(const mjModel* m, int type, const char* kind, const char* name) {
  const int id = mj_name2id(m, type, name);
  if (id < 0) throw std::runtime_error(std::string(kind) + " '" + name + "' not found in model");
  return id;
}
}  // namespace

int BodyId(const mjModel* m, const char* name) { return Lookup(m, mjOBJ_BODY, "body", name); }
int JointId(const mjModel* m, const char* name) { return Lookup(m, mjOBJ_JOINT, "joint", name); }
int GeomId(const mjModel* m, const char* name) { return Lookup(m, mjOBJ_GEOM, "geom", name); }
int SiteId(const mjModel* m, const char* name) { return Lookup(m, mjOBJ_SITE, "site", name); }
int ActuatorId(const mjModel* m, const char* name) {
  return Lookup(m, mjOBJ_ACTUATOR, "actuator", name);
}

}  // namespace critiq
