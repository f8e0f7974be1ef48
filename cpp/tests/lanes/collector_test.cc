// ReTRy's lanes: a chunk is a pure function of the lane's seed and the policy; it emits one
// transition per step (one-step returns) or one per step once n-step entries close, starts
// episodes from the bank at the configured share, and offers visited states only with a bank.
#include "lanes/collector.h"

#include <gtest/gtest.h>

#include "eval/rollout.h"
#include "rl/retry_config.h"
#include "sac/sac.h"
#include "tasks.h"

namespace critiq {
namespace {

struct LaneSetup {
  RetryConfig c;
  std::unique_ptr<SacAgent> agent;
  Normalizer norm;
  Lane lane;

  LaneSetup(int n_step, uint64_t lane_seed) {
    ApplyPreset("coin-small", &c);
    c.n_step = n_step;
    c.state_stride = 5;
    c = Resolve(c);
    Rng init(1);
    auto probe = MakeEnv(c.task, {});
    const int d = probe->student_obs_dim(), na = probe->action_dim();
    agent = std::make_unique<SacAgent>(d, na, c.sac, init);
    norm = Normalizer::Identity(d);
    lane.env = std::move(probe);
    lane.rng = Rng::Stream(lane_seed, 7);
    lane.ws = agent->actor().MakeWorkspace();
    lane.ring = NStepRing(c.n_step, d, na, c.sac.gamma);
    lane.x.resize(d);
    lane.head.resize(2 * na);
  }
  CollectContext Context(const StateBank* bank, bool random) const {
    CollectContext cx;
    cx.settings = LaneSettingsOf(c);
    cx.actor = &agent->actor();
    cx.norm = &norm;
    cx.bank = bank;
    cx.random = random;
    return cx;
  }
};

TEST(Collector, AChunkIsAPureFunctionOfTheLaneSeedAndContinuesAcrossChunks) {
  for (bool random : {true, false}) {
    LaneSetup a(1, 5), b(1, 5), other(1, 6);
    Collect(a.lane, 290, a.Context(nullptr, random));
    Collect(b.lane, 290, b.Context(nullptr, random));
    Collect(other.lane, 290, other.Context(nullptr, random));
    EXPECT_EQ(a.lane.n, 290);  // one-step: one transition per step
    EXPECT_EQ(a.lane.obs, b.lane.obs);
    EXPECT_EQ(a.lane.act, b.lane.act);
    EXPECT_EQ(a.lane.reward, b.lane.reward);
    EXPECT_NE(a.lane.act, other.lane.act);
    EXPECT_EQ(a.lane.n_visited, 0);  // no bank: nothing offered to D_student
    // Episode bookkeeping: ended lengths plus the open episode's steps make up the chunk.
    int ended_steps = 0;
    for (const EpisodeEnd& e : a.lane.ended) ended_steps += e.length;
    EXPECT_EQ(ended_steps + (a.lane.in_episode ? a.lane.ep_length : 0), 290);
    EXPECT_FALSE(a.lane.ended.empty());
    // The next chunk continues the open episode rather than restarting it.
    const int open = a.lane.ep_length;
    const bool was_open = a.lane.in_episode;
    Collect(a.lane, 1, a.Context(nullptr, random));
    if (was_open) {
      EXPECT_EQ(a.lane.ep_length, open + 1);
    }
  }
}

TEST(Collector, NStepTransitionsCoverEveryStepOnceEpisodesEnd) {
  LaneSetup s(5, 9);
  Collect(s.lane, 600, s.Context(nullptr, true));
  int total = 0;
  for (int t = 0; t < s.lane.n; ++t) {
    ASSERT_GE(s.lane.steps[t], 1);
    ASSERT_LE(s.lane.steps[t], 5);
    total += 1;
  }
  // Entries still open in the ring are the only steps without a transition yet.
  EXPECT_EQ(total + s.lane.ring.open(), 600);
}

TEST(Collector, EpisodesStartFromTheBankAtOneMinusResetShareAndOfferVisitedStates) {
  LaneSetup s(1, 3);
  s.c.reset_share = 0.25;
  // A bank of teacher states.
  StateBank bank;
  bank.capacity = 1000;
  auto env = MakeEnv(s.c.task, {});
  auto teacher = MakeTeacher(s.c.task, env->num_options());
  Rng rng(2);
  for (int e = 0; e < 20; ++e) {
    env->Reset(100 + e);
    TeacherRollout r;
    RunTeacher(*env, *teacher, 3, &r);
    for (int i = 0; i < r.n_states; ++i) bank.Offer(r.states[i], rng);
  }
  Collect(s.lane, 20000, s.Context(&bank, true));
  int from_bank = 0;
  for (const EpisodeEnd& e : s.lane.ended) from_bank += e.from_bank;
  const double share = static_cast<double>(from_bank) / s.lane.ended.size();
  EXPECT_NEAR(share, 0.75, 0.06) << s.lane.ended.size() << " episodes";
  // Every 5th state of the episodes that started from the task's initial states (the default
  // student_from_initial), none of those from the bank.
  int expected = 0;
  for (const EpisodeEnd& e : s.lane.ended) expected += e.from_bank ? 0 : (e.length + 4) / 5;
  if (s.lane.in_episode && !s.lane.from_bank) expected += (s.lane.ep_length + 4) / 5;
  EXPECT_EQ(s.lane.n_visited, expected);
  EXPECT_GT(expected, 0);
}

}  // namespace
}  // namespace critiq
