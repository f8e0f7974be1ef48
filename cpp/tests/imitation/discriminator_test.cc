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

// The authors' gate: G on windows of pairs, with soft labels, and its run-of-flags test.
TEST(DiscriminatorTest, WindowsPadTheSequenceStartAndSoftLabelsHoldGAtThem) {
  // A sequence of 4 steps (obs 1-D, action 1-D) starting at step 1 of the data.
  Eigen::MatrixXf obs(1, 5), act(1, 5);
  obs << 9, 1, 2, 3, 4;
  act << 9, 10, 20, 30, 40;
  const ConstMap o(obs.data(), 1, 5), a(act.data(), 1, 5);
  Eigen::MatrixXf z(6, 2);
  FillWindow(o, a, 1, 2, 3, &z, 0);  // window 3 ending at step 2: one padded slot, then steps 1, 2
  FillWindow(o, a, 1, 4, 3, &z, 1);  // ending at step 4: steps 2, 3, 4
  Eigen::MatrixXf want(6, 2);
  want << 1, 2, 0, 20, 1, 3, 10, 30, 2, 4, 20, 40;
  EXPECT_EQ(z, want);

  // Windows of 2 pairs where only the earlier pair tells the teacher (a = s) from the student
  // (a = -s): G must read the window. With labels 0.6 / 0.4 it settles at them, not at 1 / 0.
  Rng rng(5);
  const int n = 400, window = 2;
  Eigen::MatrixXf s = Eigen::MatrixXf::Random(1, n), ta = s, sa = -s;
  sa.rightCols(n / 2) = ta.rightCols(n / 2);  // the later half: the same actions
  const ConstMap so(s.data(), 1, n), tam(ta.data(), 1, n), sam(sa.data(), 1, n);
  Discriminator g(1, 1, {32, 32}, 3e-3f, rng, window);
  EXPECT_EQ(g.input_dim(), 4);
  // Sample i: the window (pair i, pair i) for the teacher; (student's pair i, teacher's pair i).
  auto teacher = [&](const std::vector<int>& idx, Eigen::MatrixXf* out, int col) {
    for (size_t k = 0; k < idx.size(); ++k) out->col(col + k) << so(0, idx[k]), tam(0, idx[k]), so(0, idx[k]), tam(0, idx[k]);
  };
  auto student = [&](const std::vector<int>& idx, Eigen::MatrixXf* out, int col) {
    for (size_t k = 0; k < idx.size(); ++k) out->col(col + k) << so(0, idx[k]), sam(0, idx[k]), so(0, idx[k]), tam(0, idx[k]);
  };
  g.TrainOn(n / 2, teacher, n / 2, student, 1500, 128, 0.6f, rng);
  Eigen::MatrixXf zt(4, n / 2), zs(4, n / 2);
  std::vector<int> idx(n / 2);
  for (int i = 0; i < n / 2; ++i) idx[i] = i;
  teacher(idx, &zt, 0);
  student(idx, &zs, 0);
  const double gt = g.MeanScore(zt), gs = g.MeanScore(zs);
  EXPECT_NEAR(gt, 0.6, 0.05);
  EXPECT_NEAR(gs, 0.4, 0.05);

  // Critical after `run` flagged windows in a row (outside 0.5 +- band); an inside one resets.
  const float scores[] = {0.5f, 0.7f, 0.2f, 0.55f, 0.1f, 0.9f, 0.8f, 0.3f};
  EXPECT_EQ(BandCriticalStep(scores, 8, 0.15f, 2), 2);
  EXPECT_EQ(BandCriticalStep(scores, 8, 0.15f, 3), 6);
  EXPECT_EQ(BandCriticalStep(scores, 8, 0.15f, 5), -1);
  EXPECT_EQ(BandCriticalStep(scores, 8, 0.45f, 1), -1);
}

}  // namespace
}  // namespace critiq
