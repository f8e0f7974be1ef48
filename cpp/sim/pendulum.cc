// Pendulum-v1 dynamics (explicit Euler on the velocity, then the angle) and its swing-up teacher.
#include "pendulum.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace critiq {

Pendulum::Pendulum(const EnvOptions& opt)
    : Env(0, opt.horizon > 0 ? opt.horizon : kHorizons.train) {
  if (opt.options != 0) throw std::runtime_error("pendulum has no options, got " + std::to_string(opt.options));
}

double Pendulum::WrapAngle(double x) {
  const double two_pi = 2.0 * M_PI;
  double r = std::fmod(x + M_PI, two_pi);
  if (r < 0.0) r += two_pi;  // Python's % takes the divisor's sign
  return r - M_PI;
}

void Pendulum::Features(float* out) const {
  out[0] = static_cast<float>(std::cos(th_));
  out[1] = static_cast<float>(std::sin(th_));
  out[2] = static_cast<float>(thdot_);
}

void Pendulum::ResetSim(Rng& rng) {
  th_ = rng.Uniform(-M_PI, M_PI);
  thdot_ = rng.Uniform(-1.0, 1.0);
  u_ = 0.0;
  cost_ = 0.0;
}

bool Pendulum::Simulate(bool* collision) {
  *collision = false;
  const double th = WrapAngle(th_);
  cost_ = th * th + 0.1 * thdot_ * thdot_ + 0.001 * u_ * u_;
  const double acc = 3.0 * kG / (2.0 * kLength) * std::sin(th_) + 3.0 / (kMass * kLength * kLength) * u_;
  thdot_ = std::clamp(thdot_ + acc * kDt, -kMaxSpeed, kMaxSpeed);
  th_ += thdot_ * kDt;
  return std::isfinite(th_) && std::isfinite(thdot_);
}

void Pendulum::SaveSim(std::vector<double>* out) const {
  out->resize(2);
  (*out)[0] = th_;
  (*out)[1] = thdot_;
}

bool Pendulum::RestoreSim(const std::vector<double>& in) {
  if (in.size() != 2) return false;
  th_ = in[0];
  thdot_ = in[1];
  return true;
}

void PendulumTeacher::Act(const TeacherObs& obs, float* a) const {
  const double c = obs.x[0], s = obs.x[1], w = obs.x[2];
  const double th = std::atan2(s, c);
  // Per unit inertia: thddot = 15 sin(th) + 3 u, so E = w^2 / 2 + 15 cos(th) is 15 at rest upright.
  const double energy = 0.5 * w * w + 15.0 * c;
  double u;
  if (c > 0.85 && std::abs(w) < 4.0) {
    u = -(10.0 * th + 2.0 * w);  // PD catch: closed loop thddot ~ -15 th - 6 w
  } else {
    u = 2.0 * (15.0 - energy) * (w >= 0.0 ? 1.0 : -1.0);  // pump energy in the swing direction
  }
  a[0] = Clip1(u / Pendulum::kMaxTorque);
}

}  // namespace critiq
