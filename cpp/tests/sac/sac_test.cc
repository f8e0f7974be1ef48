// SAC: the replay buffer, finite-difference checks of the critic and actor gradients (through
// the tanh squashing and the log-std clamp), bootstrapping only on truncation, the temperature,
// NaN batches that leave the networks untouched, checkpoint round trips, and (slow) learning
// Pendulum-v1 to the stable-baselines3 range within 20,000 steps.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <set>
#include <sstream>

#include "rl/retry.h"
#include "sac/replay_buffer.h"
#include "sac/sac.h"
#include "sac/sac_test_util.h"

namespace critiq {
namespace {

constexpr int kObs = 3, kAct = 2;

// Random transitions; with contexts > 1 each gets a random hidden context (else 0).
ReplayBuffer RandomBuffer(int n, Rng& rng, double terminal_share = 0.2, int contexts = 1) {
  ReplayBuffer buf(kObs, kAct, n);
  for (int i = 0; i < n; ++i) {
    float o[kObs], o2[kObs], a[kAct];
    for (float& v : o) v = static_cast<float>(rng.Uniform(-1, 1));
    for (float& v : o2) v = static_cast<float>(rng.Uniform(-1, 1));
    for (float& v : a) v = static_cast<float>(rng.Uniform(-0.9, 0.9));
    const bool terminal = rng.Uniform() < terminal_share;  // drawn first, as GCC evaluated them before
    const float r = static_cast<float>(rng.Uniform(-1, 1));
    buf.Add(o, a, r, o2, terminal, 1, contexts > 1 ? rng.UniformInt(contexts) : 0);
  }
  return buf;
}

using testutil::SmallConfig;

TEST(ReplayBufferTest, RingKeepsTheNewestAndSamplesWhatIsStored) {
  ReplayBuffer buf(1, 1, 4);
  for (int i = 0; i < 6; ++i) {
    const float o = static_cast<float>(i), a = 0.5f, o2 = o + 0.5f;
    buf.Add(&o, &a, static_cast<float>(10 * i), &o2, i == 5);
  }
  EXPECT_EQ(buf.size(), 4);
  Rng rng(0);
  TransitionBatch b;
  buf.Sample(rng, 400, &b);
  ASSERT_EQ(b.size(), 400);
  std::set<int> seen;
  for (int k = 0; k < b.size(); ++k) {
    const int i = static_cast<int>(b.obs(0, k));
    seen.insert(i);
    EXPECT_EQ(b.reward(0, k), 10.f * i);
    EXPECT_EQ(b.next_obs(0, k), i + 0.5f);
    EXPECT_EQ(b.terminal(0, k), i == 5 ? 1.f : 0.f);
  }
  EXPECT_EQ(seen, (std::set<int>{2, 3, 4, 5}));  // 0 and 1 were overwritten
}

TEST(ReplayBufferTest, SaveLoadRoundTripAndTruncation) {
  Rng rng(1);
  ReplayBuffer a = RandomBuffer(50, rng);
  std::stringstream ss;
  a.SaveTo(ss);
  ReplayBuffer b(kObs, kAct, 50);
  b.LoadFrom(ss, "test");
  EXPECT_EQ(b.size(), 50);
  Rng r1(3), r2(3);
  TransitionBatch x, y;
  a.Sample(r1, 64, &x);
  b.Sample(r2, 64, &y);
  EXPECT_EQ(x.obs, y.obs);
  EXPECT_EQ(x.reward, y.reward);
  EXPECT_EQ(x.terminal, y.terminal);
  const std::string bytes = ss.str();
  std::stringstream cut(bytes.substr(0, bytes.size() / 2));
  ReplayBuffer c(kObs, kAct, 50);
  try {
    c.LoadFrom(cut, "cut");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
  }
  ReplayBuffer wrong(kObs, kAct + 1, 50);
  std::stringstream again(bytes);
  EXPECT_THROW(wrong.LoadFrom(again, "x"), std::runtime_error);
}

// The episode's context travels with each transition, through sampling and a checkpoint; a
// version-2 buffer file (before the context column) reads as context 0.
TEST(ReplayBufferTest, ContextIsSampledAndSavedWithItsTransition) {
  ReplayBuffer buf(1, 1, 8);
  for (int i = 0; i < 8; ++i) {
    const float o = static_cast<float>(i), a = 0.f;
    buf.Add(&o, &a, 0.f, &o, false, 1, i % 3);
  }
  std::stringstream ss;
  buf.SaveTo(ss);
  ReplayBuffer back(1, 1, 8);
  back.LoadFrom(ss, "test");
  Rng rng(5);
  TransitionBatch b;
  back.Sample(rng, 100, &b);
  for (int k = 0; k < b.size(); ++k) EXPECT_EQ(b.context(0, k), static_cast<float>(static_cast<int>(b.obs(0, k)) % 3));

  // Version 2: the same header and columns, without the context column.
  std::string bytes = ss.str();
  const uint32_t v2 = 2;
  std::memcpy(&bytes[8], &v2, sizeof v2);
  bytes.resize(bytes.size() - 8 * sizeof(float));
  std::stringstream old(bytes);
  ReplayBuffer from_v2(1, 1, 8);
  from_v2.LoadFrom(old, "v2");
  from_v2.Sample(rng, 100, &b);
  for (int k = 0; k < b.size(); ++k) EXPECT_EQ(b.context(0, k), 0.f);
}

using testutil::CheckGradient;

// Blind critics, and asymmetric ones, whose input has the context's one-hot between the
// observation and the action: the critics' gradient and the actor's through them.
TEST(SacTest, CriticGradientMatchesFiniteDifferences) {
  struct Case {
    int context_dim;
    uint64_t seed, fixed_seed;
  };
  for (const Case k : {Case{0, 2, 11}, Case{3, 21, 22}}) {
    Rng rng(k.seed);
    SacAgent agent(kObs, kAct, SmallConfig(), rng, k.context_dim);
    EXPECT_EQ(agent.q1().input_dim(), kObs + k.context_dim + kAct);
    EXPECT_EQ(agent.actor().input_dim(), kObs);
    ReplayBuffer buf = RandomBuffer(64, rng, 0.2, std::max(1, k.context_dim));
    TransitionBatch b;
    buf.Sample(rng, 32, &b);
    const Rng fixed(k.fixed_seed);
    CheckGradient(agent.mutable_q1(), [&]() {
      Rng r = fixed;
      return agent.CriticLossAndGrads(b, r, nullptr);
    }, k.context_dim > 0 ? "asymmetric critic" : "critic");
    if (k.context_dim > 0) {
      CheckGradient(agent.mutable_actor(), [&]() {
        Rng r = fixed;
        return agent.ActorLossAndGrads(b, r, nullptr);
      }, "actor through asymmetric critics");
    }
  }
}

// The same observation and action pay +1 in context 0 and -1 in context 1: a critic that sees
// the context fits both, one that does not can only learn their mean (loss near 1).
TEST(SacTest, AsymmetricCriticTellsHiddenContextsApart) {
  auto final_loss = [](int context_dim) {
    Rng rng(23);
    SacConfig c = SmallConfig();
    c.critic_lr = 3e-3f;
    SacAgent agent(kObs, kAct, c, rng, context_dim);
    ReplayBuffer buf(kObs, kAct, 64);
    const float o[kObs] = {0.2f, -0.1f, 0.4f}, a[kAct] = {0.3f, -0.3f};
    for (int i = 0; i < 64; ++i) buf.Add(o, a, i % 2 == 0 ? 1.f : -1.f, o, true, 1, i % 2);
    TransitionBatch b;
    UpdateExtras x;
    x.critics_only = true;
    double loss = 0.0;
    for (int k = 0; k < 600; ++k) {
      buf.Sample(rng, 32, &b);
      const SacStats st = agent.Update(b, rng, x);
      EXPECT_FALSE(st.skipped);
      if (k >= 500) loss += st.critic_loss / 100;
    }
    return loss;
  };
  const double symmetric = final_loss(0), asymmetric = final_loss(2);
  std::printf("critic loss over the last 100 updates: %.4f without the context, %.4f with it\n", symmetric, asymmetric);
  EXPECT_GT(symmetric, 0.7);
  EXPECT_LT(asymmetric, 0.05);
}

TEST(SacTest, ActorGradientMatchesFiniteDifferences) {
  // Q-dominated (small alpha), entropy-dominated (large alpha), and with most log-stds clamped
  // (no gradient there).
  for (auto [alpha, log_std_max] : {std::pair{0.01f, 2.0f}, {3.0f, 2.0f}, {0.3f, -1.5f}}) {
    Rng rng(3);
    SacConfig c = SmallConfig();
    c.init_alpha = alpha;
    c.log_std_max = log_std_max;
    SacAgent agent(kObs, kAct, c, rng);
    ReplayBuffer buf = RandomBuffer(64, rng);
    TransitionBatch b;
    buf.Sample(rng, 32, &b);
    const Rng fixed(12);
    CheckGradient(agent.mutable_actor(), [&]() {
      Rng r = fixed;
      return agent.ActorLossAndGrads(b, r, nullptr);
    }, "actor");
  }
}

// The head start's BC term: its gradient, alone and added to the SAC actor's.
TEST(SacTest, BcGradientMatchesFiniteDifferences) {
  Rng rng(13);
  SacAgent agent(kObs, kAct, SmallConfig(), rng);
  ReplayBuffer buf = RandomBuffer(64, rng);
  TransitionBatch b;
  buf.Sample(rng, 32, &b);
  Eigen::MatrixXf obs = Eigen::MatrixXf::Random(kObs, 32), act = 0.8f * Eigen::MatrixXf::Random(kAct, 32);
  const float w = 2.5f;
  CheckGradient(agent.mutable_actor(), [&]() {
    agent.mutable_actor().ZeroGrad();
    return w * agent.AddBcGrads(obs, act, w);
  }, "bc");
  const Rng fixed(14);
  CheckGradient(agent.mutable_actor(), [&]() {
    Rng r = fixed;
    const double sac = agent.ActorLossAndGrads(b, r, nullptr);
    return sac + w * agent.AddBcGrads(obs, act, w);
  }, "actor + bc");
  act(0, 0) = 1.f;  // a saturated teacher action: atanh of the clipped one
  act(1, 3) = -1.f;
  CheckGradient(agent.mutable_actor(), [&]() {
    agent.mutable_actor().ZeroGrad();
    return w * agent.AddBcGrads(obs, act, w, true);
  }, "bc before tanh");
}

// Where the actor's action saturates, the BC term on actions has almost no gradient; before the
// tanh it pulls the mean back all the same.
TEST(SacTest, BcBeforeTanhHoldsSaturatedActions) {
  Rng rng(17);
  SacAgent agent(kObs, kAct, SmallConfig(), rng);
  DenseLayer& out = agent.mutable_actor().layer(agent.actor().num_layers() - 1);
  out.w.setZero();
  out.b.head(kAct).setConstant(8.f);  // mean 8: tanh = 1 - 2e-7
  Eigen::MatrixXf obs = Eigen::MatrixXf::Random(kObs, 16), act = Eigen::MatrixXf::Constant(kAct, 16, 0.9f);
  auto bias_grad = [&](bool pre_tanh) {
    agent.mutable_actor().ZeroGrad();
    agent.AddBcGrads(obs, act, 1.f, pre_tanh);
    return std::abs(out.db(0));
  };
  EXPECT_LT(bias_grad(false), 1e-5);
  EXPECT_GT(bias_grad(true), 1.0);  // 2 (8 - atanh 0.9) / A
}

TEST(SacTest, CriticsOnlyUpdateHoldsTheActorAndTemperature) {
  Rng rng(15);
  SacAgent agent(kObs, kAct, SmallConfig(), rng);
  ReplayBuffer buf = RandomBuffer(64, rng);
  TransitionBatch b;
  buf.Sample(rng, 32, &b);
  const std::vector<float> actor = agent.actor().GetParams(), q1 = agent.q1().GetParams();
  const float alpha = agent.alpha();
  UpdateExtras x;
  x.critics_only = true;
  for (int k = 0; k < 5; ++k) EXPECT_FALSE(agent.Update(b, rng, x).skipped);
  EXPECT_EQ(agent.actor().GetParams(), actor);
  EXPECT_EQ(agent.alpha(), alpha);
  EXPECT_NE(agent.q1().GetParams(), q1);
  EXPECT_EQ(agent.updates(), 5);
  agent.Update(b, rng);
  EXPECT_NE(agent.actor().GetParams(), actor);
  EXPECT_NE(agent.alpha(), alpha);
}

TEST(SacTest, BcTermPullsTheActorsActionToTheTeachers) {
  Rng rng(16);
  SacConfig c = SmallConfig();
  c.actor_lr = 3e-3f;
  SacAgent agent(kObs, kAct, c, rng);
  ReplayBuffer buf = RandomBuffer(64, rng);
  TransitionBatch b;
  Eigen::MatrixXf obs = Eigen::MatrixXf::Random(kObs, 32);
  Eigen::MatrixXf act(kAct, 32);
  act.row(0) = 0.6f * obs.row(0).array().sin().matrix();  // a smooth teacher
  act.row(1) = -0.5f * obs.row(1);
  UpdateExtras x;
  x.bc_obs = &obs;
  x.bc_act = &act;
  x.bc_weight = 50.f;  // the term dominates the SAC loss
  double first = 0.0, last = 0.0;
  for (int k = 0; k < 400; ++k) {
    buf.Sample(rng, 32, &b);
    const SacStats st = agent.Update(b, rng, x);
    ASSERT_FALSE(st.skipped);
    if (k == 0) first = st.bc_loss;
    last = st.bc_loss;
  }
  EXPECT_GT(first, 0.02);
  EXPECT_LT(last, 0.25 * first);
}

// The transition (o, a, r = 1.5, o2) as a one-sample batch, terminal or truncated, and the
// critics' Q1(o, a), Q2(o, a) before any update.
struct OneStep {
  TransitionBatch batch;
  float q1, q2;
};

OneStep OneTransition(const SacAgent& agent, bool terminal, Rng& rng) {
  const float o[kObs] = {0.1f, -0.2f, 0.3f}, o2[kObs] = {0.4f, 0.5f, -0.6f}, a[kAct] = {0.2f, -0.1f};
  ReplayBuffer buf(kObs, kAct, 1);
  buf.Add(o, a, 1.5f, o2, terminal);
  OneStep s;
  buf.Sample(rng, 1, &s.batch);
  InferWorkspace ws = agent.q1().MakeWorkspace();
  const float x[kObs + kAct] = {o[0], o[1], o[2], a[0], a[1]};
  agent.q1().Infer(x, &s.q1, &ws);
  agent.q2().Infer(x, &s.q2, &ws);
  return s;
}

TEST(SacTest, TerminalStepsDoNotBootstrapTruncatedOnesDo) {
  Rng rng(4);
  SacConfig c = SmallConfig();
  c.gamma = 0.9f;
  SacAgent agent(kObs, kAct, c, rng);
  const OneStep t = OneTransition(agent, true, rng), u = OneTransition(agent, false, rng);
  // Terminal: the loss is 0.5 ((Q1 - r)^2 + (Q2 - r)^2) exactly.
  Rng r1(5), r2(5);
  const double lt = agent.CriticLossAndGrads(t.batch, r1, nullptr);
  EXPECT_NEAR(lt, 0.5 * ((t.q1 - 1.5) * (t.q1 - 1.5) + (t.q2 - 1.5) * (t.q2 - 1.5)), 1e-5);
  const double lu = agent.CriticLossAndGrads(u.batch, r2, nullptr);
  EXPECT_GT(std::abs(lu - lt), 1e-4);  // the truncated step adds gamma x the soft value of s'
}

// q_max clips the target: a terminal reward of 1.5 above q_max = 0.5 trains Q towards 0.5.
TEST(SacTest, TargetsAreClippedToQMax) {
  Rng rng(4);
  SacConfig c = SmallConfig();
  c.q_max = 0.5f;
  SacAgent agent(kObs, kAct, c, rng);
  const OneStep t = OneTransition(agent, true, rng);
  Rng r1(5);
  EXPECT_NEAR(agent.CriticLossAndGrads(t.batch, r1, nullptr),
              0.5 * ((t.q1 - 0.5) * (t.q1 - 0.5) + (t.q2 - 0.5) * (t.q2 - 0.5)), 1e-5);
  c.q_max = std::nanf("");
  EXPECT_THROW(Validate(c), std::invalid_argument);
}

TEST(SacTest, NanBatchIsSkippedAndLeavesTheNetworksAsTheyWere) {
  Rng rng(6);
  SacAgent agent(kObs, kAct, SmallConfig(), rng);
  ReplayBuffer buf = RandomBuffer(64, rng);
  TransitionBatch b;
  buf.Sample(rng, 32, &b);
  agent.Update(b, rng);
  const std::vector<float> actor = agent.actor().GetParams(), q1 = agent.q1().GetParams();
  const float alpha = agent.alpha();
  b.reward(0, 3) = std::numeric_limits<float>::quiet_NaN();
  const SacStats st = agent.Update(b, rng);
  EXPECT_TRUE(st.skipped);
  EXPECT_EQ(agent.skipped_updates(), 1);
  EXPECT_EQ(agent.updates(), 1);
  EXPECT_EQ(agent.actor().GetParams(), actor);
  EXPECT_EQ(agent.q1().GetParams(), q1);
  EXPECT_EQ(agent.alpha(), alpha);
  EXPECT_TRUE(agent.AllFinite());
  b.reward(0, 3) = 0.f;
  b.obs(1, 7) = std::numeric_limits<float>::infinity();
  EXPECT_TRUE(agent.Update(b, rng).skipped);
  EXPECT_TRUE(agent.AllFinite());
}

TEST(SacTest, TemperatureFollowsTheEntropyTarget) {
  // With a target far above the policy's entropy alpha grows; far below, it shrinks.
  for (float per_dim : {5.0f, -5.0f}) {
    Rng rng(7);
    SacConfig c = SmallConfig();
    c.target_entropy_per_dim = per_dim;
    c.alpha_lr = 1e-2f;
    SacAgent agent(kObs, kAct, c, rng);
    EXPECT_FLOAT_EQ(agent.target_entropy(), per_dim * kAct);
    ReplayBuffer buf = RandomBuffer(256, rng);
    TransitionBatch b;
    const float before = agent.alpha();
    for (int i = 0; i < 50; ++i) {
      buf.Sample(rng, 64, &b);
      agent.Update(b, rng);
    }
    if (per_dim > 0) {
      EXPECT_GT(agent.alpha(), before * 1.3f);
    } else {
      EXPECT_LT(agent.alpha(), before / 1.3f);
    }
  }
}

TEST(SacTest, TemperatureLearningRateZeroHoldsAlphaFixed) {
  // The same far-above target that grows alpha above leaves it at init-alpha when its rate is 0.
  Rng rng(7);
  SacConfig c = SmallConfig();
  c.target_entropy_per_dim = 5.0f;
  c.alpha_lr = 0.f;
  c.init_alpha = 0.01f;
  SacAgent agent(kObs, kAct, c, rng);
  const float before = agent.alpha();
  ReplayBuffer buf = RandomBuffer(256, rng);
  TransitionBatch b;
  for (int i = 0; i < 50; ++i) {
    buf.Sample(rng, 64, &b);
    EXPECT_FALSE(agent.Update(b, rng).skipped);
  }
  EXPECT_EQ(agent.alpha(), before);
  EXPECT_NEAR(before, 0.01f, 1e-6f);
}

TEST(SacTest, CheckpointRoundTripContinuesBitForBit) {
  Rng rng(8);
  SacAgent a(kObs, kAct, SmallConfig(), rng);
  ReplayBuffer buf = RandomBuffer(128, rng);
  TransitionBatch b;
  for (int i = 0; i < 10; ++i) {
    buf.Sample(rng, 32, &b);
    a.Update(b, rng);
  }
  std::stringstream ss;
  a.SaveTo(ss);
  Rng other(99);
  SacAgent c(kObs, kAct, SmallConfig(), other);
  c.LoadFrom(ss, "test");
  Rng ra = rng, rc = rng;
  for (int i = 0; i < 5; ++i) {
    Rng batch_rng(i);
    buf.Sample(batch_rng, 32, &b);
    a.Update(b, ra);
    c.Update(b, rc);
  }
  EXPECT_EQ(a.actor().GetParams(), c.actor().GetParams());
  EXPECT_EQ(a.q2().GetParams(), c.q2().GetParams());
  EXPECT_EQ(a.alpha(), c.alpha());
  EXPECT_EQ(a.updates(), c.updates());
  const std::string bytes = ss.str();
  std::stringstream cut(bytes.substr(0, bytes.size() - 9));
  SacAgent d(kObs, kAct, SmallConfig(), other);
  EXPECT_THROW(d.LoadFrom(cut, "cut"), std::runtime_error);
}

TEST(SacTest, ActionsAreSquashedAndDeterministicIsTanhOfTheMean) {
  Rng rng(9);
  SacAgent agent(kObs, kAct, SmallConfig(), rng);
  InferWorkspace ws = agent.actor().MakeWorkspace();
  const float o[kObs] = {0.3f, -0.7f, 2.0f};
  float head[2 * kAct], a[kAct], mean[2 * kAct];
  agent.actor().Infer(o, mean, &ws);
  ActTanhGaussian(agent.actor(), o, true, -20.f, 2.f, rng, &ws, head, a);
  for (int i = 0; i < kAct; ++i) EXPECT_FLOAT_EQ(a[i], std::tanh(mean[i]));
  for (int k = 0; k < 100; ++k) {
    ActTanhGaussian(agent.actor(), o, false, -20.f, 2.f, rng, &ws, head, a);
    for (float v : a) {
      EXPECT_GT(v, -1.f);
      EXPECT_LT(v, 1.f);
    }
  }
}

// The benchmark's flop count, by hand for Pendulum (3 observations, 1 action) with 64 x 64: one
// actor forward 3*64 + 64*64 + 64*2 = 4416 multiply-adds, one critic forward 4*64 + 64*64 + 64 =
// 4416; the update runs 2 actor and 6 critic forwards, 2 critic and 1 actor backward (2x a
// forward, less the first layer's input gradient: 4*64 for a critic, 3*64 for the actor) and 2
// action gradients (a critic backward less its dw and its 3 observation columns: 4416 - 3*64).
TEST(SacTest, UpdateMultiplyAddsCountEveryProduct) {
  Rng rng(1);
  SacConfig c;
  c.hidden = {64, 64};
  c.gamma = 0.99f;
  SacAgent agent(3, 1, c, rng);
  EXPECT_EQ(agent.UpdateMultiplyAddsPerSample(), 2 * 4416 + 6 * 4416 + 2 * (2 * 4416 - 4 * 64) +
                                                     (2 * 4416 - 3 * 64) + 2 * (4416 - 3 * 64));
}

// n-step transitions: discounted reward sums, bootstrap steps, a flush at episode ends, and the
// plain transition when n = 1.
TEST(NStepRingTest, SumsDiscountedRewardsAndFlushesAtEpisodeEnds) {
  struct T {
    float obs, act, reward, next_obs;
    bool terminal;
    int steps;
  };
  std::vector<T> got;
  auto emit = [&](const float* o, const float* a, float r, const float* o2, bool terminal, int k) {
    got.push_back({o[0], a[0], r, o2[0], terminal, k});
  };
  const float g = 0.5f;
  NStepRing ring(3, 1, 1, g);
  // Episode 1: five steps, truncated at the end. Observations 0..5, actions 10+t, rewards 1+t.
  for (int t = 0; t < 5; ++t) {
    const float o = static_cast<float>(t), o2 = o + 1;
    ring.Open(&o)[0] = 10.f + t;
    ring.Close(1.f + t, &o2, false, t == 4, emit);
  }
  ASSERT_EQ(got.size(), 5u);
  EXPECT_EQ(ring.open(), 0);
  // obs 0: rewards 1, 2, 3 -> 1 + 0.5 * 2 + 0.25 * 3, bootstrap from obs 3 after 3 steps.
  EXPECT_FLOAT_EQ(got[0].reward, 1.f + g * 2.f + g * g * 3.f);
  EXPECT_EQ(got[0].next_obs, 3.f);
  EXPECT_EQ(got[0].steps, 3);
  EXPECT_EQ(got[0].act, 10.f);
  EXPECT_FLOAT_EQ(got[2].reward, 3.f + g * 4.f + g * g * 5.f);
  // The horizon cut the last two short: 2 steps and 1 step, both bootstrapping from obs 5.
  EXPECT_FLOAT_EQ(got[3].reward, 4.f + g * 5.f);
  EXPECT_EQ(got[3].steps, 2);
  EXPECT_EQ(got[4].reward, 5.f);
  EXPECT_EQ(got[4].steps, 1);
  EXPECT_EQ(got[4].next_obs, 5.f);
  EXPECT_FALSE(got[4].terminal);
  // Episode 2 ends by a terminal event after two steps: both entries are terminal.
  got.clear();
  for (int t = 0; t < 2; ++t) {
    const float o = 100.f + t, o2 = o + 1;
    ring.Open(&o)[0] = 0.f;
    ring.Close(-1.f, &o2, t == 1, t == 1, emit);
  }
  ASSERT_EQ(got.size(), 2u);
  EXPECT_TRUE(got[0].terminal && got[1].terminal);
  EXPECT_FLOAT_EQ(got[0].reward, -1.f - g);
  EXPECT_EQ(got[1].reward, -1.f);
  // n = 1: every step is its own transition, the reward unchanged.
  NStepRing one(1, 1, 1, 0.99f);
  got.clear();
  const float o = 7.f, o2 = 8.f;
  one.Open(&o)[0] = 1.f;
  one.Close(0.3f, &o2, false, false, emit);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].reward, 0.3f);
  EXPECT_EQ(got[0].steps, 1);
}

