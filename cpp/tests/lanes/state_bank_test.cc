// ReTRy's state banks: the per-level counts follow every offer and replacement, and sampling by
// level gives each level the same share however few states it has.
#include "lanes/state_bank.h"

#include <gtest/gtest.h>

namespace critiq {
namespace {

EnvSnapshot AtLevel(int level, int options = 4) {
  EnvSnapshot s;
  s.tried.assign(options, 0);
  for (int i = 0; i < level; ++i) s.tried[i] = 1;
  s.steps = 17;
  s.done = true;
  return s;
}

TEST(StateBankTest, CountsFollowOffersAndReplacementsAndMatchARecount) {
  for (bool reservoir : {false, true}) {
    StateBank b;
    b.capacity = 50;
    b.reservoir = reservoir;
    Rng rng(3);
    for (int i = 0; i < 400; ++i) b.Offer(AtLevel(i % 7 == 0 ? 3 : i % 2), rng);
    ASSERT_EQ(b.items.size(), 50u);
    EXPECT_EQ(b.offered, 400);
    std::vector<int64_t> direct(4, 0);
    for (const EnvSnapshot& s : b.items) {
      ++direct[TriedLevel(s)];
      EXPECT_EQ(s.steps, 0);  // a reset gets a full horizon
      EXPECT_FALSE(s.done);
    }
    EXPECT_EQ(b.level_count, direct);
    const std::string shares = b.LevelShares();
    b.Recount();  // what a resumed run computes from the loaded states
    EXPECT_EQ(b.level_count, direct);
    EXPECT_EQ(b.LevelShares(), shares);
  }
}

TEST(StateBankTest, SamplingByLevelGivesEveryPresentLevelAnEqualShare) {
  StateBank b;
  b.capacity = 2000;
  Rng rng(5);
  for (int i = 0; i < 1970; ++i) b.Offer(AtLevel(0), rng);
  for (int i = 0; i < 20; ++i) b.Offer(AtLevel(1), rng);
  for (int i = 0; i < 10; ++i) b.Offer(AtLevel(3), rng);  // level 2 absent
  EXPECT_EQ(b.LevelShares(), "0.98/0.01/0.00/0.01");
  std::vector<int> uniform(5, 0), by_level(5, 0);
  const int n = 30000;
  for (int i = 0; i < n; ++i) {
    ++uniform[TriedLevel(b.Sample(rng, false))];
    ++by_level[TriedLevel(b.Sample(rng, true))];
  }
  EXPECT_NEAR(uniform[3] / double(n), 0.005, 0.002);
  EXPECT_EQ(by_level[2], 0);
  for (int level : {0, 1, 3}) EXPECT_NEAR(by_level[level] / double(n), 1.0 / 3.0, 0.02) << level;
  // The draws are a function of the generator's state and the items.
  Rng r1(9), r2(9);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(&b.Sample(r1, true), &b.Sample(r2, true));
}

}  // namespace
}  // namespace critiq
