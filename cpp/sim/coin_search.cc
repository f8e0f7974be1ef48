// Coin Search: a point walking to boxes; the teacher walks straight to the coin's box.
#include "coin_search.h"

#include <algorithm>
#include <cmath>

namespace critiq {

CoinSearch::CoinSearch(const EnvOptions& opt)
    : Env(CheckOptions("coin", opt.options, kDefaultOptions, kMinOptions, kMaxOptions),
          opt.horizon > 0 ? opt.horizon : kHorizons.train) {}

void CoinSearch::BoxXY(int n, int i, double* xy) {
  const double phi = M_PI - M_PI * i / (n - 1);  // from the left (i = 0) to the right
  xy[0] = std::cos(phi);
  xy[1] = std::sin(phi);
}

double CoinSearch::Distance(int i) const {
  double b[2];
  BoxXY(num_options_, i, b);
  return std::hypot(b[0] - x_, b[1] - y_);
}

void CoinSearch::Features(float* out) const {
  out[0] = static_cast<float>(x_);
  out[1] = static_cast<float>(y_);
}

void CoinSearch::ResetSim(Rng& rng) {
  x_ = rng.Uniform(-0.02, 0.02);
  y_ = rng.Uniform(-0.02, 0.02);
  vx_ = vy_ = 0.0;
}

void CoinSearch::ApplyAction(const float* a) {
  vx_ = kStep * a[0];
  vy_ = kStep * a[1];
}

bool CoinSearch::Simulate(bool* collision) {
  *collision = false;
  x_ = std::clamp(x_ + vx_, -1.5, 1.5);
  y_ = std::clamp(y_ + vy_, -0.5, 1.5);
  return true;
}

void CoinSearch::SaveSim(std::vector<double>* out) const { *out = {x_, y_}; }

bool CoinSearch::RestoreSim(const std::vector<double>& in) {
  if (in.size() != 2) return false;
  x_ = in[0];
  y_ = in[1];
  return true;
}

void CoinSearch::UpdateTried() {
  for (int i = 0; i < num_options_; ++i) {
    if (Distance(i) < kOpen) tried_[i] = 1;
  }
}

bool CoinSearch::SucceededFor(int context) const { return Distance(context) < kOpen; }

double CoinSearch::Reward(const StepResult& r) const { return -0.1 + (r.success ? 10.0 : 0.0); }

void CoinTeacher::Act(const TeacherObs& obs, float* a) const {
  int goal = 0;
  for (int i = 1; i < n_; ++i) {
    if (obs.x[2 + i] > obs.x[2 + goal]) goal = i;
  }
  double b[2];
  CoinSearch::BoxXY(n_, goal, b);
  const double dx = b[0] - obs.x[0], dy = b[1] - obs.x[1];
  // Full speed toward the box, and exactly onto it on the last step.
  const double scale = 1.0 / std::max(std::hypot(dx, dy), CoinSearch::kStep);
  a[0] = Clip1(dx * scale);
  a[1] = Clip1(dy * scale);
}

}  // namespace critiq
