// critiq+retry's head start: the actor from a policy, its fit to CritiQ's pairs, the BC term.
#include "rl/head_start.h"

#include <algorithm>
#include <cstdio>
#include <stdexcept>

#include "io/critiq_dataset.h"
#include "nn/optim.h"

namespace critiq {

Normalizer FitFlooredNormalizer(const Eigen::MatrixXf& obs, int num_options, float min_std) {
  Normalizer n = Normalizer::Fit(obs, num_options);
  n.inv_std = n.inv_std.cwiseMin(1.f / min_std);
  return n;
}

HeadStart::HeadStart(const RetryConfig& c, int obs_dim, int act_dim, int num_options)
    : c_(c), obs_dim_(obs_dim), act_dim_(act_dim), num_options_(num_options) {}

void HeadStart::ReadDataset() {
  if (c_.bc_dataset.empty()) return;
  CritiqPairs pairs = ReadCritiqPairs(c_.bc_dataset, obs_dim_, act_dim_, c_.bc_label_weights);
  pairs_obs_ = std::move(pairs.obs);
  pairs_act_ = std::move(pairs.act);
  // Pairs drawn in proportion to CritiQ's label weights: their running sums.
  cumulative_.resize(pairs.label_weight.size());
  double total = 0.0;
  for (size_t i = 0; i < pairs.label_weight.size(); ++i) cumulative_[i] = total += pairs.label_weight[i];
}

void HeadStart::FitActor(SacAgent* agent, Normalizer* norm, bool* norm_fitted,
                         const std::function<void(const std::string&)>& log) const {
  if (c_.init_bc_steps <= 0) return;
  // The actor's action fit to the dataset's teacher actions (its mean outputs by the BC term; its
  // log-std outputs held at init_log_std, or at a ReTRy init policy's), from the task's own
  // normaliser fitted on the dataset unless an init policy brought one.
  if (!*norm_fitted) {
    *norm = FitFlooredNormalizer(pairs_obs_, num_options_, c_.norm_min_std);
    *norm_fitted = true;
  }
  Mlp& actor = agent->mutable_actor();
  DenseLayer& out = actor.layer(actor.num_layers() - 1);
  if (c_.init_policy.empty()) {
    out.w.bottomRows(act_dim_).setZero();  // then the BC term leaves the log std as set
    out.b.tail(act_dim_).setConstant(c_.init_log_std);
  }
  Adam opt(actor, {c_.init_bc_lr});
  Rng rng = Rng::Stream(c_.seed, 0xB1F17);
  Eigen::MatrixXf obs, act;
  double first = 0.0, last = 0.0;
  for (int k = 0; k < c_.init_bc_steps; ++k) {
    SampleBatch(rng, *norm, &obs, &act);
    actor.ZeroGrad();
    last = agent->AddBcGrads(obs, act, 1.f, c_.bc_pre_tanh);
    if (k == 0) first = last;
    opt.Step(actor);
  }
  char line[160];
  std::snprintf(line, sizeof(line), "actor fit to %lld dataset pairs in %d steps: BC loss %.4g -> %.4g",
                static_cast<long long>(pairs_obs_.cols()), c_.init_bc_steps, first, last);
  log(line);
}

// The student's action before its tanh as the actor's mean, init_log_std as its log std (a
// ReTRy student keeps its own), and the student's normaliser, fitted already. The critics stay
// as initialised.
void HeadStart::CopyPolicy(SacAgent* agent, Normalizer* norm, bool* norm_fitted) const {
  if (c_.init_policy.empty()) return;
  const std::string& path = c_.init_policy;
  const StudentNet st = LoadStudent(path);
  auto fail = [&](const std::string& what) { throw std::invalid_argument("init_policy '" + path + "': " + what); };
  const Mlp& net = st.net;
  if (st.task != c_.task) fail("trained for task " + st.task + ", this run is " + c_.task);
  if (st.memory != Memory::kFlags) {
    fail(std::string("a student with memory ") + NameOf(st.memory) + " (ReTRy's actor reads the flags)");
  }
  if (st.num_options != num_options_) {
    fail("trained with " + std::to_string(st.num_options) + " options, this run has " + std::to_string(num_options_));
  }
  const std::vector<int> hidden(net.sizes().begin() + 1, net.sizes().end() - 1);
  auto join = [](const std::vector<int>& v) {
    std::string out;
    for (int h : v) out += (out.empty() ? "" : ",") + std::to_string(h);
    return out;
  };
  if (hidden != c_.sac.hidden) {
    fail("its hidden sizes are " + join(hidden) + " and the actor's " + join(c_.sac.hidden) + " (run with --hidden " +
         join(hidden) + ")");
  }
  if (net.input_dim() != obs_dim_ || net.hidden_activation() != Activation::kRelu) {
    fail("not a " + std::to_string(obs_dim_) + "-input ReLU network (" + net.Describe() + ")");
  }
  Mlp& actor = agent->mutable_actor();
  if (st.head == PolicyHead::kTanhGaussian) {
    if (!actor.SameArchitecture(net)) fail("architecture " + net.Describe() + ", the actor's " + actor.Describe());
    actor.CopyFrom(net);
  } else {
    if (net.output_dim() != act_dim_ || net.output_activation() != Activation::kTanh) {
      fail("not a " + std::to_string(act_dim_) + "-action tanh policy (" + net.Describe() + ")");
    }
    const int last = net.num_layers() - 1;
    for (int i = 0; i < last; ++i) {
      actor.layer(i).w = net.layer(i).w;
      actor.layer(i).b = net.layer(i).b;
    }
    DenseLayer& out = actor.layer(last);
    out.w.topRows(act_dim_) = net.layer(last).w;
    out.w.bottomRows(act_dim_).setZero();
    out.b.head(act_dim_) = net.layer(last).b;
    out.b.tail(act_dim_).setConstant(c_.init_log_std);
  }
  *norm = st.norm;
  *norm_fitted = true;
}

// One pair's index: uniform, or with bc_label_weights in proportion to its weight.
Eigen::Index HeadStart::DrawPair(Rng& rng) const {
  const uint64_t n = static_cast<uint64_t>(pairs_obs_.cols());
  if (cumulative_.empty()) return static_cast<Eigen::Index>(rng.Next() % n);
  const double u = rng.Uniform() * cumulative_.back();
  const auto at = std::upper_bound(cumulative_.begin(), cumulative_.end(), u) - cumulative_.begin();
  return std::min<Eigen::Index>(static_cast<Eigen::Index>(n) - 1, at);
}

// A batch of SAC's batch size of pairs, observations normalised.
void HeadStart::SampleBatch(Rng& rng, const Normalizer& norm, Eigen::MatrixXf* obs, Eigen::MatrixXf* act) const {
  obs->resize(obs_dim_, c_.batch);
  act->resize(act_dim_, c_.batch);
  for (int b = 0; b < c_.batch; ++b) {
    const Eigen::Index j = DrawPair(rng);
    obs->col(b) = (pairs_obs_.col(j) - norm.mean).cwiseProduct(norm.inv_std);
    act->col(b) = pairs_act_.col(j);
  }
}

UpdateExtras HeadStart::Extras(int64_t updates, const Normalizer& norm) {
  UpdateExtras x;
  x.critics_only = updates < c_.critic_warmup;
  if (x.critics_only || c_.bc_weight <= 0.f || pairs_obs_.cols() == 0) return x;
  const int64_t k = updates - c_.critic_warmup;  // actor updates so far
  double w = c_.bc_weight;
  if (c_.bc_decay_updates > 0) w *= std::max(0.0, 1.0 - static_cast<double>(k) / c_.bc_decay_updates);
  if (w <= 0.0) return x;
  Rng rng = Rng::Stream(c_.seed ^ 0xBC0000000000ull, static_cast<uint64_t>(updates));
  SampleBatch(rng, norm, &batch_obs_, &batch_act_);
  x.bc_obs = &batch_obs_;
  x.bc_act = &batch_act_;
  x.bc_weight = static_cast<float>(w);
  x.bc_pre_tanh = c_.bc_pre_tanh;
  return x;
}

}  // namespace critiq
