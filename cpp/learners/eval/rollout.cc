// The teacher's rollout with its saved states.
#include "eval/rollout.h"

namespace critiq {

void RunTeacher(Env& env, const Teacher& teacher, int stride, TeacherRollout* out, bool features) {
  TeacherObs tobs;
  std::vector<float> a(env.action_dim());
  out->n_states = 0;
  out->steps = 0;
  out->features.clear();
  out->stride = stride;
  const int f = env.teacher_obs_dim() - env.num_options();
  const StepResult sr = Rollout(
      env, a.data(),
      [&](const Env& e, float* action) {
        if (out->steps % stride == 0) {
          if (out->n_states == static_cast<int>(out->states.size())) out->states.emplace_back();
          e.Save(&out->states[out->n_states++]);
        }
        e.TeacherObservation(&tobs);
        if (features) out->features.insert(out->features.end(), tobs.x.data(), tobs.x.data() + f);
        teacher.Act(tobs, action);
      },
      [&](const Env&, const float*, const StepResult&) { ++out->steps; });
  out->success = sr.success;
}

}  // namespace critiq