// A checkpointed ring continues exactly where it was.
TEST(NStepRingTest, SaveAndLoadKeepOpenEntries) {
  NStepRing a(4, 2, 1, 0.9f), b(4, 2, 1, 0.9f);
  std::vector<float> ra, rb;
  auto ea = [&](const float*, const float*, float r, const float*, bool, int) { ra.push_back(r); };
  auto eb = [&](const float*, const float*, float r, const float*, bool, int) { rb.push_back(r); };
  const float o[2] = {1.f, 2.f};
  for (int t = 0; t < 2; ++t) {
    a.Open(o)[0] = 0.f;
    a.Close(1.f + t, o, false, false, ea);
  }
  std::stringstream ss;
  a.SaveTo(ss);
  b.LoadFrom(ss, "test");
  EXPECT_EQ(b.open(), 2);
  for (int t = 2; t < 6; ++t) {
    a.Open(o)[0] = 0.f;
    a.Close(1.f + t, o, false, t == 5, ea);
    b.Open(o)[0] = 0.f;
    b.Close(1.f + t, o, false, t == 5, eb);
  }
  EXPECT_EQ(ra, rb);
  EXPECT_EQ(ra.size(), 6u);
  std::stringstream cut(ss.str().substr(0, 10));
  EXPECT_THROW(b.LoadFrom(cut, "cut"), std::runtime_error);
}

