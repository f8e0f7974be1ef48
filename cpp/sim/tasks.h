// The explicit list of tasks: every task, its teacher, option range and horizons, in one place.
// To add a task: its MJCF in models/, a <name>.{h,cc} pair here (the Env and its Teacher, with
// the constants kDefaultOptions, kMinOptions, kMaxOptions, kHorizons) and
// one line in Tasks() (tasks.cc).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "env.h"
#include "teacher.h"

namespace critiq {

struct TaskSpec {
  std::string name;
  std::string doc;
  int min_options = 0, default_options = 0, max_options = 0;  // all 0: no hidden options
  HorizonRule horizons;                                        // steps, by option count
  int64_t rl_steps = 0;     // the recommended RL budget (retry_train --steps 0)
  float rl_gamma = 0.99f;   // the recommended discount (retry_train --gamma 0)
  // ReTRy's own budget and stop rule where they differ from SAC's (retry_train --method retry
  // --steps 0 --stop-success -1): 0 steps means rl_steps, a stop at 0 means none.
  int64_t retry_steps = 0;
  double retry_stop_success = 0.0;
  bool searches = true;     // has hidden options the student must search (not Pendulum)
  bool has_success = true;  // episodes can succeed (ReTRy's bank needs successful teachers)
  bool has_potential = false;  // Env::Potential is the task's (retry_train --shaping)
  std::function<std::unique_ptr<Env>(const EnvOptions&)> make_env;
  std::function<std::unique_ptr<Teacher>(int num_options)> make_teacher;

  // The option count a run uses (0 = the default), without building the task; throws
  // std::invalid_argument "<task>: number of options must be in a..b, got n" (the task's
  // constructor throws the same text as std::runtime_error).
  int ResolveOptions(int requested) const;
};

// drawer, push, nav (the paper's Stretch tasks), coin (its Figure 1, no physics), pendulum
// (Gymnasium's Pendulum-v1, SAC's yardstick).
const std::vector<TaskSpec>& Tasks();
// Throws std::runtime_error "unknown task 'x' (expected drawer, push, ...)".
const TaskSpec& FindTask(const std::string& name);
// Every task's name, and those with hidden options (the imitation learners and evaluate).
const std::vector<std::string>& TaskNames();
const std::vector<std::string>& SearchTaskNames();

std::unique_ptr<Env> MakeEnv(const std::string& task, const EnvOptions& options);
std::unique_ptr<Teacher> MakeTeacher(const std::string& task, int num_options);

}  // namespace critiq
