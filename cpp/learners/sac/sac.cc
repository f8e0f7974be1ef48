// The SAC update: soft Bellman targets, twin critics, the reparameterised actor step through
// the tanh squashing, the temperature step and the target averaging.
#include "sac/sac.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

#include "io/binary_io.h"

#if defined(__AVX512F__)
#include <immintrin.h>
// glibc's vector math library (libmvec, linked in AVX-512 builds): 16 floats a call.
extern "C" {
__m512 _ZGVeN16v_expf(__m512);
__m512 _ZGVeN16v_tanhf(__m512);
__m512 _ZGVeN16v_log1pf(__m512);
}
#endif

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'S', 'A', 'C', '\0', '\1'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kRecurrentVersion = 2;  // a recurrent actor's sizes, GRU and its Adam state
constexpr float kHalfLog2Pi = 0.918938533f;
constexpr float kLog2 = 0.693147181f;

[[maybe_unused]] float Softplus(float x) { return x > 20.f ? x : std::log1p(std::exp(x)); }

std::vector<int> Sizes(int in, const std::vector<int>& hidden, int out) {
  std::vector<int> s = {in};
  s.insert(s.end(), hidden.begin(), hidden.end());
  s.push_back(out);
  return s;
}

const std::vector<int>& CriticHidden(const SacConfig& c) {
  return c.critic_hidden.empty() ? c.hidden : c.critic_hidden;
}

bool GradsFinite(Mlp& net) {
  for (int i = 0; i < net.num_param_blocks(); ++i) {
    const ParamBlock b = net.param_block(i);
    // g - g is 0 for a finite g and NaN for an infinite or NaN one, and a sum with a NaN in it
    // is NaN: a vectorised test (Eigen's allFinite() is not), the same answer.
    const Eigen::Map<const Eigen::ArrayXf> g(b.grad, b.size);
    if (!((g - g).sum() == 0.f)) return false;
  }
  return true;
}

bool ParamsFinite(const Mlp& net) {
  for (int i = 0; i < net.num_layers(); ++i) {
    if (!net.layer(i).w.allFinite() || !net.layer(i).b.allFinite()) return false;
  }
  return true;
}

// d Q / d action for the last Forward of a critic whose input is [obs; action], without the
// parameter gradients Mlp::Backward would also form (half its work). Writes (A, B) into `da`;
// s0 and s1 are scratch.
void CriticActionGradient(const Mlp& q, const Eigen::MatrixXf& dq, int act_dim, Eigen::MatrixXf* s0,
                          Eigen::MatrixXf* s1, Eigen::MatrixXf* da) {
  const Eigen::MatrixXf* grad = &dq;  // d Q / d (output of layer i)
  auto spare = [&]() { return grad == s0 ? s1 : s0; };
  const int last = q.num_layers() - 1;
  for (int i = last; i >= 0; --i) {
    const DenseLayer& l = q.layer(i);
    if (l.act != Activation::kRelu && l.act != Activation::kNone) {
      throw std::logic_error("CriticActionGradient: ReLU hidden layers only");
    }
    if (i == last && l.act == Activation::kRelu) {
      Eigen::MatrixXf* m = spare();
      ReluBackward(l.z, *grad, m);
      grad = m;
    }
    if (i == 0) {
      da->noalias() = l.w.rightCols(act_dim).transpose() * *grad;
    } else {
      // d Q / d (output of layer i - 1), through its ReLU: d Q / d z of layer i - 1.
      const DenseLayer& below = q.layer(i - 1);
      Eigen::MatrixXf* out = spare();
      TransposeTimes(l.w, *grad, out, below.act == Activation::kRelu ? &below.z : nullptr);
      grad = out;
    }
  }
}

