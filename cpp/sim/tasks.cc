// The task list.
#include "tasks.h"

#include <stdexcept>
#include <utility>

#include "coin_search.h"
#include "drawer_search.h"
#include "navigation_search.h"
#include "pendulum.h"
#include "push_block_search.h"

namespace critiq {
namespace {

template <typename E, typename T>
TaskSpec Entry(const char* name, const char* doc, int64_t rl_steps, float rl_gamma = 0.99f) {
  TaskSpec t;
  t.rl_steps = rl_steps;
  t.rl_gamma = rl_gamma;
  t.name = name;
  t.doc = doc;
  t.min_options = E::kMinOptions;
  t.default_options = E::kDefaultOptions;
  t.max_options = E::kMaxOptions;
  t.horizons = E::kHorizons;
  t.searches = E::kMaxOptions > 0;
  t.has_success = E::kMaxOptions > 0;
  t.make_env = [](const EnvOptions& o) -> std::unique_ptr<Env> { return std::make_unique<E>(o); };
  if constexpr (std::is_constructible<T, int>::value) {
    t.make_teacher = [](int n) -> std::unique_ptr<Teacher> { return std::make_unique<T>(n); };
  } else {
    t.make_teacher = [](int) -> std::unique_ptr<Teacher> { return std::make_unique<T>(); };
  }
  return t;
}

// ReTRy's stop rule; its budget stays the task's RL budget.
TaskSpec WithRetryStop(TaskSpec t, double stop_success) {
  t.retry_stop_success = stop_success;
  return t;
}

// ReTRy's own budget and stop rule.
TaskSpec WithRetryBudget(TaskSpec t, int64_t steps, double stop_success) {
  t.retry_steps = steps;
  return WithRetryStop(std::move(t), stop_success);
}

// A task whose Env::Potential says how far a state is from an option's success.
TaskSpec WithPotential(TaskSpec t) {
  t.has_potential = true;
  return t;
}

}  // namespace

const std::vector<TaskSpec>& Tasks() {
  static const std::vector<TaskSpec> kTasks = {
      // ReTRy on drawer and push ends once validation has held 0.95 for 3 rounds (by round 14-21
      // of the 30 on 3 seeds each, docs/speed.md); SAC runs the whole 600,000.
      WithRetryStop(Entry<DrawerSearch, DrawerTeacher>(
                        "drawer", "Drawer Search: open the drawer that holds the object", 600000),
                    0.95),
      WithPotential(WithRetryStop(Entry<PushBlockSearch, PushTeacher>(
                                      "push", "Push Block Search: push the block onto the goal spot", 600000),
                                  0.95)),
      // Discount 0.995: the rooms lie 100-200 steps apart, and at 0.99 a goal two rooms away is
      // worth less than the step costs on the way. ReTRy gets 2,000,000 steps and ends once
      // validation has held 0.95 for 3 rounds: two seeds first reach 0.95 at 740k-820k steps, one
      // only after 1.5M (docs/experiments/2026-12-17-nav-discount.md); SAC keeps 1,000,000.
      WithPotential(WithRetryBudget(Entry<NavigationSearch, NavTeacher>(
                                        "nav", "Navigation Search: drive into the room with the item", 1000000, 0.995f),
                                    2000000, 0.95)),
      Entry<CoinSearch, CoinTeacher>("coin", "Coin Search: open the box with the coin (no physics)", 150000),
      Entry<Pendulum, PendulumTeacher>("pendulum", "Pendulum-v1: swing up (no hidden options, no success)",
                                     20000),
  };
  return kTasks;
}

int TaskSpec::ResolveOptions(int requested) const {
  try {
    return CheckOptions(name.c_str(), requested, default_options, min_options, max_options);
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(e.what());  // a config's value, refused before anything is built
  }
}

const TaskSpec& FindTask(const std::string& name) {
  for (const TaskSpec& t : Tasks()) {
    if (t.name == name) return t;
  }
  std::string names;
  for (const auto& n : TaskNames()) names += (names.empty() ? "" : ", ") + n;
  throw std::runtime_error("unknown task '" + name + "' (expected " + names + ")");
}

const std::vector<std::string>& TaskNames() {
  static const std::vector<std::string> kNames = [] {
    std::vector<std::string> v;
    for (const TaskSpec& t : Tasks()) v.push_back(t.name);
    return v;
  }();
  return kNames;
}

const std::vector<std::string>& SearchTaskNames() {
  static const std::vector<std::string> kNames = [] {
    std::vector<std::string> v;
    for (const TaskSpec& t : Tasks()) {
      if (t.searches) v.push_back(t.name);
    }
    return v;
  }();
  return kNames;
}

std::unique_ptr<Env> MakeEnv(const std::string& task, const EnvOptions& options) {
  std::unique_ptr<Env> env = FindTask(task).make_env(options);
  env->set_student_flags(options.student_flags);
  return env;
}

std::unique_ptr<Teacher> MakeTeacher(const std::string& task, int num_options) {
  return FindTask(task).make_teacher(num_options);
}

}  // namespace critiq
