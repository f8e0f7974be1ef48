// SAC with a recurrent actor: the window store (episode boundaries, burn-in, lookahead, the
// ring's wrap, its checkpoint), the critics' n-step targets inside windows, finite-difference
// checks of the critics' and the actor's gradients (the actor's back through its GRU),
// checkpoint round trips, and a cue the actor must remember: what only a recurrent actor learns.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "sac/sac_test_util.h"
#include "sac/replay_buffer.h"
#include "sac/sac.h"
#include "sac/sequence_replay.h"

namespace critiq {
namespace {

// A step's observation encodes (lane, episode, step): obs = {lane, episode, step}.
constexpr int kSeqObs = 3, kState = 2, kSeqAct = 1;

// Lane l's episode e has 3 + (e + l) % 4 steps; its states are {episode, step}.
SequenceReplay FilledStore(int capacity, int episodes) {
  SequenceReplay s(kSeqObs, kState, kSeqAct, 2, capacity);
  for (int lane = 0; lane < 2; ++lane) {
    for (int e = 0; e < episodes; ++e) {
      for (int t = 0; t < 3 + (e + lane) % 4; ++t) {
        const float obs[kSeqObs] = {static_cast<float>(lane), static_cast<float>(e), static_cast<float>(t)};
        const float state[kState] = {static_cast<float>(e), static_cast<float>(t)};
        const float act = 0.01f * t;
        s.Add(lane, obs, state, e % 3, t == 0, true, &act, static_cast<float>(t), false);
      }
    }
  }
  return s;
}

// Every window: the steps of one episode of one lane in order, the burn-in as long as the
// episode before the drawn step allows, the train steps up to the episode's end, h0 the state
// before its first step, padding weighted 0; the ring's wrap cuts the oldest episode's start.
TEST(SequenceReplayTest, WindowsFollowOneEpisodeWithItsBurnIn) {
  const int capacity = 40, burn_in = 2, train = 3;
  const SequenceReplay s = FilledStore(capacity, 30);  // about 135 steps a lane: it wrapped
  EXPECT_EQ(s.size(), 2 * capacity);
  Rng rng(4);
  SequenceBatch b;
  s.Sample(rng, 500, burn_in, train, 2, &b);
  ASSERT_EQ(b.steps, burn_in + train + 2);
  ASSERT_EQ(b.batch(), 500);
  int with_full_burn_in = 0, cut_by_the_end = 0;
  for (int k = 0; k < b.batch(); ++k) {
    const float lane = b.obs(0, k), episode = b.obs(1, k), first_step = b.obs(2, k);
    EXPECT_EQ(b.h0(0, k), episode);
    EXPECT_EQ(b.h0(1, k), first_step);
    const int length = 3 + (static_cast<int>(episode) + static_cast<int>(lane)) % 4;
    int burn = 0;
    while (burn < b.steps && b.weight(0, burn * b.batch() + k) == 0.f) ++burn;
    ASSERT_LE(burn, burn_in) << "window " << k;
    // The burn-in is short only at the episode's start (or where the ring's wrap cut it).
    if (burn == burn_in) ++with_full_burn_in;
    if (burn < burn_in) {
      EXPECT_TRUE(first_step == 0.f || episode < 25) << "window " << k;
    }
    int valid = 0;
    for (int t = 0; t < b.steps; ++t) {
      const int64_t col = int64_t{t} * b.batch() + k;
      if (b.valid(0, col) == 0.f) break;
      EXPECT_EQ(b.weight(0, col), t >= burn && t < burn + train ? 1.f : 0.f) << "the loss's steps only";
      EXPECT_EQ(b.obs(0, col), lane);
      EXPECT_EQ(b.obs(1, col), episode);
      EXPECT_EQ(b.obs(2, col), first_step + t);
      EXPECT_EQ(b.context(0, col), static_cast<float>(static_cast<int>(episode) % 3));
      EXPECT_EQ(b.reward(0, col), first_step + t);
      EXPECT_FLOAT_EQ(b.act(0, col), 0.01f * (first_step + t));
      ++valid;
    }
    EXPECT_GE(valid, burn + 1);
    if (valid < burn + train + 2) {
      ++cut_by_the_end;
      EXPECT_EQ(first_step + valid, static_cast<float>(length)) << "a window ends only at its episode's end";
    }
    for (int t = valid; t < b.steps; ++t) {
      EXPECT_EQ(b.weight(0, int64_t{t} * b.batch() + k), 0.f);
      EXPECT_EQ(b.valid(0, int64_t{t} * b.batch() + k), 0.f);
    }
  }
  EXPECT_GT(with_full_burn_in, 100);
  EXPECT_GT(cut_by_the_end, 50);
}

// A bank start's history: its steps open the episode, carry the burn-in and the gradient, and
// are never a loss's step (weight 0, never drawn).
TEST(SequenceReplayTest, AHistorysStepsAreReadButNeverTrainedOn) {
  SequenceReplay s(kSeqObs, kState, kSeqAct, 1, 200);
  for (int e = 0; e < 20; ++e) {
    for (int t = 0; t < 8; ++t) {
      const float obs[kSeqObs] = {0.f, static_cast<float>(e), static_cast<float>(t)};
      const float state[kState] = {static_cast<float>(e), static_cast<float>(t)};
      s.Add(0, obs, state, 0, t == 0, /*taken=*/t >= 5, nullptr, 0.f, false);  // 5 history steps, then 3 taken
    }
  }
  Rng rng(8);
  SequenceBatch b;
  s.Sample(rng, 300, 4, 2, 0, &b);
  int burned_through_history = 0;
  for (int k = 0; k < b.batch(); ++k) {
    for (int t = 0; t < b.steps; ++t) {
      const int64_t col = int64_t{t} * b.batch() + k;
      if (b.weight(0, col) == 1.f) {
        EXPECT_GE(b.obs(2, col), 5.f) << "a loss on a history's step";
      }
    }
    // The drawn step is taken: the burn-in reaches back into the history before it.
    if (b.weight(0, int64_t{4} * b.batch() + k) == 1.f && b.obs(2, k) < 5.f) ++burned_through_history;
  }
  EXPECT_GT(burned_through_history, 100);
}

TEST(SequenceReplayTest, SaveLoadRoundTripRefusesTruncationAndOtherShapes) {
  const SequenceReplay s = FilledStore(40, 30);
  std::stringstream ss;
  s.SaveTo(ss);
  SequenceReplay back(kSeqObs, kState, kSeqAct, 2, 40);
  back.LoadFrom(ss, "test");
  EXPECT_EQ(back.size(), s.size());
  Rng r1(6), r2(6);
  SequenceBatch x, y;
  s.Sample(r1, 200, 2, 3, 1, &x);
  back.Sample(r2, 200, 2, 3, 1, &y);
  EXPECT_EQ(x.obs, y.obs);
  EXPECT_EQ(x.act, y.act);
  EXPECT_EQ(x.reward, y.reward);
  EXPECT_EQ(x.h0, y.h0);
  EXPECT_EQ(x.weight, y.weight);
  EXPECT_EQ(x.context, y.context);
  const std::string bytes = ss.str();
  std::stringstream cut(bytes.substr(0, bytes.size() - 3));
  SequenceReplay c(kSeqObs, kState, kSeqAct, 2, 40);
  try {
    c.LoadFrom(cut, "cut");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
  }
  for (SequenceReplay* other : {new SequenceReplay(kSeqObs, kState, kSeqAct, 3, 40),
                                new SequenceReplay(kSeqObs, kState + 1, kSeqAct, 2, 40),
                                new SequenceReplay(kSeqObs, kState, kSeqAct + 1, 2, 40)}) {
    std::stringstream again(bytes);
    EXPECT_THROW(other->LoadFrom(again, "x"), std::runtime_error);
    delete other;
  }
}

// Critic observations of kObs rows whose first kFeatures the actor's GRU reads.
constexpr int kObs = 4, kFeatures = 3, kAct = 2, kHidden = 5;

using testutil::SmallConfig;

// Windows of `steps` steps: the first a burn-in, the last padding in a fifth of them (weight and
// valid 0), a terminal step now and then.
SequenceBatch RandomWindows(Rng& rng, int batch, int steps) {
  SequenceBatch s;
  s.steps = steps;
  const int64_t n = int64_t{steps} * batch;
  s.obs = Eigen::MatrixXf::Random(kObs, n);
  s.h0 = 0.5f * Eigen::MatrixXf::Random(kHidden, batch);
  s.act = 0.9f * Eigen::MatrixXf::Random(kAct, n);
  s.reward = Eigen::MatrixXf::Random(1, n);
  s.context = Eigen::MatrixXf::Zero(1, n);
  s.weight = Eigen::MatrixXf::Ones(1, n);
  s.valid = Eigen::MatrixXf::Ones(1, n);
  s.terminal = Eigen::MatrixXf::Zero(1, n);
  for (int b = 0; b < batch; ++b) {
    const bool padded = rng.Uniform() < 0.2;
    for (int t = 0; t < steps; ++t) {
      const int64_t c = int64_t{t} * batch + b;
      s.context(0, c) = static_cast<float>(rng.UniformInt(3));
      if (t == 0) s.weight(0, c) = 0.f;  // the burn-in
      if (padded && t == steps - 1) s.weight(0, c) = s.valid(0, c) = 0.f, s.obs.col(c).setZero();
      if (t == 2 && rng.Uniform() < 0.3) s.terminal(0, c) = 1.f;
    }
  }
  return s;
}

using testutil::CheckGradient;

// The actor's loss on weighted window steps, back through its Mlp and its GRU, with blind and
// context critics; the weight-0 steps (burn-in, padding) add nothing. The critics' loss on the
// windows, through both critics.
TEST(RecurrentSacTest, ActorAndCriticGradientsMatchFiniteDifferences) {
  for (const int context_dim : {0, 3}) {
    Rng rng(31 + context_dim);
    SacAgent agent(kObs, kAct, SmallConfig(), rng, context_dim, ActorMemory{kFeatures, kHidden});
    ASSERT_TRUE(agent.recurrent());
    EXPECT_EQ(agent.actor().input_dim(), kHidden);
    EXPECT_EQ(agent.actor_gru().input_dim(), kFeatures);
    EXPECT_EQ(agent.q1().input_dim(), kObs + context_dim + kAct);
    const SequenceBatch seq = RandomWindows(rng, 8, 4);
    const Rng fixed(12);
    auto loss = [&]() {
      Rng r = fixed;
      return agent.ActorLossAndGrads(seq, r, nullptr);
    };
    CheckGradient(agent.mutable_actor(), loss, "actor's Mlp", 1e-5);
    CheckGradient(agent.mutable_actor_gru(), loss, "actor's GRU", 1e-5);
    CheckGradient(agent.mutable_q1(), [&]() {
      Rng r = fixed;
      return agent.CriticLossAndGrads(seq, 3, r, nullptr);
    }, "critic on windows");
    // A weight-0 step's observation changes nothing (it is past every weighted step: padding).
    SequenceBatch moved = seq;
    const int last = moved.steps - 1, n = moved.batch();
    int64_t padded = -1;
    for (int b = 0; b < n && padded < 0; ++b) {
      if (moved.weight(0, int64_t{last} * n + b) == 0.f) padded = int64_t{last} * n + b;
    }
    ASSERT_GE(padded, 0);
    moved.obs.col(padded).setConstant(3.f);
    Rng r1 = fixed, r2 = fixed;
    EXPECT_EQ(agent.ActorLossAndGrads(seq, r1, nullptr), agent.ActorLossAndGrads(moved, r2, nullptr));
  }
}

// Chrono init: each unit's update gate starts with a timescale in [1, chrono - 1] steps (input
// bias log of it, hidden bias 0); the other biases and the weights are torch's draws, as with
// chrono 0.
TEST(RecurrentSacTest, ChronoInitGivesTheUpdateGateItsTimescales) {
  Rng r1(5), r2(5);
  SacAgent torch_init(kObs, kAct, SmallConfig(), r1, 0, ActorMemory{kFeatures, 32, 0});
  SacAgent chrono(kObs, kAct, SmallConfig(), r2, 0, ActorMemory{kFeatures, 32, 150});
  const std::vector<float> a = torch_init.actor_gru().GetParams(), b = chrono.actor_gru().GetParams();
  const int h = 32, w = 3 * h * kFeatures + 3 * h * h;  // the weights, then b_ih, then b_hh
  for (int i = 0; i < w; ++i) ASSERT_EQ(a[i], b[i]);
  double lo = 1e9, hi = -1e9;
  for (int g = 0; g < 3 * h; ++g) {
    const bool z = g >= h && g < 2 * h;
    if (!z) {
      EXPECT_EQ(b[w + g], a[w + g]);
      EXPECT_EQ(b[w + 3 * h + g], a[w + 3 * h + g]);
      continue;
    }
    EXPECT_EQ(b[w + 3 * h + g], 0.f);
    lo = std::min<double>(lo, b[w + g]);
    hi = std::max<double>(hi, b[w + g]);
  }
  EXPECT_GE(lo, 0.0);
  EXPECT_LE(hi, std::log(149.0));
  EXPECT_GT(hi, std::log(40.0));  // 32 draws spread over the range
}

// The critics' targets: the longest return of up to n rewards inside the window, bootstrapped
// from the soft value at the step it reaches; none after a terminal step, none for a step with
// no later one in its window.
TEST(RecurrentSacTest, WindowTargetsAreNStepReturnsInsideTheWindow) {
  Rng rng(41);
  SacAgent agent(kObs, kAct, SmallConfig(), rng, 0, ActorMemory{kFeatures, kHidden});
  const float gamma = SmallConfig().gamma;
  const int batch = 2, steps = 4, n_step = 2;
  SequenceBatch seq = RandomWindows(rng, batch, steps);
  seq.weight.setZero();
  seq.valid.setOnes();
  seq.terminal.setZero();
  // Window 0: the loss on steps 1 and 2, step 2 terminal: targets r1 + gamma r2, and r2.
  seq.weight(0, 1 * batch) = seq.weight(0, 2 * batch) = 1.f;
  seq.terminal(0, 2 * batch) = 1.f;
  // Window 1: the loss on step 1, the window's last stored step: no target.
  seq.weight(0, 1 * batch + 1) = 1.f;
  for (int t = 2; t < steps; ++t) seq.valid(0, t * batch + 1) = 0.f;
  Rng r(3);
  const double loss = agent.CriticLossAndGrads(seq, n_step, r, nullptr);
  Mlp q1 = agent.q1(), q2 = agent.q2();
  Eigen::MatrixXf in(kObs + kAct, 2);
  in << seq.obs.col(1 * batch), seq.obs.col(2 * batch), seq.act.col(1 * batch), seq.act.col(2 * batch);
  const float g1 = seq.reward(0, 1 * batch) + gamma * seq.reward(0, 2 * batch), g2 = seq.reward(0, 2 * batch);
  const Eigen::MatrixXf a = q1.Forward(in), b = q2.Forward(in);
  const double se = std::pow(a(0, 0) - g1, 2) + std::pow(a(0, 1) - g2, 2) + std::pow(b(0, 0) - g1, 2) +
                    std::pow(b(0, 1) - g2, 2);
  EXPECT_NEAR(loss, 0.5 * se / 2, 1e-5 * (1 + loss));

  // No terminal step: step 1's target r1 + gamma r2 + gamma^2 V(step 3); a later reward is not
  // in it, step 3's observation is (through V), step 2's reward is.
  SequenceBatch boot = seq;
  boot.terminal.setZero();
  boot.weight.setZero();
  boot.valid.setOnes();
  boot.weight(0, 1 * batch) = 1.f;
  auto critic_loss = [&](const SequenceBatch& x) {
    Rng fixed(3);
    return agent.CriticLossAndGrads(x, n_step, fixed, nullptr);
  };
  const double base = critic_loss(boot);
  SequenceBatch later = boot, far = boot, near = boot;
  later.reward(0, 3 * batch) += 5.f;
  far.obs.col(3 * batch).array() += 0.5f;
  near.reward(0, 2 * batch) += 0.5f;
  EXPECT_EQ(critic_loss(later), base);
  EXPECT_NE(critic_loss(far), base);
  EXPECT_NE(critic_loss(near), base);
}

TEST(RecurrentSacTest, CheckpointRoundTripContinuesBitForBit) {
  Rng rng(8);
  const ActorMemory memory{kFeatures, kHidden};
  SacAgent a(kObs, kAct, SmallConfig(), rng, 0, memory);
  for (int i = 0; i < 10; ++i) {
    const SequenceBatch seq = RandomWindows(rng, 8, 4);
    EXPECT_FALSE(a.Update(seq, 2, rng).skipped);
  }
  std::stringstream ss;
  a.SaveTo(ss);
  Rng other(99);
  SacAgent c(kObs, kAct, SmallConfig(), other, 0, memory);
  c.LoadFrom(ss, "test");
  Rng ra = rng, rc = rng;
  for (int i = 0; i < 5; ++i) {
    Rng batch_rng(i);
    const SequenceBatch seq = RandomWindows(batch_rng, 8, 4);
    a.Update(seq, 2, ra);
    c.Update(seq, 2, rc);
  }
  EXPECT_EQ(a.actor_gru().GetParams(), c.actor_gru().GetParams());
  EXPECT_EQ(a.actor().GetParams(), c.actor().GetParams());
  EXPECT_EQ(a.q2().GetParams(), c.q2().GetParams());
  EXPECT_EQ(a.alpha(), c.alpha());
  EXPECT_EQ(a.updates(), c.updates());
  // A feed-forward agent refuses a recurrent one's state, and the other way round.
  const std::string bytes = ss.str();
  SacAgent plain(kObs, kAct, SmallConfig(), other);
  std::stringstream again(bytes);
  EXPECT_THROW(plain.LoadFrom(again, "r"), std::runtime_error);
  std::stringstream plain_bytes;
  plain.SaveTo(plain_bytes);
  EXPECT_THROW(c.LoadFrom(plain_bytes, "p"), std::runtime_error);
  std::stringstream cut(bytes.substr(0, bytes.size() - 9));
  SacAgent d(kObs, kAct, SmallConfig(), other, 0, memory);
  EXPECT_THROW(d.LoadFrom(cut, "cut"), std::runtime_error);
}

// The cue task: an episode of kCueSteps steps whose first observation shows a cue of +-1 (then
// 0); the last step pays 1 when the action's first value has the cue's sign, and ends the
// episode. The critics see the cue in the observation's last row (as ReTRy's see the flags);
// the actor does not. A feed-forward actor of the features can only guess at the last step.
constexpr int kCueSteps = 4;

struct CueResult {
  double success = 0.0;  // deterministic actions, over 200 episodes
};

CueResult TrainOnCues(bool recurrent, uint64_t seed, int episodes) {
  Rng rng(seed);
  SacConfig c = SmallConfig();
  c.hidden = {32, 32};
  c.actor_lr = c.critic_lr = 1e-3f;
  const ActorMemory memory{kFeatures, recurrent ? 16 : 0};
  // The feed-forward control's actor reads the features alone too: its observation's last row
  // (the cue) is zero for it, as the features' first row is after the first step.
  SacAgent agent(kObs, kAct, c, rng, 0, memory);
  const int state = recurrent ? memory.hidden : 0;
  ReplayBuffer buf(kObs, kAct, 100000);               // the feed-forward actor's
  SequenceReplay seqs(kObs, std::max(state, 1), kAct, 1, 100000);  // the recurrent one's
  Rng env_rng(seed + 100);
  auto observe = [](int t, float cue, float* obs) {
    obs[0] = t == 0 ? cue : 0.f;
    obs[1] = static_cast<float>(t) / (kCueSteps - 1);
    obs[2] = 1.f;
    obs[3] = cue;  // the critics' privileged row
  };
  InferWorkspace ws = agent.actor().MakeWorkspace();
  std::vector<float> gru_ws = recurrent ? agent.actor_gru().MakeWorkspace() : std::vector<float>();
  // Acts at obs from state h (updated in place); the actor's input is h, or the features.
  auto act = [&](const float* obs, std::vector<float>* h, bool deterministic, Rng& r, float* a) {
    float head[2 * kAct];
    float x[kObs];
    for (int i = 0; i < kObs; ++i) x[i] = i < kFeatures ? obs[i] : 0.f;
    if (recurrent) agent.actor_gru().Infer(x, h->data(), &gru_ws);
    ActTanhGaussian(agent.actor(), recurrent ? h->data() : x, deterministic, c.log_std_min, c.log_std_max, r, &ws,
                    head, a);
  };
  TransitionBatch tb;
  SequenceBatch sb;
  for (int e = 0; e < episodes; ++e) {
    const float cue = env_rng.Uniform() < 0.5 ? -1.f : 1.f;
    std::vector<float> h(std::max(state, 1), 0.f);
    float obs[kObs], next[kObs], a[kAct];
    observe(0, cue, obs);
    for (int t = 0; t < kCueSteps; ++t) {
      const std::vector<float> before = h;
      if (e < 50) {
        for (float& v : a) v = static_cast<float>(env_rng.Uniform(-1, 1));
        if (recurrent) {
          std::vector<float> scratch(2 * kAct);
          float x[kObs];
          for (int i = 0; i < kObs; ++i) x[i] = i < kFeatures ? obs[i] : 0.f;
          agent.actor_gru().Infer(x, h.data(), &gru_ws);
        }
      } else {
        act(obs, &h, false, env_rng, a);
      }
      const bool last = t == kCueSteps - 1;
      const float reward = last && a[0] * cue > 0.f ? 1.f : 0.f;
      observe(t + 1, cue, next);
      float critic_obs[kObs], critic_next[kObs];
      std::copy(obs, obs + kObs, critic_obs);
      std::copy(next, next + kObs, critic_next);
      if (!recurrent) {
        // The feed-forward actor reads the whole observation: hide the cue row from it by
        // keeping it out of the data altogether (its critics are blind to the cue too).
        critic_obs[3] = critic_next[3] = 0.f;
      }
      if (recurrent) {
        seqs.Add(0, obs, before.data(), 0, t == 0, true, a, reward, last);
      } else {
        buf.Add(critic_obs, a, reward, critic_next, last);
      }
      std::copy(next, next + kObs, obs);
      if (e >= 50) {
        if (recurrent) {
          seqs.Sample(rng, 16, 0, kCueSteps, 1, &sb);
          agent.Update(sb, 1, rng);
        } else {
          buf.Sample(rng, 64, &tb);
          agent.Update(tb, rng);
        }
      }
    }
  }
  int wins = 0;
  Rng test_rng(seed + 200);
  for (int e = 0; e < 200; ++e) {
    const float cue = test_rng.Uniform() < 0.5 ? -1.f : 1.f;
    std::vector<float> h(std::max(state, 1), 0.f);
    float obs[kObs], a[kAct];
    for (int t = 0; t < kCueSteps; ++t) {
      observe(t, cue, obs);
      if (!recurrent) obs[3] = 0.f;
      act(obs, &h, true, test_rng, a);
    }
    wins += a[0] * cue > 0.f ? 1 : 0;
  }
  return {wins / 200.0};
}

TEST(RecurrentSacTest, RemembersACueAFeedForwardActorCannot) {
  for (const uint64_t seed : {1, 2}) {
    const CueResult rnn = TrainOnCues(true, seed, 600), mlp = TrainOnCues(false, seed, 600);
    std::printf("seed %llu: success %.2f with the GRU, %.2f feed-forward\n", static_cast<unsigned long long>(seed),
                rnn.success, mlp.success);
    EXPECT_GE(rnn.success, 0.95);
    EXPECT_LE(mlp.success, 0.75);
  }
}

}  // namespace
}  // namespace critiq