// The actor's GRU, drawn from rng first when the actor is recurrent (a feed-forward agent's
// draws are as they were).
Gru MakeActorGru(const ActorMemory& m, int obs_dim, Rng& rng) {
  if (!m.recurrent()) return Gru();
  if (m.features < 1 || m.features > obs_dim) {
    throw std::invalid_argument("SacAgent: a recurrent actor reads 1 to obs_dim features, not " +
                                std::to_string(m.features));
  }
  Gru g(m.features, m.hidden, rng);
  if (m.chrono > 1) {
    // Gates in torch's order (r, z, n): z's rows are hidden .. 2 hidden - 1 of each bias.
    const ParamBlock b_ih = g.param_block(2), b_hh = g.param_block(3);
    for (int j = 0; j < m.hidden; ++j) {
      b_ih.param[m.hidden + j] = static_cast<float>(std::log(rng.Uniform(1.0, m.chrono - 1.0)));
      b_hh.param[m.hidden + j] = 0.f;
    }
  }
  return g;
}

}  // namespace

const FieldTable<SacConfig>& SacFields() {
  using Config = SacConfig;
  static const FieldTable<SacConfig> kFields = {CRITIQ_SAC_FIELDS(CRITIQ_FIELD_ENTRY)};
  return kFields;
}

void Validate(const SacConfig& c) {
  CheckFields(SacFields(), c);
  if (!(c.log_std_min < c.log_std_max)) throw std::invalid_argument("log_std_min must be below log_std_max");
}

void ActTanhGaussian(const Mlp& actor, const float* obs, bool deterministic, float log_std_min,
                     float log_std_max, Rng& rng, InferWorkspace* ws, float* head, float* action) {
  actor.Infer(obs, head, ws);
  const int a = actor.output_dim() / 2;
  for (int i = 0; i < a; ++i) {
    if (deterministic) {
      action[i] = std::tanh(head[i]);
    } else {
      const float log_std = std::clamp(head[a + i], log_std_min, log_std_max);
      action[i] = std::tanh(head[i] + std::exp(log_std) * static_cast<float>(rng.Normal()));
    }
  }
}

SacAgent::SacAgent(int obs_dim, int act_dim, const SacConfig& config, Rng& rng, int context_dim, ActorMemory memory)
    : obs_dim_(obs_dim),
      act_dim_(act_dim),
      context_dim_(context_dim),
      memory_(memory),
      config_(config),
      target_entropy_(config.target_entropy_per_dim * act_dim),
      gru_(MakeActorGru(memory, obs_dim, rng)),
      actor_(Sizes(memory.recurrent() ? memory.hidden : obs_dim, config.hidden, 2 * act_dim), Activation::kRelu,
             Activation::kNone, rng),
      q1_(Sizes(obs_dim + context_dim + act_dim, CriticHidden(config), 1), Activation::kRelu,
          Activation::kNone, rng),
      q2_(Sizes(obs_dim + context_dim + act_dim, CriticHidden(config), 1), Activation::kRelu,
          Activation::kNone, rng),
      q1_target_(q1_),
      q2_target_(q2_),
      actor_opt_(actor_, {config.actor_lr}),
      q1_opt_(q1_, {config.critic_lr}),
      q2_opt_(q2_, {config.critic_lr}),
      log_alpha_(std::log(config.init_alpha)) {
  Validate(config);
  if (!(config.gamma > 0)) {
    throw std::invalid_argument("SacAgent: gamma 0 (the task's discount) must be resolved first");
  }
  if (context_dim < 0) throw std::invalid_argument("SacAgent: negative context_dim");
  if (memory.recurrent()) gru_opt_.emplace(gru_, AdamConfig{config.actor_lr});
}

float SacAgent::alpha() const { return std::exp(log_alpha_); }

int64_t SacAgent::UpdateMultiplyAddsPerSample() const {
  // One forward = sum over layers of in x out; Mlp::BackwardParams forms dw of every layer and
  // dx of all but the first (twice a forward, less layer 0's in x out); CriticActionGradient is
  // a backward without dw and with only the action columns of layer 0's dx.
  if (recurrent()) throw std::logic_error("UpdateMultiplyAddsPerSample: a feed-forward actor's count");
  auto forward = [](const Mlp& net) {
    int64_t m = 0;
    for (int i = 0; i < net.num_layers(); ++i) {
      m += int64_t{net.layer(i).in_dim()} * net.layer(i).out_dim();
    }
    return m;
  };
  auto backward = [&](const Mlp& net) {
    return 2 * forward(net) - int64_t{net.layer(0).in_dim()} * net.layer(0).out_dim();
  };
  const int64_t pa = forward(actor_), pq = forward(q1_);
  const int64_t action_grad = pq - int64_t{obs_dim_ + context_dim_} * q1_.layer(0).out_dim();
  const int64_t critic_loss = pa + 4 * pq + 2 * backward(q1_);
  const int64_t actor_loss = pa + 2 * pq + 2 * action_grad + backward(actor_);
  return critic_loss + actor_loss;
}

