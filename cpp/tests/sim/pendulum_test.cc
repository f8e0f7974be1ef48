// Pendulum-v1: gym's dynamics and reward step for step, the Env contract without options, and
// the reference controller.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "eval/evaluation.h"
#include "pendulum.h"
#include "policy/policy.h"
#include "tasks.h"

namespace critiq {
namespace {

EnvSnapshot State(double th, double thdot) {
  EnvSnapshot s;
  s.sim = {th, thdot};
  return s;
}

TEST(PendulumTest, StepMatchesGym) {
  Pendulum env({});
  env.Reset(0);
  env.Restore(State(1.0, 0.5));
  const float a = 0.3f;  // torque 0.6
  const StepResult r = env.Step(&a);
  // gym: newthdot = thdot + (3 g / (2 l) sin(th) + 3 / (m l^2) u) dt; newth = th + newthdot dt.
  const double u = 2.0 * static_cast<double>(a);
  const double thdot = 0.5 + (15.0 * std::sin(1.0) + 3.0 * u) * 0.05;
  EXPECT_DOUBLE_EQ(env.theta_dot(), thdot);
  EXPECT_DOUBLE_EQ(env.theta(), 1.0 + thdot * 0.05);
  EXPECT_DOUBLE_EQ(r.reward, -(1.0 + 0.1 * 0.25 + 0.001 * u * u));
  EXPECT_FALSE(r.terminal());
  StudentObs s;
  TeacherObs t;
  env.StudentObservation(&s);
  env.TeacherObservation(&t);
  ASSERT_EQ(s.x.size(), 3);
  EXPECT_FLOAT_EQ(s.x[0], static_cast<float>(std::cos(env.theta())));
  EXPECT_FLOAT_EQ(s.x[1], static_cast<float>(std::sin(env.theta())));
  EXPECT_FLOAT_EQ(s.x[2], static_cast<float>(thdot));
  EXPECT_EQ(s.x, t.x);  // no context: both views are the same
}

TEST(PendulumTest, AngleWrapsAndSpeedClips) {
  EXPECT_NEAR(Pendulum::WrapAngle(3 * M_PI / 2), -M_PI / 2, 1e-12);
  EXPECT_NEAR(Pendulum::WrapAngle(-3 * M_PI / 2), M_PI / 2, 1e-12);
  EXPECT_NEAR(Pendulum::WrapAngle(0.25), 0.25, 1e-12);
  Pendulum env({});
  env.Reset(0);
  env.Restore(State(M_PI + 1.0, 7.9));  // the cost uses the wrapped angle
  const float a = 1.0f;
  const StepResult r = env.Step(&a);
  const double wrapped = 1.0 - M_PI;
  EXPECT_NEAR(r.reward, -(wrapped * wrapped + 0.1 * 7.9 * 7.9 + 0.001 * 4.0), 1e-9);
  env.Restore(State(0.5, 7.9));  // gravity and torque both push past 8 rad/s
  env.Step(&a);
  EXPECT_EQ(env.theta_dot(), Pendulum::kMaxSpeed);
}

TEST(PendulumTest, NoOptionsTruncatesAt200AndIsNotASearchTask) {
  auto env = MakeEnv("pendulum", {});
  EXPECT_EQ(env->num_options(), 0);
  EXPECT_EQ(env->horizon(), 200);
  EXPECT_EQ(env->eval_horizon(), 200);
  EXPECT_EQ(std::count(TaskNames().begin(), TaskNames().end(), "pendulum"), 1);
  EXPECT_EQ(std::count(SearchTaskNames().begin(), SearchTaskNames().end(), "pendulum"), 0);
  env->Reset(4);
  const float a = 0.0f;
  StepResult r;
  int steps = 0;
  while (!env->done()) {
    r = env->Step(&a);
    ++steps;
  }
  EXPECT_EQ(steps, 200);
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminal());
  EXPECT_THROW(MakeEnv("pendulum", {2, 0, ""}), std::runtime_error);
}

TEST(PendulumTest, ResetsAreSeededAndSnapshotsReplay) {
  Pendulum a({}), b({});
  a.Reset(9);
  b.Reset(9);
  EXPECT_EQ(a.theta(), b.theta());
  EXPECT_LE(std::abs(a.theta()), M_PI);
  EXPECT_LE(std::abs(a.theta_dot()), 1.0);
  EnvSnapshot snap;
  a.Save(&snap);
  std::vector<double> rewards;
  for (int i = 0; i < 50; ++i) {
    const float u = static_cast<float>(std::sin(0.3 * i));
    rewards.push_back(a.Step(&u).reward);
  }
  a.Restore(snap);
  for (int i = 0; i < 50; ++i) {
    const float u = static_cast<float>(std::sin(0.3 * i));
    ASSERT_EQ(a.Step(&u).reward, rewards[i]) << i;
  }
  a.ZeroVelocities();
  EXPECT_EQ(a.theta_dot(), 0.0);
}

TEST(PendulumTest, TeacherSwingsUpAndRandomDoesNot) {
  auto env = MakeEnv("pendulum", {});
  auto teacher = MakeTeacher("pendulum", 0);
  TeacherPolicy tp(*teacher);
  RandomPolicy rp(1);
  EvalOptions opt;
  opt.episodes = 20;
  opt.seed = 3;
  const EvalResult t = Evaluate(*env, tp, opt);
  const EvalResult r = Evaluate(*env, rp, opt);
  EXPECT_GT(t.mean_return, -300.0);
  EXPECT_LT(r.mean_return, -900.0);
  EXPECT_EQ(t.success_rate, 0.0);  // Pendulum has no success condition
}

}  // namespace
}  // namespace critiq
