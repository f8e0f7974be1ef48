// The one rollout loop: evaluation, BC demonstrations, DAgger/CritiQ student rollouts, their
// teacher queries and ReTRy's teacher phase all step an episode through Rollout.
#pragma once

#include <vector>

#include "env.h"
#include "teacher.h"

namespace critiq {

// Steps `env` from its current state to the episode's end: act(env, action) writes each step's
// action (action_dim floats), after(env, action, result) sees its result. Returns the last result.
template <typename Act, typename After>
StepResult Rollout(Env& env, float* action, Act&& act, After&& after) {
  StepResult sr;
  while (!env.done()) {
    act(static_cast<const Env&>(env), action);
    sr = env.Step(action);
    after(static_cast<const Env&>(env), static_cast<const float*>(action), sr);
  }
  return sr;
}

// The teacher from the env's current state to the episode's end, keeping every stride-th state
// before a step (reused storage: no allocation once sized), and with `features` the features
// (both views' first teacher_obs_dim() - num_options() values) of every step's observation, in order: what a
// recurrent student would have read along the way.
struct TeacherRollout {
  bool success = false;
  int steps = 0;
  std::vector<EnvSnapshot> states;
  int n_states = 0;
  int stride = 1;               // states[k] is the state before step k * stride
  std::vector<float> features;  // (feature_dim x steps) when asked for
};

void RunTeacher(Env& env, const Teacher& teacher, int stride, TeacherRollout* out, bool features = false);

}  // namespace critiq