bool SacAgent::AllFinite() const {
  if (recurrent() && !gru_.ParamsFinite()) return false;
  return ParamsFinite(actor_) && ParamsFinite(q1_) && ParamsFinite(q2_) &&
         ParamsFinite(q1_target_) && ParamsFinite(q2_target_) && std::isfinite(log_alpha_);
}

void SacAgent::CriticInput(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& context,
                           const Eigen::MatrixXf& act) {
  const int d = obs_dim_, k = context_dim_, n = static_cast<int>(obs.cols());
  q_in_.resize(d + k + act_dim_, n);
  q_in_.topRows(d) = obs;
  if (k > 0) {
    if (context.cols() != n) throw std::logic_error("SacAgent: context critics need the batch's contexts");
    q_in_.middleRows(d, k).setZero();
    for (int b = 0; b < n; ++b) {
      const int c = static_cast<int>(context(0, b));
      if (c >= 0 && c < k) q_in_(d + c, b) = 1.f;
    }
  }
  q_in_.bottomRows(act_dim_) = act;
}

void SacAgent::SampleFromHead(const Eigen::MatrixXf& head, Rng& rng) {
  const int a = act_dim_, batch = static_cast<int>(head.cols());
  eps_.resize(a, batch);
  log_std_.resize(a, batch);
  std_.resize(a, batch);
  pi_action_.resize(a, batch);
  log_prob_.resize(1, batch);
  const float lo = config_.log_std_min, hi = config_.log_std_max;
#if defined(__AVX512F__)
  // The noise in the scalar loop's order, then the transcendentals 16 at a time (libmvec; its
  // last bits differ from the scalar functions', so this build's numbers are its own).
  lp_terms_.resize(a, batch);
  for (int b = 0; b < batch; ++b) {
    for (int i = 0; i < a; ++i) {
      eps_(i, b) = static_cast<float>(rng.Normal());
      pi_action_(i, b) = head(i, b);  // the mean, until the vector pass below
      log_std_(i, b) = std::clamp(head(a + i, b), lo, hi);
    }
  }
  const int64_t total = int64_t{a} * batch;
  const __m512 half = _mm512_set1_ps(-0.5f), two = _mm512_set1_ps(2.f), m2 = _mm512_set1_ps(-2.f);
  const __m512 c0 = _mm512_set1_ps(kHalfLog2Pi), log2 = _mm512_set1_ps(kLog2), big = _mm512_set1_ps(20.f);
  for (int64_t t = 0; t < total; t += 16) {
    const __mmask16 mk = total - t >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << (total - t)) - 1);
    const __m512 e = _mm512_maskz_loadu_ps(mk, eps_.data() + t);
    const __m512 ls = _mm512_maskz_loadu_ps(mk, log_std_.data() + t);
    const __m512 s = _ZGVeN16v_expf(ls);
    const __m512 u = _mm512_fmadd_ps(s, e, _mm512_maskz_loadu_ps(mk, pi_action_.data() + t));
    _mm512_mask_storeu_ps(std_.data() + t, mk, s);
    _mm512_mask_storeu_ps(pi_action_.data() + t, mk, _ZGVeN16v_tanhf(u));
    // softplus(-2u) = -2u above 20, else log1p(exp(-2u)); the terms as in the scalar loop below.
    const __m512 x = _mm512_mul_ps(m2, u);
    const __m512 sp = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(x, big, _CMP_GT_OQ),
                                           _ZGVeN16v_log1pf(_ZGVeN16v_expf(_mm512_min_ps(x, big))), x);
    const __m512 squash = _mm512_mul_ps(two, _mm512_sub_ps(_mm512_sub_ps(log2, u), sp));
    const __m512 term = _mm512_sub_ps(_mm512_sub_ps(_mm512_sub_ps(_mm512_mul_ps(half, _mm512_mul_ps(e, e)), ls), c0), squash);
    _mm512_mask_storeu_ps(lp_terms_.data() + t, mk, term);
  }
  for (int b = 0; b < batch; ++b) {
    float lp = 0.f;
    for (int i = 0; i < a; ++i) lp += lp_terms_(i, b);
    log_prob_(0, b) = lp;
  }