RetryConfig PendulumConfig(uint64_t seed) {
  RetryConfig c;
  ApplyPreset("pendulum-sb3", &c);  // one-step SAC, lr 1e-3, no normaliser, one lane
  c.seed = seed;
  c.steps = 20000;
  c.rounds = 10;
  c.warmup = 100;
  c.batch = 256;
  c.sac.hidden = {64, 64};
  c.val_episodes = 50;  // 10 can miss the starts a policy cannot swing up from
  c.eval_episodes = 100;
  return c;
}

// The learner's yardstick: stable-baselines3's SAC reaches about -150 to -200 on Pendulum-v1 in
// 20,000 steps (its rl-zoo settings: lr 1e-3, batch 256, learning_starts 100).
class PendulumSeeds : public ::testing::TestWithParam<uint64_t> {};

TEST_P(PendulumSeeds, ReachesMinus250In20kSteps) {
  RunOptions run;
  run.progress = false;
  const RetryResult r = TrainRetry(PendulumConfig(GetParam()), "", run);
  std::printf("seed %llu: test return %.1f\n", static_cast<unsigned long long>(GetParam()), r.test.mean_return);
  EXPECT_EQ(r.env_steps, 20000);
  EXPECT_EQ(r.updates, 19900);
  EXPECT_GE(r.test.mean_return, -250.0) << "test return over 100 episodes";
}

INSTANTIATE_TEST_SUITE_P(SacSlow, PendulumSeeds, ::testing::Values(0, 1, 2));

}  // namespace
}  // namespace critiq
