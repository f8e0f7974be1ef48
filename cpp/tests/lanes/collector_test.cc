// ReTRy's lanes: a chunk is a pure function of the lane's seed and the policy; it emits one
// transition per step (one-step returns) or one per step once n-step entries close, starts
// episodes from the bank at the configured share, and offers visited states only with a bank.
#include "lanes/collector.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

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

namespace critiq {
namespace {

// A learned teacher's lanes (view teacher): the buffer holds the teacher's view; an episode that
// reaches another box also enters as that box's episode (hindsight: the one-hot swapped, the last
// step terminal with the success reward) and offers its solved state; switched starts take such a
// state with another context and a step count of 0.
TEST(Collector, HindsightRelabelsAnotherOptionsSuccessAndSwitchedStartsTakeAnotherContext) {
  LaneSetup s(1, 5);
  s.c.view = View::kTeacher;
  s.c.hindsight = true;
  s.c.switch_share = 1.0;
  StateBank solved;
  solved.capacity = 100;
  CollectContext cx = s.Context(nullptr, /*random=*/true);
  cx.settings = LaneSettingsOf(s.c);
  cx.solved = &solved;
  const int d = s.lane.env->teacher_obs_dim(), n = s.lane.env->num_options(), f = d - n;
  int relabelled = 0, offered = 0;
  Rng offer_rng(3);
  for (int chunk = 0; chunk < 200 && (relabelled == 0 || offered == 0); ++chunk) {
    Collect(s.lane, 60, cx);
    for (int t = 0; t < s.lane.n; ++t) {
      const float* o = &s.lane.obs[static_cast<size_t>(t) * d];
      int hot = -1;
      for (int i = 0; i < n; ++i) {
        if (o[f + i] == 1.0f) hot = i;
      }
      ASSERT_EQ(hot, s.lane.context[t]) << "the view's one-hot is the transition's context";
      if (s.lane.terminal[t] && s.lane.reward[t] > 5.f && hot != s.lane.env->context()) ++relabelled;
    }
    for (int k = 0; k < s.lane.n_visited; ++k) {
      const EnvSnapshot& st = s.lane.visited[k];
      ASSERT_TRUE(s.lane.env->num_options() == n);
      ++offered;
      solved.Offer(st, offer_rng);
    }
  }
  EXPECT_GT(relabelled, 0) << "no relabelled success in 12,000 random steps";
  ASSERT_GT(offered, 0);
  // Every offered state solves the option that is its context.
  std::unique_ptr<Env> probe = MakeEnv("coin", {});
  for (const EnvSnapshot& st : solved.items) {
    probe->Restore(st);
    EXPECT_TRUE(probe->SucceedsFor(st.context));
  }
  // A switched start: every episode now starts from one, in another context, at step 0.
  s.lane.in_episode = false;
  Collect(s.lane, 1, cx);
  EXPECT_TRUE(s.lane.from_bank);
  EXPECT_LE(s.lane.env->steps(), 1);
  bool solved_other = false;
  for (int j = 0; j < n; ++j) solved_other |= j != s.lane.env->context() && s.lane.hs_done[j];
  EXPECT_TRUE(solved_other) << "the start's solved option is marked done for hindsight";
}

}  // namespace
}  // namespace critiq