#else
  for (int b = 0; b < batch; ++b) {
    float lp = 0.f;
    for (int i = 0; i < a; ++i) {
      const float e = static_cast<float>(rng.Normal());
      const float ls = std::clamp(head(a + i, b), lo, hi);
      const float s = std::exp(ls);
      const float u = head(i, b) + s * e;
      eps_(i, b) = e;
      log_std_(i, b) = ls;
      std_(i, b) = s;
      pi_action_(i, b) = std::tanh(u);
      // log N(u; mean, std) minus log(1 - tanh(u)^2), the latter as 2 (log 2 - u - softplus(-2u)),
      // which stays finite where tanh(u) rounds to 1.
      lp += -0.5f * e * e - ls - kHalfLog2Pi - 2.f * (kLog2 - u - Softplus(-2.f * u));
    }
    log_prob_(0, b) = lp;
  }
#endif
}

double SacAgent::CriticLossAndGrads(const TransitionBatch& batch, Rng& rng, SacStats* st) {
  const int n = batch.size();
  const float inv_n = 1.f / n;
  const float alpha = std::exp(log_alpha_);
  target_.resize(1, n);

  // Soft Bellman target: r + gamma^steps (1 - terminal) (min Q'(s', a') - alpha log pi(a'|s')).
  if (recurrent()) throw std::logic_error("SacAgent: a recurrent actor's critics learn on windows of steps");
  SampleFromHead(actor_.Forward(batch.next_obs), rng);
  CriticInput(batch.next_obs, batch.context, pi_action_);
  const Eigen::MatrixXf& qt1 = q1_target_.Forward(q_in_);
  const Eigen::MatrixXf& qt2 = q2_target_.Forward(q_in_);
  const float gamma = config_.gamma;
  for (int b = 0; b < n; ++b) {
    const float soft_v = std::min(qt1(0, b), qt2(0, b)) - alpha * log_prob_(0, b);
    // An n-step transition bootstraps with gamma^n (its reward is the discounted n-step sum).
    const float k = batch.steps(0, b);
    const float discount = k == 1.f ? gamma : std::pow(gamma, k);
    const float t = batch.reward(0, b) + discount * (1.f - batch.terminal(0, b)) * soft_v;
    target_(0, b) = t > config_.q_max ? config_.q_max : t;  // a NaN stays NaN (and is skipped)
  }

  // 0.5 x (MSE(Q1) + MSE(Q2)), as SB3.
  CriticInput(batch.obs, batch.context, batch.act);
  double qsum = 0.0;
  const double se = CriticRegression(nullptr, inv_n, &qsum);
  if (st) st->q_mean = qsum / n;
  return 0.5 * se / n;
}

double SacAgent::CriticRegression(const Eigen::MatrixXf* mask, float inv, double* qsum) {
  const Eigen::Index n = q_in_.cols();
  dq1_.resize(1, n);
  dq2_.resize(1, n);
  double se1 = 0.0, se2 = 0.0;
  {
    const Eigen::MatrixXf& q = q1_.Forward(q_in_);
    for (Eigen::Index c = 0; c < n; ++c) {
      if (mask && (*mask)(0, c) == 0.f) {
        dq1_(0, c) = 0.f;
        continue;
      }
      const float e = q(0, c) - target_(0, c);
      se1 += e * e;
      *qsum += q(0, c);
      dq1_(0, c) = e * inv;
    }
  }
  {
    const Eigen::MatrixXf& q = q2_.Forward(q_in_);
    for (Eigen::Index c = 0; c < n; ++c) {
      if (mask && (*mask)(0, c) == 0.f) {
        dq2_(0, c) = 0.f;
        continue;
      }
      const float e = q(0, c) - target_(0, c);
      se2 += e * e;
      dq2_(0, c) = e * inv;
    }
  }
  q1_.ZeroGrad();
  q1_.BackwardParams(dq1_);
  q2_.ZeroGrad();
  q2_.BackwardParams(dq2_);
  return se1 + se2;
}

