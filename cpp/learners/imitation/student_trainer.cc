// The student's training on the aggregated pairs, its label weights and its weight average.
#include "imitation/student_trainer.h"

#include <algorithm>
#include <cmath>

namespace critiq {
namespace {

// label_baseline_steps: the most one pair may weigh against a pair of average steps to go
// (AWR's clip).
constexpr float kMaxLabelWeight = 20.f;

// Column k of a per-sample gradient times weight[idx[k]] over the batch's mean weight (a batch
// whose weights are all 0 is left as it is).
void WeightColumns(const std::vector<float>& weight, const std::vector<int>& idx, Eigen::MatrixXf* d) {
  double sum = 0.0;
  for (int i : idx) sum += weight[i];
  if (sum <= 0.0) return;
  const float scale = static_cast<float>(idx.size() / sum);
  for (size_t k = 0; k < idx.size(); ++k) d->col(k) *= weight[idx[k]] * scale;
}

ConstMap Obs(const CritiqDataset& d) { return {d.obs.data(), d.obs_dim, d.size()}; }
ConstMap Act(const CritiqDataset& d) { return {d.act.data(), d.act_dim, d.size()}; }

}  // namespace

void Gather(const ConstMap& src, const std::vector<int>& idx, Eigen::MatrixXf* out) {
  out->resize(src.rows(), idx.size());
  for (size_t k = 0; k < idx.size(); ++k) out->col(k) = src.col(idx[k]);
}

StudentTrainer::StudentTrainer(const ImitationConfig& c, int obs_dim, int act_dim, StudentNet* student,
                               std::function<void()> check_stop)
    : c_(c), obs_dim_(obs_dim), act_dim_(act_dim), student_(student), check_stop_(std::move(check_stop)) {}

void StudentTrainer::Build(Rng& rng, const std::string& task, int num_options) {
  StudentNet& s = *student_;
  s.task = task;
  s.num_options = num_options;
  s.memory = c_.memory;
  if (s.memory == Memory::kGru) s.gru = Gru(obs_dim_, c_.gru_hidden, rng);
  std::vector<int> sizes = {s.memory == Memory::kGru ? c_.gru_hidden : obs_dim_};
  sizes.insert(sizes.end(), c_.hidden.begin(), c_.hidden.end());
  sizes.push_back(act_dim_);
  s.net = Mlp(sizes, c_.activation, Activation::kTanh, rng);
  adam_cfg_.lr = c_.lr;
  adam_ = std::make_unique<Adam>(s.net, adam_cfg_);
  if (s.memory == Memory::kGru) gru_adam_ = std::make_unique<Adam>(s.gru, adam_cfg_);
  const int disc_obs = obs_dim_ + (c_.disc_input == DiscInput::kMemory ? c_.gru_hidden : 0);
  disc_.emplace(disc_obs, act_dim_, c_.disc_hidden, c_.disc_lr, rng, c_.gate == CritiqGate::kBand ? c_.gate_window : 1);
  average_ = c_.ema > 0.f ? s.GetParams() : std::vector<float>();
}

void StudentTrainer::Reinit(Rng& rng) {
  if (student_->memory == Memory::kGru) {
    student_->gru.Init(rng);
    gru_adam_ = std::make_unique<Adam>(student_->gru, adam_cfg_);
  }
  student_->net.Init(rng);
  adam_ = std::make_unique<Adam>(student_->net, adam_cfg_);
}

const StudentNet& StudentTrainer::Acting() {
  if (c_.ema <= 0.f) return *student_;
  acting_ = *student_;
  acting_.SetParams(average_);
  return acting_;
}

// average += (1 - ema) (weights - average), after every gradient step.
void StudentTrainer::UpdateAverage() {
  const float w = 1.f - c_.ema;
  float* avg = average_.data();
  auto update = [&](auto& net) {
    for (int b = 0; b < net.num_param_blocks(); ++b) {
      const ParamBlock block = net.param_block(b);
      for (int64_t i = 0; i < block.size; ++i) avg[i] += w * (block.param[i] - avg[i]);
      avg += block.size;
    }
  };
  if (student_->memory == Memory::kGru) update(student_->gru);
  update(student_->net);
}

std::vector<float> StudentTrainer::LabelWeights(const CritiqDataset& data, const ConstMap& nobs, float discount,
                                                Rng& rng) {
  std::vector<float> weight(data.size());
  std::vector<float> baseline;
  if (c_.label_baseline_steps > 0) baseline = MeanStepsToGo(data, nobs, rng);
  for (int64_t i = 0; i < data.size(); ++i) {
    const float to_go = static_cast<float>(data.steps_to_go[i]);
    weight[i] = baseline.empty() ? std::pow(discount, to_go)
                                 : std::min(kMaxLabelWeight, std::pow(discount, to_go - baseline[i]));
  }
  return weight;
}

// The mean steps to go at each pair's observation: a 64 x 64 ReLU net (from fresh weights, its
// own generator seeded from the run's) regressed on the data's steps to go for
// label_baseline_steps Adam steps, then evaluated on every pair. With sequences it learns from
// the labelled pairs alone (a history pair is on no teacher rollout).
std::vector<float> StudentTrainer::MeanStepsToGo(const CritiqDataset& data, const ConstMap& nobs, Rng& run_rng) {
  Rng rng(run_rng.Next());
  const int64_t n = data.size();
  const std::vector<int> pool = data.sequences ? data.LabelledIndices() : std::vector<int>();
  const int64_t m = data.sequences ? static_cast<int64_t>(pool.size()) : n;
  if (m == 0) return std::vector<float>(n, 0.f);
  double total = 0.0;
  for (int32_t t : data.steps_to_go) total += t;
  const float scale = static_cast<float>(std::max(1.0, total / m));  // targets of order 1
  Mlp net({obs_dim_, 64, 64, 1}, Activation::kRelu, Activation::kNone, rng);
  Adam adam(net, adam_cfg_);
  const int batch = static_cast<int>(std::min<int64_t>(c_.batch, m));
  Eigen::MatrixXf target(1, batch), d;
  for (int step = 0; step < c_.label_baseline_steps; ++step) {
    if (step % 64 == 0) check_stop_();
    SampleIndices(rng, m, batch, &idx_);
    if (data.sequences) {
      for (int& i : idx_) i = pool[i];
    }
    Gather(nobs, idx_, &xb_);
    for (int k = 0; k < batch; ++k) target(0, k) = data.steps_to_go[idx_[k]] / scale;
    net.ZeroGrad();
    MseLoss(net.Forward(xb_), target, &d);
    net.BackwardParams(d);
    adam.Step(net);
  }
  std::vector<float> mean(n);
  for (int64_t first = 0; first < n; first += 4096) {
    const int64_t cols = std::min<int64_t>(4096, n - first);
    const Eigen::MatrixXf& pred = net.Forward(nobs.middleCols(first, cols));
    for (int64_t k = 0; k < cols; ++k) mean[first + k] = scale * pred(0, k);
  }
  return mean;
}

double StudentTrainer::Train(const CritiqDataset& data, const Eigen::MatrixXf& student_states, int steps,
                             bool adversarial, float welsch_scale, float discount, Rng& rng) {
  StudentNet& s = *student_;
  const Eigen::MatrixXf norm_obs = s.norm.Apply(Obs(data));
  const ConstMap nobs(norm_obs.data(), obs_dim_, data.size());
  const ConstMap acts = Act(data);
  std::vector<float> weight;
  if (discount < 1.f) weight = LabelWeights(data, nobs, discount, rng);
  if (s.memory == Memory::kGru) return TrainSequences(data, nobs, weight, steps, rng);
  const int batch = static_cast<int>(std::min<int64_t>(c_.batch, data.size()));
  for (int step = 0; step < steps; ++step) {
    if (step % 64 == 0) check_stop_();
    SampleIndices(rng, data.size(), batch, &idx_);
    Gather(nobs, idx_, &xb_);
    Gather(acts, idx_, &yb_);
    s.net.ZeroGrad();
    const Eigen::MatrixXf& pred = s.net.Forward(xb_);
    if (welsch_scale > 0.f) {
      WelschLoss(pred, yb_, welsch_scale, &dpred_);
    } else {
      MseLoss(pred, yb_, &dpred_);
    }
    if (!weight.empty()) WeightColumns(weight, idx_, &dpred_);
    s.net.BackwardParams(dpred_);
    if (adversarial && c_.lambda > 0.0f && student_states.cols() > 0) {
      const ConstMap ss(student_states.data(), obs_dim_, student_states.cols());
      SampleIndices(rng, student_states.cols(), batch, &sidx_);
      Gather(ss, sidx_, &sb_);
      const Eigen::MatrixXf actions = s.net.Forward(sb_);
      s.net.Backward(disc_->ActionGradient(sb_, actions, c_.lambda));
    }
    adam_->Step(s.net);
    if (c_.ema > 0.f) UpdateAverage();
  }
  const int n = static_cast<int>(std::min<int64_t>(4096, data.size()));
  SampleIndices(rng, data.size(), n, &idx_);
  Gather(nobs, idx_, &xb_);
  Gather(acts, idx_, &yb_);
  // The mean squared error whatever the training loss: the aliasing error the figures compare.
  return static_cast<double>(MseLoss(s.net.Forward(xb_), yb_, &dpred_));
}

double StudentTrainer::TrainSequences(const CritiqDataset& data, const ConstMap& nobs, const std::vector<float>& weight,
                                      int steps, Rng& rng) {
  std::vector<std::pair<int64_t, int>> seqs;  // each sequence's first pair and length
  for (int64_t i = 0; i < data.size(); ++i) {
    if (data.sequence_start[i] || seqs.empty()) seqs.emplace_back(i, 0);
    ++seqs.back().second;
  }
  const ConstMap acts = Act(data);
  std::vector<std::pair<int64_t, int>> pick(c_.seq_batch);
  for (int step = 0; step < steps; ++step) {
    if (step % 64 == 0) check_stop_();
    SampleIndices(rng, static_cast<int64_t>(seqs.size()), c_.seq_batch, &idx_);
    for (int b = 0; b < c_.seq_batch; ++b) pick[b] = seqs[idx_[b]];
    student_->gru.ZeroGrad();
    student_->net.ZeroGrad();
    SequenceLoss(data, nobs, acts, weight, pick, /*grads=*/true);
    gru_adam_->Step(student_->gru);
    adam_->Step(student_->net);
    if (c_.ema > 0.f) UpdateAverage();
  }
  const int n = static_cast<int>(std::min<size_t>(64, seqs.size()));
  SampleIndices(rng, static_cast<int64_t>(seqs.size()), n, &idx_);
  pick.resize(n);
  for (int b = 0; b < n; ++b) pick[b] = seqs[idx_[b]];
  return SequenceLoss(data, nobs, acts, {}, pick, /*grads=*/false);
}

double StudentTrainer::SequenceLoss(const CritiqDataset& data, const ConstMap& nobs, const ConstMap& acts,
                                    const std::vector<float>& weight,
                                    const std::vector<std::pair<int64_t, int>>& pick, bool grads) {
  StudentNet& s = *student_;
  const int batch = static_cast<int>(pick.size());
  int steps = 0;
  int64_t labels = 0;
  double weight_sum = 0.0;
  for (const auto& [first, len] : pick) {
    steps = std::max(steps, len);
    for (int t = 0; t < len; ++t) {
      labels += data.labelled[first + t];
      if (!weight.empty() && data.labelled[first + t]) weight_sum += weight[first + t];
    }
  }
  if (labels == 0) return 0.0;
  // With label weights each labelled step's gradient is scaled by its weight over the batch's
  // mean weight (as WeightColumns does for pairs; a batch whose weights are all 0 is left as it is).
  const bool weighted = !weight.empty() && weight_sum > 0.0;
  const float mean_weight = weighted ? static_cast<float>(weight_sum / static_cast<double>(labels)) : 1.f;
  // Time-major: step t of sequence b is column t * batch + b; steps past a sequence's end are
  // zeros and carry no loss.
  seq_x_.setZero(obs_dim_, int64_t{steps} * batch);
  for (int b = 0; b < batch; ++b) {
    const auto& [first, len] = pick[b];
    for (int t = 0; t < len; ++t) seq_x_.col(int64_t{t} * batch + b) = nobs.col(first + t);
  }
  const int window = c_.bptt > 0 ? std::min(c_.bptt, steps) : steps;
  const float scale = 2.f / static_cast<float>(labels * act_dim_);
  seq_h_.setZero(s.gru.hidden_dim(), batch);
  double loss = 0.0;
  std::vector<int> cols;  // the window's labelled columns: the Mlp runs on these alone
  for (int w0 = 0; w0 < steps; w0 += window) {
    const int len = std::min(window, steps - w0);
    cols.clear();
    for (int t = 0; t < len; ++t) {
      for (int b = 0; b < batch; ++b) {
        const auto& [first, n] = pick[b];
        if (w0 + t < n && data.labelled[first + w0 + t]) cols.push_back(t * batch + b);
      }
    }
    const Eigen::MatrixXf x = seq_x_.middleCols(int64_t{w0} * batch, int64_t{len} * batch);
    const Eigen::MatrixXf& h = s.gru.Forward(x, seq_h_, len);
    seq_h_ = h.rightCols(batch);
    if (cols.empty()) continue;
    Gather(ConstMap(h.data(), h.rows(), h.cols()), cols, &xb_);
    dpred_ = s.net.Forward(xb_);
    for (size_t k = 0; k < cols.size(); ++k) {
      const int t = cols[k] / batch, b = cols[k] % batch;
      dpred_.col(k) -= acts.col(pick[b].first + w0 + t);
    }
    loss += dpred_.squaredNorm();
    if (grads) {
      dpred_ *= scale;
      if (weighted) {
        for (size_t k = 0; k < cols.size(); ++k) {
          const int t = cols[k] / batch, b = cols[k] % batch;
          dpred_.col(k) *= weight[pick[b].first + w0 + t] / mean_weight;
        }
      }
      const Eigen::MatrixXf& dsel = s.net.Backward(dpred_);
      seq_y_.setZero(s.gru.hidden_dim(), int64_t{len} * batch);  // d loss / d h of the window
      for (size_t k = 0; k < cols.size(); ++k) seq_y_.col(cols[k]) = dsel.col(k);
      s.gru.Backward(seq_y_);
    }
  }
  return loss / static_cast<double>(labels * act_dim_);
}

Eigen::MatrixXf SequenceStates(const StudentNet& s, const ConstMap& nobs, const std::vector<uint8_t>& sequence_start) {
  const int hidden = s.gru.hidden_dim();
  Eigen::MatrixXf out(hidden, nobs.cols());
  Eigen::VectorXf h = Eigen::VectorXf::Zero(hidden);
  Eigen::VectorXf x(nobs.rows());
  std::vector<float> ws = s.gru.MakeWorkspace();
  for (Eigen::Index i = 0; i < nobs.cols(); ++i) {
    if (sequence_start[i]) h.setZero();
    x = nobs.col(i);
    s.gru.Infer(x.data(), h.data(), &ws);
    out.col(i) = h;
  }
  return out;
}

}  // namespace critiq
