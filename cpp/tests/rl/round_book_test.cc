// A run's bookkeeping: the stop rule holds only for the rounds it names, a row's means come from
// its sums, and only successful teacher rollouts join the bank.
#include "rl/round_book.h"

#include <gtest/gtest.h>

#include <vector>

namespace critiq {
namespace {

RetryRow Val(int round, double success) {
  RetryRow r;
  r.round = round;
  r.val_success = success;
  return r;
}

TEST(RoundBook, TargetHeldNeedsTheLastRoundsAtTheTarget) {
  const std::vector<RetryRow> rows = {Val(1, 0.97), Val(2, 0.90), Val(3, 0.96)};
  EXPECT_FALSE(TargetHeld(rows, Val(4, 0.99), 0.95, 3));  // round 2 fell below
  EXPECT_TRUE(TargetHeld(rows, Val(4, 0.99), 0.95, 2));
  EXPECT_FALSE(TargetHeld(rows, Val(4, 0.94), 0.95, 1));
  EXPECT_FALSE(TargetHeld(rows, Val(4, 1.00), 0.0, 1));  // no target: never
  EXPECT_FALSE(TargetHeld({}, Val(1, 1.00), 0.95, 3));    // not enough rounds yet
}

TEST(RoundBook, ARowsMeansComeFromItsSums) {
  RunState s;
  s.env_steps = 400;
  s.bank.capacity = 10;
  RoundSums sums;
  sums.n_stats = 4;
  sums.critic = 2.0;
  sums.ret = 3.0;
  sums.successes = 1;
  sums.initial_starts = 2;
  sums.initial_successes = 1;
  RetryRow r;
  r.train_episodes = 2;
  FillRow(s, 40, 0.2, 3, sums, &r);
  EXPECT_EQ(r.env_steps, 400);
  EXPECT_EQ(r.updates, 40);
  EXPECT_DOUBLE_EQ(r.loss_critic, 0.5);
  EXPECT_DOUBLE_EQ(r.train_return, 1.5);
  EXPECT_DOUBLE_EQ(r.train_success, 0.5);
  EXPECT_DOUBLE_EQ(r.train_success_initial, 0.5);
  EXPECT_EQ(r.skipped_updates, 3);
}

TEST(RoundBook, OnlySuccessfulTeacherRolloutsJoinTheBank) {
  RunState s;
  s.bank.capacity = 100;
  std::vector<TeacherRollout> ro(2);
  ro[0] = {true, 5, std::vector<EnvSnapshot>(3, EnvSnapshot{{0.0}, {0, 0}, 1, 0, false}), 3, 1, {}};
  ro[1] = {false, 7, std::vector<EnvSnapshot>(2, EnvSnapshot{{0.0}, {0, 0}, 1, 0, false}), 2, 1, {}};
  EXPECT_EQ(AddSuccessfulRollouts(ro, &s), 1);
  EXPECT_EQ(s.bank.items.size(), 3u);
  EXPECT_EQ(s.teacher_env_steps, 12);  // both rollouts' steps count
}

// A recurrent actor's bank: each state of a rollout (every 2nd step here) keeps its start's
// history and the features of the teacher's steps before it (2 per step).
TEST(RoundBook, ARecurrentActorsBankStatesKeepWhatWasReadBeforeThem) {
  RunState s;
  s.bank.capacity = 100;
  s.bank.histories_kept = true;
  std::vector<TeacherRollout> ro(2);
  ro[0] = {true, 5, std::vector<EnvSnapshot>(3, EnvSnapshot{{0.0}, {0, 0}, 1, 0, false}), 3, 2,
           {0, 0, 1, 1, 2, 2, 3, 3, 4, 4}};
  ro[1] = {true, 2, std::vector<EnvSnapshot>(1, EnvSnapshot{{0.0}, {0, 0}, 1, 0, false}), 1, 2, {7, 7, 8, 8}};
  const History start0 = {-1, -1}, start1 = {};
  const std::vector<const History*> starts = {&start0, &start1};
  EXPECT_EQ(AddSuccessfulRollouts(ro, &s, &starts), 2);
  ASSERT_EQ(s.bank.histories.size(), 4u);
  EXPECT_EQ(s.bank.histories[0], (History{-1, -1}));
  EXPECT_EQ(s.bank.histories[1], (History{-1, -1, 0, 0, 1, 1}));
  EXPECT_EQ(s.bank.histories[2], (History{-1, -1, 0, 0, 1, 1, 2, 2, 3, 3}));
  EXPECT_EQ(s.bank.histories[3], (History{}));
  // Without the rollouts' features it cannot say: refused.
  ro[1].features.clear();
  EXPECT_THROW(AddSuccessfulRollouts(ro, &s, &starts), std::logic_error);
}

}  // namespace
}  // namespace critiq