double SacAgent::ActorLossOnHead(const Eigen::MatrixXf& head, const Eigen::MatrixXf& obs,
                                 const Eigen::MatrixXf& context, const Eigen::MatrixXf* weight, Rng& rng,
                                 SacStats* st) {
  const int a = act_dim_, n = static_cast<int>(head.cols());
  const float alpha = std::exp(log_alpha_);
  // Each column's share of the mean: 1 / n, or its weight over the weights' sum.
  const float inv_sum = weight ? 1.f / weight->sum() : 1.f / n;
  auto share = [&](int b) { return weight ? (*weight)(0, b) * inv_sum : inv_sum; };
  dq1_.resize(1, n);
  dq2_.resize(1, n);
  dhead_.resize(2 * a, n);

  // alpha log pi(a|s) - min Q(s, a) with a = tanh(mean + std eps); only d Q / d a is
  // propagated through the critics.
  SampleFromHead(head, rng);
  CriticInput(obs, context, pi_action_);
  double actor_sum = 0.0, logp_sum = 0.0;
  {
    const Eigen::MatrixXf& qa1 = q1_.Forward(q_in_);
    const Eigen::MatrixXf& qa2 = q2_.Forward(q_in_);
    for (int b = 0; b < n; ++b) {
      const float w = share(b);
      const bool first = qa1(0, b) <= qa2(0, b);
      const float qmin = first ? qa1(0, b) : qa2(0, b);
      dq1_(0, b) = first ? -w : 0.f;
      dq2_(0, b) = first ? 0.f : -w;
      if (w == 0.f) continue;  // a window's padding: its terms may be anything
      // Unweighted, the plain sums over n (a feed-forward agent's numbers as they were).
      const float k = weight ? w : 1.f;
      actor_sum += k * (alpha * log_prob_(0, b) - qmin);
      logp_sum += k * log_prob_(0, b);
    }
  }
  CriticActionGradient(q1_, dq1_, a, &scratch0_, &scratch1_, &da1_);
  CriticActionGradient(q2_, dq2_, a, &scratch0_, &scratch1_, &da2_);
  const float lo = config_.log_std_min, hi = config_.log_std_max;
  for (int b = 0; b < n; ++b) {
    const float w = share(b);
    for (int i = 0; i < a; ++i) {
      const float act = pi_action_(i, b);
      // d/du of the loss: through Q via tanh' = 1 - a^2, and alpha x d log pi / du = 2 a.
      const float du = (da1_(i, b) + da2_(i, b)) * (1.f - act * act) + alpha * w * 2.f * act;
      dhead_(i, b) = du;
      // log std: u moves by std x eps per unit, and log pi has a -log std term.
      const float raw = head(a + i, b);
      const bool clamped = raw < lo || raw > hi;
      dhead_(a + i, b) = clamped ? 0.f : du * std_(i, b) * eps_(i, b) - alpha * w;
    }
  }
  mean_log_prob_ = weight ? logp_sum : logp_sum / n;
  if (st) st->entropy = -mean_log_prob_;
  return weight ? actor_sum : actor_sum / n;
}

double SacAgent::ActorLossAndGrads(const TransitionBatch& batch, Rng& rng, SacStats* st) {
  if (recurrent()) throw std::logic_error("SacAgent: a recurrent actor's loss is on windows of steps");
  const double loss = ActorLossOnHead(actor_.Forward(batch.obs), batch.obs, batch.context, nullptr, rng, st);
  actor_.ZeroGrad();
  actor_.BackwardParams(dhead_);
  return loss;
}

