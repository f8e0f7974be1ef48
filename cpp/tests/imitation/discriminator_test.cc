// CritiQ's discriminator learns to tell teacher pairs from student pairs, and the critical-state
// test picks the steps (and the appendix variant's rollout start) it should.
#include <gtest/gtest.h>

#include "imitation/discriminator.h"

namespace critiq {
namespace {

TEST(DiscriminatorTest, SeparatesTeacherFromStudentActions) {
  Rng rng(3);
  const int d = 2, a = 1, n = 400;
  Eigen::MatrixXf obs = Eigen::MatrixXf::Random(d, n);
  Eigen::MatrixXf teacher_act = obs.row(0);          // teacher: a = s_0
  Eigen::MatrixXf student_act = -obs.row(0);         // student: the opposite
  Discriminator g(d, a, {32, 32}, 3e-3f, rng);
  const ConstMap o(obs.data(), d, n), ta(teacher_act.data(), a, n), sa(student_act.data(), a, n);
  const double loss = g.Train(o, ta, o, sa, 800, 128, rng);
  EXPECT_LT(loss, 0.5);
  Eigen::MatrixXf zt(d + a, n), zs(d + a, n);
  zt << obs, teacher_act;
  zs << obs, student_act;
  EXPECT_GT(g.MeanScore(zt), 0.8);
  EXPECT_LT(g.Score(zs).mean(), 0.2);
  // The student's adversarial gradient points its actions toward the teacher's.
  const Eigen::MatrixXf da = g.ActionGradient(obs.leftCols(50), student_act.leftCols(50), 1.0f);
  int toward = 0;
  for (int k = 0; k < 50; ++k) toward += (-da(0, k)) * (teacher_act(0, k) - student_act(0, k)) > 0 ? 1 : 0;
  EXPECT_GE(toward, 40);
}

TEST(DiscriminatorTest, CriticalStepsAndRolloutStart) {
  const float scores[] = {0.9f, 0.1f, 0.5f, 0.2f, 0.05f};
  EXPECT_EQ(CriticalSteps(scores, 5, 0.3f), (std::vector<int>{1, 3, 4}));
  // Episode states along a line; the data covers x <= 1.
  Eigen::MatrixXf ep(1, 5);
  ep << 0, 1, 2, 3, 4;
  Eigen::MatrixXf data(1, 2);
  data << 0, 1;
  const ConstMap e(ep.data(), 1, 5), dm(data.data(), 1, 2);
  // Step 1's next state (2) is 1 away from the data: out of support at radius 0.5, not at 1.5;
  // step 3's next (4) is 3 away; the last step has no next state.
  EXPECT_EQ(RolloutStart({1, 3, 4}, e, dm, 0.5f), 1);
  EXPECT_EQ(RolloutStart({1, 3, 4}, e, dm, 1.5f), 3);
  EXPECT_EQ(RolloutStart({4}, e, dm, 0.1f), -1);
  // Several starts: the first and the last candidates, then evenly between.
  Eigen::MatrixXf far(1, 8);
  far << 0, 5, 6, 7, 8, 9, 10, 11;
  const ConstMap f(far.data(), 1, 8);
  const std::vector<int> all = {0, 1, 2, 3, 4, 5, 6, 7};  // 0-6 leave the data; 7 is the last step
  EXPECT_EQ(RolloutStarts(all, f, dm, 0.5f, 1), (std::vector<int>{0}));
  EXPECT_EQ(RolloutStarts(all, f, dm, 0.5f, 2), (std::vector<int>{0, 6}));
  EXPECT_EQ(RolloutStarts(all, f, dm, 0.5f, 3), (std::vector<int>{0, 3, 6}));
  EXPECT_EQ(RolloutStarts(all, f, dm, 0.5f, 10), (std::vector<int>{0, 1, 2, 3, 4, 5, 6}));
  EXPECT_TRUE(RolloutStarts({7}, f, dm, 0.5f, 3).empty());
}

}  // namespace
}  // namespace critiq
