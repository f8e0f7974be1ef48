// The discriminator's training, scores and action gradient; the critical-state test.
#include "imitation/discriminator.h"

#include <cmath>

namespace critiq {

float Sigmoid(float x) { return 1.0f / (1.0f + std::exp(-x)); }

void SampleIndices(Rng& rng, int64_t n, int batch, std::vector<int>* idx) {
  idx->resize(batch);
  for (int& i : *idx) i = static_cast<int>(rng.Uniform() * n);
}

namespace {
std::vector<int> Sizes(int in, const std::vector<int>& hidden) {
  std::vector<int> s = {in};
  s.insert(s.end(), hidden.begin(), hidden.end());
  s.push_back(1);
  return s;
}
AdamConfig WithLr(float lr) {
  AdamConfig c;
  c.lr = lr;
  return c;
}
}  // namespace

Discriminator::Discriminator(int obs_dim, int act_dim, const std::vector<int>& hidden, float lr, Rng& rng)
    : obs_dim_(obs_dim), act_dim_(act_dim),
      net_(Sizes(obs_dim + act_dim, hidden), Activation::kRelu, Activation::kNone, rng),
      adam_(net_, WithLr(lr)) {}

double Discriminator::Train(const ConstMap& teacher_obs, const ConstMap& teacher_act,
                            const ConstMap& student_obs, const ConstMap& student_act, int steps,
                            int batch, Rng& rng) {
  const int half = batch / 2 > 0 ? batch / 2 : 1;
  labels_.resize(1, 2 * half);
  labels_.leftCols(half).setOnes();
  labels_.rightCols(half).setZero();
  double loss_sum = 0.0;
  for (int s = 0; s < steps; ++s) {
    z_.resize(obs_dim_ + act_dim_, 2 * half);
    SampleIndices(rng, teacher_obs.cols(), half, &idx_);
    SampleIndices(rng, student_obs.cols(), half, &sidx_);
    for (int k = 0; k < half; ++k) {
      z_.col(k).head(obs_dim_) = teacher_obs.col(idx_[k]);
      z_.col(k).tail(act_dim_) = teacher_act.col(idx_[k]);
      z_.col(half + k).head(obs_dim_) = student_obs.col(sidx_[k]);
      z_.col(half + k).tail(act_dim_) = student_act.col(sidx_[k]);
    }
    net_.ZeroGrad();
    loss_sum += BceWithLogitsLoss(net_.Forward(z_), labels_, &dlogit_);
    net_.BackwardParams(dlogit_);
    adam_.Step(net_);
  }
  return steps > 0 ? loss_sum / steps : 0.0;
}

Eigen::MatrixXf Discriminator::Score(const Eigen::MatrixXf& pairs) {
  return net_.Forward(pairs).unaryExpr([](float x) { return Sigmoid(x); });
}

double Discriminator::MeanScore(const Eigen::MatrixXf& pairs) {
  return net_.Forward(pairs).unaryExpr([](float x) { return Sigmoid(x); }).mean();
}

Eigen::MatrixXf Discriminator::ActionGradient(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& actions,
                                              float lambda) {
  const int batch = static_cast<int>(obs.cols());
  z_.resize(obs_dim_ + act_dim_, batch);
  z_.topRows(obs_dim_) = obs;
  z_.bottomRows(act_dim_) = actions;
  const Eigen::MatrixXf& logit = net_.Forward(z_);
  dlogit_.resize(1, batch);
  for (int k = 0; k < batch; ++k) {
    const float g = Sigmoid(logit(0, k));
    dlogit_(0, k) = -lambda * g * (1.0f - g) / batch;
  }
  const Eigen::MatrixXf& dz = net_.Backward(dlogit_);
  Eigen::MatrixXf da = dz.bottomRows(act_dim_);
  net_.ZeroGrad();
  return da;
}

std::vector<int> CriticalSteps(const float* scores, int n, float kappa) {
  std::vector<int> out;
  for (int t = 0; t < n; ++t) {
    if (scores[t] < kappa) out.push_back(t);
  }
  return out;
}

namespace {

bool LeavesData(int t, const ConstMap& episode, const ConstMap& data, float radius) {
  if (t + 1 >= episode.cols()) return false;
  const float d2 = (data.colwise() - episode.col(t + 1)).colwise().squaredNorm().minCoeff();
  return d2 > radius * radius;
}

}  // namespace

int RolloutStart(const std::vector<int>& critical, const ConstMap& episode, const ConstMap& data, float radius) {
  for (int t : critical) {
    if (LeavesData(t, episode, data, radius)) return t;
  }
  return -1;
}

std::vector<int> RolloutStarts(const std::vector<int>& critical, const ConstMap& episode, const ConstMap& data,
                               float radius, int max_starts) {
  if (max_starts <= 1) {
    const int t = RolloutStart(critical, episode, data, radius);
    return t < 0 ? std::vector<int>{} : std::vector<int>{t};
  }
  std::vector<int> candidates;
  for (int t : critical) {
    if (LeavesData(t, episode, data, radius)) candidates.push_back(t);
  }
  const int n = static_cast<int>(candidates.size());
  if (n <= max_starts) return candidates;
  std::vector<int> out;
  for (int k = 0; k < max_starts; ++k) {
    out.push_back(candidates[static_cast<size_t>(static_cast<int64_t>(k) * (n - 1) / (max_starts - 1))]);
  }
  return out;
}

void Discriminator::SaveTo(std::ostream& out) const {
  net_.SaveTo(out);
  adam_.SaveTo(out);
}

void Discriminator::LoadFrom(std::istream& in, const std::string& source) {
  net_.LoadWeightsFrom(in, source);
  adam_.LoadFrom(in, source);
}

}  // namespace critiq