void SacAgent::CheckWindows(const SequenceBatch& seq) const {
  if (!recurrent()) throw std::logic_error("SacAgent: windows of steps are a recurrent actor's");
  const Eigen::Index n = seq.obs.cols();
  if (seq.obs.rows() != obs_dim_ || seq.h0.rows() != memory_.hidden || seq.batch() != seq.h0.cols() ||
      seq.steps * seq.h0.cols() != n) {
    throw std::logic_error("SacAgent: a window batch of the wrong shape");
  }
  for (const Eigen::MatrixXf* m : {&seq.context, &seq.weight, &seq.valid, &seq.reward, &seq.terminal}) {
    if (m->cols() != n) throw std::logic_error("SacAgent: a window batch of the wrong shape");
  }
  if (seq.act.rows() != act_dim_ || seq.act.cols() != n) throw std::logic_error("SacAgent: a window batch of the wrong shape");
}

double SacAgent::CriticLossAndGrads(const SequenceBatch& seq, int n_step, Rng& rng, SacStats* st) {
  CheckWindows(seq);
  if (n_step < 1) throw std::invalid_argument("SacAgent: n_step must be at least 1");
  const int steps = seq.steps, batch = seq.batch();
  const int64_t n = seq.obs.cols();
  const float alpha = std::exp(log_alpha_), gamma = config_.gamma;
  // The soft value at every step, from the GRU's states now (no stored next states).
  features_ = seq.obs.topRows(memory_.features);
  SampleFromHead(actor_.Forward(gru_.Forward(features_, seq.h0, steps)), rng);
  CriticInput(seq.obs, seq.context, pi_action_);
  {
    const Eigen::MatrixXf& qt1 = q1_target_.Forward(q_in_);
    const Eigen::MatrixXf& qt2 = q2_target_.Forward(q_in_);
    soft_v_.resize(1, n);
    for (int64_t c = 0; c < n; ++c) soft_v_(0, c) = std::min(qt1(0, c), qt2(0, c)) - alpha * log_prob_(0, c);
  }
  // Each weighted step's target: its rewards up to n_step ahead inside the window, and the soft
  // value at the step after the last of them (none after a terminal step).
  target_.setZero(1, n);
  critic_w_.setZero(1, n);
  double targets = 0.0;
  for (int t = 0; t < steps; ++t) {
    for (int b = 0; b < batch; ++b) {
      const int64_t c = int64_t{t} * batch + b;
      if (seq.weight(0, c) == 0.f) continue;
      float ret = 0.f, discount = 1.f, target = 0.f;
      bool has_target = false;
      for (int i = 0; i < n_step && t + i < steps; ++i) {
        const int64_t ci = int64_t{t + i} * batch + b;
        ret += discount * seq.reward(0, ci);
        discount *= gamma;
        if (seq.terminal(0, ci) != 0.f) {
          target = ret;
          has_target = true;
          break;
        }
        const int64_t next = int64_t{t + i + 1} * batch + b;
        if (t + i + 1 >= steps || seq.valid(0, next) == 0.f) break;  // the longest return so far stands
        target = ret + discount * soft_v_(0, next);
        has_target = true;
      }
      if (!has_target) continue;
      target_(0, c) = target > config_.q_max ? config_.q_max : target;  // a NaN stays NaN (and is skipped)
      critic_w_(0, c) = 1.f;
      targets += 1.0;
    }
  }
  if (targets == 0.0) {
    q1_.ZeroGrad();
    q2_.ZeroGrad();
    return 0.0;
  }
  CriticInput(seq.obs, seq.context, seq.act);
  double qsum = 0.0;
  const double se = CriticRegression(&critic_w_, static_cast<float>(1.0 / targets), &qsum);
  if (st) st->q_mean = qsum / targets;
  return 0.5 * se / targets;
}

double SacAgent::ActorLossAndGrads(const SequenceBatch& seq, Rng& rng, SacStats* st) {
  CheckWindows(seq);
  features_ = seq.obs.topRows(memory_.features);
  actor_.Forward(gru_.Forward(features_, seq.h0, seq.steps));
  return ActorLossOnWindows(seq, rng, st);
}

