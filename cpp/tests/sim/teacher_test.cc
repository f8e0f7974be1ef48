// The privileged teachers solve every task from the start, from perturbed starts and from states
// no teacher would reach (a wrong option already tried), and a random policy does not.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "eval/evaluation.h"
#include "policy/policy.h"
#include "tasks.h"

namespace critiq {
namespace {

class TeacherTest : public ::testing::TestWithParam<std::string> {};

TEST_P(TeacherTest, SolvesFixedSeedEpisodes) {
  auto env = MakeEnv(GetParam(), {});
  auto teacher = MakeTeacher(GetParam(), env->num_options());
  TeacherPolicy policy(*teacher);
  EvalOptions opt;
  opt.episodes = 100;
  opt.seed = 100;
  const EvalResult r = Evaluate(*env, policy, opt);
  EXPECT_GE(r.success_rate, 0.98);
  EXPECT_EQ(r.diverged_episodes, 0);
  EXPECT_EQ(r.exploration_level, 1);  // it knows where to go
  // Every success tried exactly one option, the goal.
  ASSERT_EQ(r.successes_by_tried.size(), static_cast<size_t>(env->num_options() + 1));
  EXPECT_EQ(r.successes_by_tried[1], static_cast<int>(std::lround(r.success_rate * r.episodes)));
}

TEST_P(TeacherTest, SolvesFromPerturbedStarts) {
  auto env = MakeEnv(GetParam(), {});
  auto teacher = MakeTeacher(GetParam(), env->num_options());
  TeacherPolicy policy(*teacher);
  EvalOptions opt;
  opt.episodes = 100;
  opt.seed = 200;
  opt.random_start_steps = 30;
  EXPECT_GE(Evaluate(*env, policy, opt).success_rate, 0.95);
}

// Solve for a wrong context first (a wrong drawer open, the block on a wrong spot, the robot in
// a wrong room), then reveal the real goal: the teacher must recover from there.
TEST_P(TeacherTest, RecoversFromAWrongOptionTried) {
  auto env = MakeEnv(GetParam(), {});
  auto teacher = MakeTeacher(GetParam(), env->num_options());
  TeacherPolicy policy(*teacher);
  const int n = env->num_options();
  std::vector<float> a(env->action_dim());
  Rng rng(0);
  int solved = 0, cases = 0;
  for (int wrong = 0; wrong < n; ++wrong) {
    for (int goal = 0; goal < n; ++goal) {
      if (goal == wrong) continue;
      ++cases;
      env->set_horizon(env->eval_horizon());
      env->ResetWithContext(1000 + 10 * wrong + goal, wrong);
      StepResult r;
      while (!env->done()) {
        policy.Act(*env, rng, a.data());
        r = env->Step(a.data());
      }
      ASSERT_TRUE(r.success) << "wrong " << wrong;
      EnvSnapshot snap;
      env->Save(&snap);
      snap.context = goal;
      snap.done = false;
      snap.steps = 0;
      env->Restore(snap);
      while (!env->done()) {
        policy.Act(*env, rng, a.data());
        r = env->Step(a.data());
      }
      if (r.success && env->tried()[wrong] && env->tried()[goal]) ++solved;
    }
  }
  EXPECT_GE(solved, cases - 1) << solved << "/" << cases;
}

TEST_P(TeacherTest, RandomPolicyRarelySucceeds) {
  auto env = MakeEnv(GetParam(), {});
  RandomPolicy policy(env->action_dim());
  EvalOptions opt;
  opt.episodes = 30;
  EXPECT_LE(Evaluate(*env, policy, opt).success_rate, 0.10);
}

INSTANTIATE_TEST_SUITE_P(AllTasks, TeacherTest, ::testing::ValuesIn(SearchTaskNames()),
                         [](const auto& info) { return info.param; });

}  // namespace
}  // namespace critiq