namespace critiq {
namespace {

// Shaping (LaneSettings::shaping): on the same random episodes, each transition's reward gains
// shaping x (the next state's potential minus this state's) for its context, and the episodes'
// returns stay the task's. The push potential rises
// along the scripted teacher's push onto the spot.
TEST(Collector, ShapingAddsThePotentialsRiseAndLeavesTheTasksReturns) {
  RetryConfig c;
  c.task = "push";
  c.method = RetryMethod::kSac;
  c.view = View::kTeacher;
  c.n_step = 1;
  c = Resolve(c);
  auto lane = [&](double shaping) {
    Lane l;
    l.env = MakeEnv(c.task, {});
    const int d = l.env->teacher_obs_dim(), na = l.env->action_dim();
    l.rng = Rng::Stream(4, 7);
    l.ring = NStepRing(1, d, na, c.sac.gamma);
    l.x.resize(d);
    l.head.resize(2 * na);
    RetryConfig cs = c;
    cs.shaping = shaping;
    CollectContext cx;
    cx.settings = LaneSettingsOf(cs);
    cx.random = true;
    Collect(l, 400, cx);  // random actions: the actor and normaliser are never read
    return l;
  };
  const Lane plain = lane(0.0), shaped = lane(100.0);
  ASSERT_EQ(plain.n, shaped.n);
  EXPECT_EQ(plain.obs, shaped.obs);
  ASSERT_EQ(plain.ended.size(), shaped.ended.size());
  ASSERT_FALSE(plain.ended.empty());
  for (size_t e = 0; e < plain.ended.size(); ++e) EXPECT_EQ(plain.ended[e].ret, shaped.ended[e].ret);
  const Env& env = *plain.env;
  const int d = env.teacher_obs_dim();
  int moved = 0;
  for (int t = 0; t < plain.n; ++t) {
    const float* o = &plain.obs[static_cast<size_t>(t) * d];
    const float* o2 = &plain.next_obs[static_cast<size_t>(t) * d];
    const int k = plain.context[t];
    const double want = plain.reward[t] + 100.0 * (env.Potential(o2, k) - env.Potential(o, k));
    ASSERT_NEAR(shaped.reward[t], want, 1e-4 * std::max(1.0, std::abs(want))) << "step " << t;
    moved += std::abs(shaped.reward[t] - plain.reward[t]) > 1e-3;
  }
  EXPECT_GT(moved, plain.n / 2) << "the random pushes move the end effector nearly every step";

  auto push = MakeEnv("push", {});
  auto teacher = MakeTeacher("push", push->num_options());
  push->ResetWithContext(11, 2);
  TeacherObs obs;
  push->TeacherObservation(&obs);
  const double start = push->Potential(obs.x.data(), 2);
  std::vector<float> a(push->action_dim());
  StepResult r;
  while (!r.done()) {
    push->TeacherObservation(&obs);
    teacher->Act(obs, a.data());
    r = push->Step(a.data());
  }
  ASSERT_TRUE(r.success);
  push->TeacherObservation(&obs);
  EXPECT_GT(push->Potential(obs.x.data(), 2), start + 0.15) << "the block went about 0.2 m to the spot";
  EXPECT_LT(push->Potential(obs.x.data(), 0), push->Potential(obs.x.data(), 2)) << "further from the other spots";
}

// A recurrent actor's lane: each stored state is the GRU's after the episode's observations
// before it (the exported student's state there, step by step) from zero at the episode's first
// stored step: an episode from the task's initial states begins with its own first step, one
// from a bank state with that state's history (steps not taken), which the student replays;
// each step taken keeps its action, reward and termination (its one-step transition's); a
// visited state's history is what the episode read before it.
TEST(Collector, ARecurrentLaneCarriesTheStudentsStateThroughItsEpisodes) {
  LaneSetup s(1, 9);
  const int d = s.lane.env->student_obs_dim(), options = s.lane.env->num_options(), f = d - options, hd = 8;
  Rng init(2);
  s.agent = std::make_unique<SacAgent>(d, s.lane.env->action_dim(), s.c.sac, init, 0, ActorMemory{f, hd});
  s.lane.ws = s.agent->actor().MakeWorkspace();
  s.lane.h.setZero(hd);
  for (int i = 0; i < d; ++i) s.norm.mean[i] = 0.1f * i, s.norm.inv_std[i] = 1.f + 0.05f * i;
  // A bank of teacher states, each with the features the teacher's episode read before it.
  StateBank bank;
  bank.capacity = 1000;
  bank.histories_kept = true;
  const auto teacher = MakeTeacher("coin", options);
  Rng bank_rng(3);
  for (int e = 0; e < 4; ++e) {
    auto env = MakeEnv("coin", {});
    env->Reset(100 + e);
    TeacherRollout ro;
    RunTeacher(*env, *teacher, 2, &ro, /*features=*/true);
    ASSERT_EQ(ro.features.size(), static_cast<size_t>(ro.steps) * f);
    for (int k = 0; k < ro.n_states; ++k) {
      const History h(ro.features.begin(), ro.features.begin() + static_cast<size_t>(k) * 2 * f);
      bank.Offer(ro.states[k], bank_rng, &h);
    }
  }
  CollectContext cx = s.Context(&bank, false);
  cx.settings.reset_share = 0.5;
  cx.settings.student_from_initial = false;
  cx.gru = &s.agent->actor_gru();
  Collect(s.lane, 600, cx);
  const Lane& l = s.lane;
  int taken = 0;
  for (int k = 0; k < l.seq_n; ++k) taken += l.seq_taken[k];
  ASSERT_EQ(taken, 600);
  ASSERT_EQ(l.n, 600);  // one-step returns: a transition per step taken
  const int na = l.env->action_dim();
  StudentNet student;
  student.memory = Memory::kGru;
  student.head = PolicyHead::kTanhGaussian;
  student.norm.mean = s.norm.mean.head(f);
  student.norm.inv_std = s.norm.inv_std.head(f);
  student.gru = *cx.gru;
  student.net = s.agent->actor();
  StudentNetPolicy policy(student);
  int from_initial = 0, from_bank = 0, transition = 0, checked = 0;
  std::vector<float> action(l.env->action_dim());
  Rng unused(0);
  for (int k = 0; k < l.seq_n; ++k) {
    const Eigen::Map<const Eigen::VectorXf> state(&l.seq_state[static_cast<size_t>(k) * hd], hd);
    if (l.seq_first[k]) {
      policy.Reset();
      ++(l.seq_taken[k] ? from_initial : from_bank);
    } else {
      ASSERT_GT(k, 0);
      EXPECT_TRUE(l.seq_taken[k] || !l.seq_taken[k - 1]) << "a history comes before the episode's own steps";
    }
    EXPECT_EQ(policy.state(), state) << "entry " << k << ": the exported student's state";
    StudentObs o;
    o.x = Eigen::Map<const Eigen::VectorXf>(&l.seq_obs[static_cast<size_t>(k) * d], f);
    policy.ActStudent(o, unused, action.data());
    if (!l.seq_taken[k]) {
      for (int i = f; i < d; ++i) EXPECT_EQ(l.seq_obs[static_cast<size_t>(k) * d + i], 0.f) << "a history has no flags";
      continue;
    }
    // The step's one-step transition: the same action, reward and termination.
    for (int i = 0; i < na; ++i) {
      EXPECT_EQ(l.seq_act[static_cast<size_t>(k) * na + i], l.act[static_cast<size_t>(transition) * na + i]);
    }
    EXPECT_EQ(l.seq_reward[k], l.reward[transition]);
    EXPECT_EQ(l.seq_terminal[k], l.terminal[transition]);
    ++checked;
    ++transition;
  }
  EXPECT_GE(from_initial, 3);
  EXPECT_GE(from_bank, 3);
  EXPECT_EQ(checked, 600);
  // Visited states: offered with the features read before them.
  ASSERT_GT(l.n_visited, 0);
  for (int v = 0; v < l.n_visited; ++v) EXPECT_EQ(l.visited_history[v].size() % f, 0u);
}

}  // namespace
}  // namespace critiq