double SacAgent::ActorLossOnWindows(const SequenceBatch& seq, Rng& rng, SacStats* st) {
  const double loss = ActorLossOnHead(actor_.output(), seq.obs, seq.context, &seq.weight, rng, st);
  actor_.ZeroGrad();
  gru_.ZeroGrad();
  gru_.Backward(actor_.Backward(dhead_));
  return loss;
}

double SacAgent::AddBcGrads(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& act, float bc_weight, bool pre_tanh) {
  if (recurrent()) throw std::logic_error("SacAgent: no BC term for a recurrent actor");
  const int a = act_dim_, n = static_cast<int>(obs.cols());
  if (act.rows() != a || act.cols() != n) throw std::invalid_argument("AddBcGrads: action batch shape");
  const Eigen::MatrixXf& head = actor_.Forward(obs);
  dbc_.setZero(2 * a, n);
  const float scale = 2.f * bc_weight / (static_cast<float>(a) * n);
  double se = 0.0;
  for (int b = 0; b < n; ++b) {
    for (int i = 0; i < a; ++i) {
      if (pre_tanh) {
        const float e = head(i, b) - std::atanh(std::clamp(act(i, b), -kBcMaxAction, kBcMaxAction));
        se += e * e;
        dbc_(i, b) = scale * e;
      } else {
        const float y = std::tanh(head(i, b));
        const float e = y - act(i, b);
        se += e * e;
        dbc_(i, b) = scale * e * (1.f - y * y);
      }
    }
  }
  actor_.BackwardParams(dbc_);  // adds to the SAC gradients already there
  return se / (static_cast<double>(a) * n);
}

SacStats SacAgent::Update(const TransitionBatch& batch, Rng& rng, const UpdateExtras& extras) {
  if (recurrent()) throw std::logic_error("SacAgent: a recurrent actor's update is on windows of steps");
  SacStats st;
  st.alpha = alpha();
  // 1. Critics.
  st.critic_loss = CriticLossAndGrads(batch, rng, &st);
  if (!StepCritics(&st)) return st;
  if (extras.critics_only) return FinishUpdate(st);

  // 2. Actor, against the updated critics (as SB3), with the behaviour-cloning term if asked.
  st.actor_loss = ActorLossAndGrads(batch, rng, &st);
  if (extras.bc_weight > 0.f) {
    st.bc_loss = AddBcGrads(*extras.bc_obs, *extras.bc_act, extras.bc_weight, extras.bc_pre_tanh);
  }
  if (!std::isfinite(st.actor_loss) || !std::isfinite(st.bc_loss) || !GradsFinite(actor_)) return Skip(st);
  actor_opt_.Step(actor_);
  return TemperatureAndFinish(st);
}

SacStats SacAgent::Update(const SequenceBatch& seq, int n_step, Rng& rng) {
  SacStats st;
  st.alpha = alpha();
  // 1. Critics, on the windows.
  st.critic_loss = CriticLossAndGrads(seq, n_step, rng, &st);
  if (!StepCritics(&st)) return st;
  // 2. Actor and its GRU, against the updated critics. The critics' targets ran the GRU and the
  // actor over these windows with the weights the actor's loss needs: their caches serve it.
  st.actor_loss = ActorLossOnWindows(seq, rng, &st);
  if (!std::isfinite(st.actor_loss) || !GradsFinite(actor_) || !gru_.GradsFinite()) return Skip(st);
  actor_opt_.Step(actor_);
  gru_opt_->Step(gru_);
  return TemperatureAndFinish(st);
}

bool SacAgent::StepCritics(SacStats* st) {
  if (!std::isfinite(st->critic_loss) || !GradsFinite(q1_) || !GradsFinite(q2_)) {
    *st = Skip(*st);
    return false;
  }
  q1_opt_.Step(q1_);
  q2_opt_.Step(q2_);
  return true;
}

SacStats SacAgent::Skip(SacStats st) {
  st.skipped = true;
  ++skipped_;
  return st;
}

