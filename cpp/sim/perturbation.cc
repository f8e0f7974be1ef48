// Perturbation keys, their parsing and their edits of a task's model.
#include "perturbation.h"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "mujoco_util.h"

namespace critiq {
namespace {

struct Key {
  const char* name;
  double Perturbation::*field;
  double unchanged;                 // the field's default
  std::vector<std::string> tasks;   // the tasks it applies to (empty: every task)
};

// The explicit list of keys (PerturbationKeys() order).
const std::vector<Key>& Keys() {
  static const std::vector<Key> kKeys = {
      {"drawer_friction", &Perturbation::drawer_friction, 1.0, {"drawer"}},
      {"drawer_damping", &Perturbation::drawer_damping, 1.0, {"drawer"}},
      {"block_mass", &Perturbation::block_mass, 1.0, {"push"}},
      {"block_friction", &Perturbation::block_friction, 1.0, {"push"}},
      {"actuator_gain", &Perturbation::actuator_gain, 1.0, {"drawer", "push"}},
      {"obs_noise", &Perturbation::obs_noise, 0.0, {}},
      {"random_starts", &Perturbation::random_starts, 0.0, {}},
  };
  return kKeys;
}

bool AppliesTo(const Key& k, const std::string& task) {
  if (k.tasks.empty()) return true;
  for (const auto& t : k.tasks) {
    if (t == task) return true;
  }
  return false;
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

// Joints named drawer0, drawer1, ... (drawer_search.cc names them so).
std::vector<int> DrawerJoints(const mjModel* m) {
  std::vector<int> joints;
  for (int i = 0;; ++i) {
    const int j = mj_name2id(m, mjOBJ_JOINT, ("drawer" + std::to_string(i)).c_str());
    if (j < 0) break;
    joints.push_back(j);
  }
  if (joints.empty()) throw std::runtime_error("joint 'drawer0' not found in model");
  return joints;
}

}  // namespace

const std::vector<std::string>& PerturbationKeys() {
  static const std::vector<std::string> kNames = [] {
    std::vector<std::string> v;
    for (const Key& k : Keys()) v.push_back(k.name);
    return v;
  }();
  return kNames;
}

std::vector<std::string> PerturbationKeys(const std::string& task) {
  std::vector<std::string> v;
  for (const Key& k : Keys()) {
    if (AppliesTo(k, task)) v.push_back(k.name);
  }
  return v;
}

std::vector<std::pair<std::string, double>> Perturbation::Changed() const {
  std::vector<std::pair<std::string, double>> v;
  for (const Key& k : Keys()) {
    if (this->*k.field != k.unchanged) v.emplace_back(k.name, this->*k.field);
  }
  return v;
}

bool Perturbation::ChangesModel() const {
  return drawer_friction != 1.0 || drawer_damping != 1.0 || block_mass != 1.0 ||
         block_friction != 1.0 || actuator_gain != 1.0;
}

void Perturbation::Apply(mjModel* m) const {
  if (drawer_friction != 1.0 || drawer_damping != 1.0) {
    for (int j : DrawerJoints(m)) {
      const int dof = m->jnt_dofadr[j];
      m->dof_frictionloss[dof] *= drawer_friction;
      m->dof_damping[dof] *= drawer_damping;
    }
  }
  if (block_mass != 1.0) {
    const int b = BodyId(m, "block");
    const double added = m->body_mass[b] * (block_mass - 1.0);
    m->body_mass[b] *= block_mass;
    for (int k = 0; k < 3; ++k) m->body_inertia[3 * b + k] *= block_mass;
    // Keep the compiled subtree masses consistent (the block's ancestors carry it too).
    for (int a = b;; a = m->body_parentid[a]) {
      m->body_subtreemass[a] += added;
      if (a == 0) break;
    }
  }
  if (block_friction != 1.0) {
    for (const char* g : {"block", "table"}) m->geom_friction[3 * GeomId(m, g)] *= block_friction;
  }
  if (actuator_gain != 1.0) {
    for (const char* a : {"lift", "arm", "wrist_yaw", "finger_l", "finger_r"}) {
      const int id = ActuatorId(m, a);
      m->actuator_gainprm[id * mjNGAIN + 0] *= actuator_gain;
      m->actuator_biasprm[id * mjNBIAS + 1] *= actuator_gain;
    }
  }
}

Perturbation ParsePerturbation(const std::string& spec, const std::string& task) {
  const std::string where = "--perturb '" + spec + "': ";
  Perturbation p;
  std::vector<std::string> seen;
  std::stringstream ss(spec);
  std::string item;
  if (spec.empty()) throw std::runtime_error(where + "expected KEY=VALUE,...");
  while (std::getline(ss, item, ',')) {
    const size_t eq = item.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == item.size()) {
      throw std::runtime_error(where + "expected KEY=VALUE, got '" + item + "'");
    }
    const std::string name = item.substr(0, eq), value = item.substr(eq + 1);
    const Key* key = nullptr;
    for (const Key& k : Keys()) {
      if (name == k.name) key = &k;
    }
    if (!key) {
      throw std::runtime_error(where + "unknown key '" + name + "' (expected " +
                               Join(PerturbationKeys()) + ")");
    }
    if (!AppliesTo(*key, task)) {
      throw std::runtime_error(where + name + " does not apply to " + task + " (its keys: " +
                               Join(PerturbationKeys(task)) + ")");
    }
    for (const auto& s : seen) {
      if (s == name) throw std::runtime_error(where + name + " given twice");
    }
    seen.push_back(name);
    char* end = nullptr;
    const double v = std::strtod(value.c_str(), &end);
    if (end != value.c_str() + value.size() || !std::isfinite(v)) {
      throw std::runtime_error(where + name + " must be a number, got '" + value + "'");
    }
    if (v < 0.0 || (name == "block_mass" && v == 0.0)) {
      throw std::runtime_error(where + name + " must be " +
                               (name == "block_mass" ? "> 0" : ">= 0") + ", got " + value);
    }
    if (name == "random_starts" && (v != std::floor(v) || v > 100000)) {
      throw std::runtime_error(where + "random_starts must be a whole number of steps up to 100000, got " + value);
    }
    p.*(key->field) = v;
  }
  if (!spec.empty() && spec.back() == ',') {
    throw std::runtime_error(where + "expected KEY=VALUE after the last ','");
  }
  return p;
}

void AddObservationNoise(double std, int num_features, Rng& rng, float* x) {
  if (std <= 0.0) return;
  for (int i = 0; i < num_features; ++i) x[i] += static_cast<float>(std * rng.Normal());
}

}  // namespace critiq
