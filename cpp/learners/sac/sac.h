// Soft Actor-Critic (Haarnoja et al. 2018, as stable-baselines3 runs it): a tanh-squashed Gaussian
// actor, twin Q critics with Polyak-averaged targets and an automatic entropy temperature. This
// file is the agent and its update; the loop that collects experience is in retry.h.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <iosfwd>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/settings.h"
#include "nn/mlp.h"
#include "nn/optim.h"
#include "rng.h"
#include "nn/gru.h"
#include "sac/replay_buffer.h"
#include "sac/sequence_replay.h"

namespace critiq {

// SAC's settings: type, name, default, doc, range (settings.h).
#define CRITIQ_SAC_FIELDS(X)                                                                      \
  X(std::vector<int>, hidden, (std::vector<int>{64, 64}),                                         \
    "hidden sizes of the actor and of each critic (ReLU; SB3 uses 256 x 256, the authors 5 x 256)", \
    In(1, 65536).NonEmpty())                                                                      \
  X(std::vector<int>, critic_hidden, (std::vector<int>{}),                                        \
    "hidden sizes of each critic (empty: the same as hidden)", In(1, 65536))                       \
  X(float, actor_lr, 3e-4f, "Adam learning rate of the actor", Above(0))                          \
  X(float, critic_lr, 3e-4f, "Adam learning rate of the critics", Above(0))                       \
  X(float, alpha_lr, 3e-4f, "Adam learning rate of log(alpha) (0: alpha stays at init-alpha)",   \
    AtLeast(0))                                                                                   \
  X(float, gamma, 0.0f, "discount (0: the task's recommended one, nav 0.995, the others 0.99)",    \
    In(0, 1))                                                                                     \
  X(float, tau, 0.005f, "Polyak rate of the target critics, every update", InLeftOpen(0, 1))      \
  X(float, init_alpha, 1.0f, "initial entropy temperature (SB3's auto_1.0)", Above(0))            \
  X(float, target_entropy_per_dim, -1.0f, "target entropy = this x dim(A) (SAC's -dim(A))", Any()) \
  X(float, log_std_min, -20.0f, "the actor's log-std is clamped to [min, max]", Any())            \
  X(float, log_std_max, 2.0f, "the actor's log-std clamp, high", Any())                           \
  X(float, q_max, std::numeric_limits<float>::infinity(),                                         \
    "clip soft Bellman targets to at most this, the task's largest return (default inf: no clip)", \
    Above(-kInf).AllowInf())

struct SacConfig {
  CRITIQ_SAC_FIELDS(CRITIQ_DECLARE_FIELD)
};

const FieldTable<SacConfig>& SacFields();
// Throws std::invalid_argument naming the bad field.
void Validate(const SacConfig& c);

// What one update measured (means over the batch).
struct SacStats {
  double critic_loss = 0.0;  // 0.5 x (MSE of Q1 + MSE of Q2) to the soft Bellman target
  double actor_loss = 0.0;   // E[alpha log pi(a|s) - min(Q1, Q2)(s, a)], a ~ pi
  double alpha_loss = 0.0;   // -log(alpha) E[log pi + target entropy]
  double alpha = 0.0;        // the temperature the update used
  double entropy = 0.0;      // -E[log pi(a|s)] on the batch
  double q_mean = 0.0;       // mean Q1 on the batch's actions
  double bc_loss = 0.0;      // the behaviour-cloning term before its weight (0 when off)
  bool skipped = false;      // a loss or gradient was not finite: nothing (or only the finite
                             // critic step) was applied
};

// What an update does beyond the SAC step (retry_train --init-policy, --bc-dataset): train the
// critics alone (the actor and the temperature held, the targets averaged), and add to the
// actor's loss bc_weight x a BC term on a batch of teacher-labelled states, the mean over
// actions and batch of (tanh(mean(s)) - a_teacher)^2, or with pre_tanh of
// (mean(s) - atanh(a_teacher clipped to +-kBcMaxAction))^2, whose gradient does not vanish where
// the action saturates.
struct UpdateExtras {
  bool critics_only = false;
  const Eigen::MatrixXf* bc_obs = nullptr;  // (obs, B) normalised; B = the SAC batch's size
  const Eigen::MatrixXf* bc_act = nullptr;  // (A, B) the teacher's actions
  float bc_weight = 0.f;                    // 0: no term (bc_obs and bc_act unused)
  bool bc_pre_tanh = false;
};

constexpr float kBcMaxAction = 0.995f;  // teacher actions are clipped to this for atanh (2.99)

// The actor's output (2A) is [mean, log_std]; the action is tanh(mean + std * eps).
// Writes action_dim actions for one normalised observation. deterministic: tanh(mean).
// Thread-safe on a const actor with a per-thread workspace and `head` buffer (2A floats).
void ActTanhGaussian(const Mlp& actor, const float* obs, bool deterministic, float log_std_min,
                     float log_std_max, Rng& rng, InferWorkspace* ws, float* head, float* action);

// A recurrent actor: a GRU of `hidden` values reads the first `features` rows of the (normalised)
// observation, and the actor's Mlp reads the GRU's state. hidden 0: the actor is an Mlp of the
// observation. chrono > 1: the GRU's update gate starts with timescales up to `chrono` steps
// (Tallec and Ollivier 2018: each unit's input bias of z is log(U(1, chrono - 1)), its hidden
// bias 0), so that its state lasts from the first update; else torch's init throughout.
struct ActorMemory {
  int features = 0;
  int hidden = 0;
  int chrono = 0;
  bool recurrent() const { return hidden > 0; }
};

class SacAgent {
 public:
  // Networks initialised from `rng` in a fixed order: the actor's GRU (when recurrent), the
  // actor, Q1, Q2 (targets copy Q1, Q2). context_dim > 0: asymmetric critics, whose input is
  // [obs; one-hot of the batch's context (context_dim values); action]; the actor sees obs only
  // (recurrent: the GRU reads its first `features` rows, the critics read all of it).
  SacAgent(int obs_dim, int act_dim, const SacConfig& config, Rng& rng, int context_dim = 0,
           ActorMemory memory = {});

