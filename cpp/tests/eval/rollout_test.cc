// The one rollout loop and the teacher's rollout: runs to the episode's end, calls back once per
// step, keeps every stride-th state, and a kept state replays the rest of the episode exactly.
#include "eval/rollout.h"

#include <gtest/gtest.h>

#include "tasks.h"

namespace critiq {
namespace {

TEST(Rollout, StepsToTheEndCallingBackOncePerStep) {
  auto env = MakeEnv("coin", {});
  env->Reset(3);
  int acted = 0, seen = 0;
  std::vector<float> a(env->action_dim());
  const StepResult last = Rollout(
      *env, a.data(), [&](const Env&, float* action) { ++acted; action[0] = action[1] = 0.0f; },
      [&](const Env& e, const float*, const StepResult& sr) {
        ++seen;
        EXPECT_EQ(e.steps(), seen);
        EXPECT_EQ(sr.done(), e.done());
      });
  EXPECT_TRUE(env->done());
  EXPECT_TRUE(last.truncated);  // standing still never finds the coin
  EXPECT_EQ(acted, env->horizon());
  EXPECT_EQ(seen, env->horizon());
}

TEST(Rollout, TeacherSucceedsKeepingEveryStrideThStateAndAKeptStateReplaysExactly) {
  for (const char* task : {"coin", "drawer"}) {
    auto env = MakeEnv(task, {});
    auto teacher = MakeTeacher(task, env->num_options());
    env->Reset(11);
    TeacherRollout r;
    RunTeacher(*env, *teacher, 4, &r);
    ASSERT_TRUE(r.success) << task;
    EXPECT_EQ(r.n_states, (r.steps + 3) / 4) << task;
    EXPECT_EQ(r.states[0].steps, 0);
    EXPECT_EQ(r.states[1].steps, 4);
    // From a kept state the same teacher ends the same way in the same number of steps.
    const int k = r.n_states / 2;
    const int from = r.states[k].steps;
    env->Restore(r.states[k]);
    TeacherRollout again;
    RunTeacher(*env, *teacher, 1, &again);
    EXPECT_TRUE(again.success) << task;
    EXPECT_EQ(from + again.steps, r.steps) << task;
    // The storage is reused: a second rollout into the same struct allocates no new states.
    const size_t capacity = again.states.size();
    env->Restore(r.states[k]);
    RunTeacher(*env, *teacher, 1, &again);
    EXPECT_EQ(again.states.size(), capacity);
  }
}

}  // namespace
}  // namespace critiq
