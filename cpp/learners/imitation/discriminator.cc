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

Discriminator::Discriminator(int obs_dim, int act_dim, const std::vector<int>& hidden, float lr, Rng& rng,
                             int window)
    : obs_dim_(obs_dim), act_dim_(act_dim), window_(window),
      net_(Sizes((obs_dim + act_dim) * window, hidden), Activation::kRelu, Activation::kNone, rng),
      adam_(net_, WithLr(lr)) {}

double Discriminator::Train(const ConstMap& teacher_obs, const ConstMap& teacher_act,
                            const ConstMap& student_obs, const ConstMap& student_act, int steps,
                            int batch, Rng& rng) {
  auto pairs = [this](const ConstMap& obs, const ConstMap& act) {
    return [this, &obs, &act](const std::vector<int>& idx, Eigen::MatrixXf* z, int col) {
      for (size_t k = 0; k < idx.size(); ++k) {
        z->col(col + static_cast<int>(k)).head(obs_dim_) = obs.col(idx[k]);
        z->col(col + static_cast<int>(k)).tail(act_dim_) = act.col(idx[k]);
      }
    };
  };
  return TrainOn(teacher_obs.cols(), pairs(teacher_obs, teacher_act), student_obs.cols(),
                 pairs(student_obs, student_act), steps, batch, 1.f, rng);
}

double Discriminator::TrainOn(int64_t n_teacher, const Fill& teacher, int64_t n_student, const Fill& student,
                              int steps, int batch, float label, Rng& rng) {
  const int half = batch / 2 > 0 ? batch / 2 : 1;
  labels_.resize(1, 2 * half);
  labels_.leftCols(half).setConstant(label);
  labels_.rightCols(half).setConstant(1.f - label);
  double loss_sum = 0.0;
  for (int s = 0; s < steps; ++s) {
    z_.resize(input_dim(), 2 * half);
    SampleIndices(rng, n_teacher, half, &idx_);
    SampleIndices(rng, n_student, half, &sidx_);
    teacher(idx_, &z_, 0);
    student(sidx_, &z_, half);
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

int BandCriticalStep(const float* scores, int n, float band, int run) {
  int flagged = 0;
  for (int t = 0; t < n; ++t) {
    flagged = std::abs(scores[t] - 0.5f) > band ? flagged + 1 : 0;
    if (flagged >= run) return t;
  }
  return -1;
}

void FillWindow(const ConstMap& obs, const ConstMap& act, int64_t start, int64_t t, int window, Eigen::MatrixXf* z,
                int col) {
  const int d = static_cast<int>(obs.rows()), a = static_cast<int>(act.rows());
  for (int k = 0; k < window; ++k) {
    const int64_t j = t - (window - 1) + k;
    auto slot = z->col(col).segment(static_cast<int64_t>(k) * (d + a), d + a);
    if (j < start) {
      slot.head(d) = obs.col(start);
      slot.tail(a).setZero();
    } else {
      slot.head(d) = obs.col(j);
      slot.tail(a) = act.col(j);
    }
  }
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