  // One gradient step of the critics, the actor and the temperature on a batch whose
  // observations are already normalised, then the target update. Allocates nothing once the
  // batch size is fixed. Non-finite losses or gradients skip the step (stats.skipped).
  // Feed-forward actors only.
  SacStats Update(const TransitionBatch& batch, Rng& rng, const UpdateExtras& extras = {});
  // A recurrent actor's: the same steps on windows of steps (observations normalised), the
  // critics' targets n_step-step returns inside each window (SequenceLosses).
  SacStats Update(const SequenceBatch& seq, int n_step, Rng& rng);

  // The parts of Update, without applying anything: the loss, with the gradients left in the
  // networks (Q1 and Q2, or the actor). Public for the gradient tests.
  double CriticLossAndGrads(const TransitionBatch& batch, Rng& rng, SacStats* stats);
  double ActorLossAndGrads(const TransitionBatch& batch, Rng& rng, SacStats* stats);
  // Recurrent, on windows (the GRU from each window's h0 with the current weights, its states
  // read by the actor's head at every step):
  // - the critics' loss on the weighted steps: 0.5 x (MSE of Q1 + MSE of Q2) of Q(obs, action
  //   taken) to the longest return of up to n_step rewards inside the window, bootstrapped from
  //   the soft value min Q'(s', a') - alpha log pi(a'|h') at the step it reaches (none after a
  //   terminal step; a step with no later one in its window, not terminal, has no target);
  // - the actor's loss on the weighted steps (the mean of alpha log pi - min Q), its gradients
  //   left in the actor's Mlp and back through the GRU.
  double CriticLossAndGrads(const SequenceBatch& seq, int n_step, Rng& rng, SacStats* stats);
  double ActorLossAndGrads(const SequenceBatch& seq, Rng& rng, SacStats* stats);
  // Adds bc_weight x d(BC term)/d(actor parameters) to the actor's gradients; returns the term
  // before its weight (UpdateExtras says which term).
  double AddBcGrads(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& act, float bc_weight, bool pre_tanh = false);

  // Multiply-adds of one Update per batch element, counting the matrix products Update runs:
  // forwards of the actor (next and current observations) and of the critics (two targets, two
  // on the batch, two on the actor's actions), the critics' and the actor's backward passes
  // (weight gradients, and input gradients of every layer but the first), and d Q / d action
  // through both critics. Two flops each; times the batch for one update's flops. Feed-forward
  // actors only (recurrent: throws std::logic_error).
  int64_t UpdateMultiplyAddsPerSample() const;

  bool recurrent() const { return memory_.recurrent(); }
  const ActorMemory& memory() const { return memory_; }
  const Gru& actor_gru() const { return gru_; }  // recurrent: the actor's GRU
  Gru& mutable_actor_gru() { return gru_; }
  const Mlp& actor() const { return actor_; }
  const Mlp& q1() const { return q1_; }
  const Mlp& q2() const { return q2_; }
  Mlp& mutable_actor() { return actor_; }
  Mlp& mutable_q1() { return q1_; }
  const SacConfig& config() const { return config_; }
  float alpha() const;
  float target_entropy() const { return target_entropy_; }
  int64_t updates() const { return updates_; }
  int64_t skipped_updates() const { return skipped_; }
  // True when every parameter of every network is finite.
  bool AllFinite() const;

