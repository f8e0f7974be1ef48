// Pendulum swing-up, gym's Pendulum-v1 in C++: the yardstick for the RL learner itself (no hidden
// options, so num_options() == 0 and both views are equal).
//
// Action (1): [0] torque / 2 (the torque is 2 x action, in [-2, 2] N m).
// Teacher and student observation (3): [0] cos(theta)  [1] sin(theta)  [2] theta dot (rad/s),
//   theta = 0 upright.
// Reward: -(theta^2 + 0.1 thetadot^2 + 0.001 u^2) from the state before the step (theta wrapped
//   to [-pi, pi)). No terminal events; truncated after 200 steps (training and evaluation).
#pragma once

#include <vector>

#include "env.h"
#include "teacher.h"

namespace critiq {

class Pendulum : public Env {
 public:
  static constexpr double kMaxSpeed = 8.0;   // rad/s, the velocity clip
  static constexpr double kMaxTorque = 2.0;  // N m for |action| = 1
  static constexpr double kDt = 0.05;        // s per step
  static constexpr double kG = 10.0, kMass = 1.0, kLength = 1.0;
  static constexpr int kDefaultOptions = 0, kMinOptions = 0, kMaxOptions = 0;  // no hidden options
  static constexpr HorizonRule kHorizons{200, 200, 0, kDefaultOptions};  // steps (docs/tasks.md)

  explicit Pendulum(const EnvOptions& opt);
  const char* name() const override { return "pendulum"; }
  int action_dim() const override { return 1; }
  int eval_horizon() const override { return kHorizons.Eval(num_options_); }
  void ZeroVelocities() override { thdot_ = 0.0; }

  double theta() const { return th_; }
  double theta_dot() const { return thdot_; }
  // Wraps an angle to [-pi, pi), as gym's angle_normalize.
  static double WrapAngle(double x);

 protected:
  int feature_dim() const override { return 3; }
  void Features(float* out) const override;
  void ResetSim(Rng& rng) override;
  void ApplyAction(const float* a) override { u_ = kMaxTorque * a[0]; }
  bool Simulate(bool* collision) override;
  void SaveSim(std::vector<double>* out) const override;
  bool RestoreSim(const std::vector<double>& in) override;
  void UpdateTried() override {}
  bool SucceededFor(int) const override { return false; }
  bool Failed() const override { return false; }
  double Reward(const StepResult&) const override { return -cost_; }

 private:
  double th_ = 0.0, thdot_ = 0.0;  // angle from upright (rad), angular velocity (rad/s)
  double u_ = 0.0;                 // torque of the current step (N m)
  double cost_ = 0.0;              // cost of the last step
};

// Energy-pumping swing-up, then a PD catch near upright. A reference controller (Pendulum has
// no context to hide); it reaches about -150 mean return.
class PendulumTeacher : public Teacher {
 public:
  void Act(const TeacherObs& obs, float* action) const override;
};

}  // namespace critiq
