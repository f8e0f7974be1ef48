// MuJoCo plumbing shared by every task: error handlers, RAII model/data, model loading with
// generated option bodies, and name lookups that fail loudly.
#pragma once

#include <mujoco/mujoco.h>

#include <map>
#include <memory>
#include <string>

namespace critiq {

// Replaces MuJoCo's default handlers (which wait for Enter and write MUJOCO_LOG.TXT).
// Warnings are silenced here; tasks read d->warning counters instead. Idempotent.
void InstallMujocoHandlers();

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};
using UniqueMjModel = std::unique_ptr<mjModel, ModelDeleter>;
using UniqueMjData = std::unique_ptr<mjData, DataDeleter>;

// The models/ directory: $CRITIQ_MODELS_DIR if set, else an installed binary's
// PREFIX/share/critiq_retry/models (beside PREFIX/bin), else the source tree's models/.
std::string DefaultModelsDir();

// Reads `dir/file`, replaces each "<!-- @KEY@ -->" marker by substitutions[KEY], and compiles it
// with every other .xml it includes from `dir`. Throws std::runtime_error with one line naming
// the file on a missing file, an unreplaced key or a MuJoCo compile error.
UniqueMjModel LoadModel(const std::string& dir, const std::string& file,
                        const std::map<std::string, std::string>& substitutions);

// Id lookups that throw "body 'x' not found in model" (mj_name2id is a linear search: call once).
int BodyId(const mjModel* m, const char* name);
int JointId(const mjModel* m, const char* name);
int GeomId(const mjModel* m, const char* name);
int SiteId(const mjModel* m, const char* name);
int ActuatorId(const mjModel* m, const char* name);

}  // namespace critiq