  // Everything an update depends on: five networks, three Adam states, log(alpha) and its Adam
  // moments, the counters; recurrent, the GRU and its Adam state too (format version 2; a
  // feed-forward agent writes version 1, as before). Errors are one-line std::runtime_error
  // naming `source`.
  void SaveTo(std::ostream& out) const;
  void LoadFrom(std::istream& in, const std::string& source);

 private:
  // The critics' step when their loss (st->critic_loss) and gradients are finite; else the
  // update is skipped (st marked, counted) and false.
  bool StepCritics(SacStats* st);
  // `st` marked skipped, the skip counted.
  SacStats Skip(SacStats st);
  // The critics' regression on the input in q_in_ to target_: forms dq1_ and dq2_ (e x inv on
  // each column, 0 where mask, if given, is 0) and both critics' parameter gradients (zeroed
  // first); adds each counted Q1 to *qsum; returns the summed squared errors of Q1 and Q2.
  double CriticRegression(const Eigen::MatrixXf* mask, float inv, double* qsum);
  // The actor's loss on windows from the GRU's and the actor's last Forward over `seq` (their
  // caches), its gradients left in the actor and the GRU.
  double ActorLossOnWindows(const SequenceBatch& seq, Rng& rng, SacStats* st);
  // An applied update's end: the target critics averaged, the update counted.
  SacStats FinishUpdate(const SacStats& st);
  // After the actor's step: the temperature's, then FinishUpdate.
  SacStats TemperatureAndFinish(SacStats st);
  // Checks a window batch's shapes against the agent (std::logic_error).
  void CheckWindows(const SequenceBatch& seq) const;

  // Writes the critics' input [obs; one-hot context; action] for a batch into q_in_.
  void CriticInput(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& context, const Eigen::MatrixXf& act);

  // The actor's loss on its output `head` (2A, B) at critic inputs obs and context: samples the
  // actions, forms dhead_ (d loss / d head) and mean_log_prob_. weight (1, B): each column's
  // share of the mean (null: 1 / B each).
  double ActorLossOnHead(const Eigen::MatrixXf& head, const Eigen::MatrixXf& obs, const Eigen::MatrixXf& context,
                         const Eigen::MatrixXf* weight, Rng& rng, SacStats* st);

  // Samples a ~ pi(.|x) for the columns of the actor's output `head` (2A, B), with the noise
  // eps, the squashed action and log pi kept for the backward pass.
  void SampleFromHead(const Eigen::MatrixXf& head, Rng& rng);

  int obs_dim_, act_dim_, context_dim_;
  ActorMemory memory_;
  SacConfig config_;
  float target_entropy_;
  Gru gru_;  // recurrent: (features -> hidden); else empty
  Mlp actor_, q1_, q2_, q1_target_, q2_target_;
  Adam actor_opt_, q1_opt_, q2_opt_;
  std::optional<Adam> gru_opt_;  // recurrent
  float log_alpha_;
  float alpha_m_ = 0.f, alpha_v_ = 0.f;  // Adam moments of log(alpha)
  int64_t alpha_step_ = 0;
  int64_t updates_ = 0, skipped_ = 0;
  double mean_log_prob_ = 0.0;  // of the last ActorLossAndGrads

  // Preallocated work matrices, one column per batch element.
  Eigen::MatrixXf eps_;        // (A, B) standard normal noise of the last sample
  Eigen::MatrixXf log_std_;    // (A, B) clamped log-std of the last sample
  Eigen::MatrixXf std_;        // (A, B) exp(log_std)
  Eigen::MatrixXf pi_action_;  // (A, B) tanh(mean + std * eps)
  Eigen::MatrixXf log_prob_;   // (1, B) log pi of the sampled actions
  Eigen::MatrixXf lp_terms_;   // (A, B) log pi's term per action (AVX-512 builds)
  Eigen::MatrixXf q_in_;       // (obs + context + A, B) critic input
  Eigen::MatrixXf target_;     // (1, B) soft Bellman target
  Eigen::MatrixXf dq1_, dq2_;  // (1, B) d loss / d Q
  Eigen::MatrixXf dhead_;      // (2A, B) d actor loss / d [mean, log_std]
  Eigen::MatrixXf da1_, da2_;  // (A, B) d actor loss / d a through Q1 and Q2
  Eigen::MatrixXf dbc_;        // (2A, B) d BC term / d [mean, log_std]
  Eigen::MatrixXf scratch0_, scratch1_;  // (hidden, B) back-propagation through a critic
  Eigen::MatrixXf features_;  // recurrent: (features, T B) the GRU's input
  Eigen::MatrixXf soft_v_;    // recurrent: (1, T B) the soft value at each window step
  Eigen::MatrixXf critic_w_;  // recurrent: (1, T B) 1 where a step has a critic target
};

}  // namespace critiq