SacStats SacAgent::TemperatureAndFinish(SacStats st) {
  // 3. Temperature: minimise -log(alpha) (log pi + target entropy), one Adam step (torch's);
  // a learning rate of 0 holds it fixed.
  const double excess = mean_log_prob_ + target_entropy_;
  st.alpha_loss = -log_alpha_ * excess;
  if (config_.alpha_lr == 0.f) return FinishUpdate(st);
  const float g = -static_cast<float>(excess);
  const float b1 = 0.9f, b2 = 0.999f, eps = 1e-8f;
  ++alpha_step_;
  alpha_m_ += (1.f - b1) * (g - alpha_m_);
  alpha_v_ = b2 * alpha_v_ + (1.f - b2) * g * g;
  const double bc1 = 1.0 - std::pow(static_cast<double>(b1), static_cast<double>(alpha_step_));
  const double bc2 = 1.0 - std::pow(static_cast<double>(b2), static_cast<double>(alpha_step_));
  log_alpha_ -= static_cast<float>(config_.alpha_lr / bc1) *
                (alpha_m_ / (std::sqrt(alpha_v_) / static_cast<float>(std::sqrt(bc2)) + eps));

  return FinishUpdate(st);
}

SacStats SacAgent::FinishUpdate(const SacStats& st) {
  // 4. Targets.
  q1_target_.PolyakUpdate(q1_, config_.tau);
  q2_target_.PolyakUpdate(q2_, config_.tau);
  ++updates_;
  return st;
}

void SacAgent::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.PutMagic(kMagic);
  w.Put(recurrent() ? kRecurrentVersion : kVersion);
  w.Put(static_cast<int32_t>(obs_dim_));
  w.Put(static_cast<int32_t>(act_dim_));
  if (recurrent()) {
    w.Put(static_cast<int32_t>(memory_.features));
    w.Put(static_cast<int32_t>(memory_.hidden));
    gru_.SaveTo(out);
  }
  for (const Mlp* net : {&actor_, &q1_, &q2_, &q1_target_, &q2_target_}) net->SaveTo(out);
  actor_opt_.SaveTo(out);
  q1_opt_.SaveTo(out);
  q2_opt_.SaveTo(out);
  if (recurrent()) gru_opt_->SaveTo(out);
  w.Put(log_alpha_);
  w.Put(alpha_m_);
  w.Put(alpha_v_);
  w.Put(alpha_step_);
  w.Put(updates_);
  w.Put(skipped_);
  w.Check("SAC state");
}

void SacAgent::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r(in, "cannot load SAC state from '" + source + "': ");
  r.ExpectMagic(kMagic, "not a SAC state");
  const uint32_t version = r.ExpectVersion(kRecurrentVersion, kVersion);
  const auto obs_dim = r.Get<int32_t>(), act_dim = r.Get<int32_t>();
  if (obs_dim != obs_dim_ || act_dim != act_dim_) r.Fail("shape mismatch");
  const bool recurrent_file = version >= kRecurrentVersion;
  if (recurrent_file != recurrent()) {
    r.Fail(recurrent_file ? "it has a recurrent actor, this agent's is feed-forward"
                          : "it has a feed-forward actor, this agent's is recurrent");
  }
  if (recurrent_file) {
    const auto features = r.Get<int32_t>(), hidden = r.Get<int32_t>();
    if (features != memory_.features || hidden != memory_.hidden) r.Fail("recurrent actor's shape mismatch");
    Gru g = Gru::LoadFrom(in, source);
    if (g.input_dim() != memory_.features || g.hidden_dim() != memory_.hidden) r.Fail("GRU shape mismatch");
    gru_ = std::move(g);
  }
  for (Mlp* net : {&actor_, &q1_, &q2_, &q1_target_, &q2_target_}) net->LoadWeightsFrom(in, source);
  actor_opt_.LoadFrom(in, source);
  q1_opt_.LoadFrom(in, source);
  q2_opt_.LoadFrom(in, source);
  if (recurrent_file) gru_opt_->LoadFrom(in, source);
  log_alpha_ = r.Get<float>();
  alpha_m_ = r.Get<float>();
  alpha_v_ = r.Get<float>();
  alpha_step_ = r.Get<decltype(alpha_step_)>();
  updates_ = r.Get<decltype(updates_)>();
  skipped_ = r.Get<decltype(skipped_)>();
}

}  // namespace critiq
