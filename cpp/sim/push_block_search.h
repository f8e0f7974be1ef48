// Push Block Search: push a block across a table to the right one of N goal spots.
//
// Action (3): [0] base forward velocity (x 0.1 m/s), [1] arm extension delta (0.01 m),
//   [2] wrist yaw delta (0.01 rad). The end effector is a vertical rod under the gripper.
// Features f (4 + 2N), shared by both views:
//   [0] wrist yaw (rad)  [1] arm extension (m)  [2..3] block xy minus end-effector xy (m)
//   [4+2j .. 5+2j] target j xy minus block xy (m)
// Teacher observation (4 + 3N): f, then [4+2N+j] goal one-hot.
// Student observation (4 + 3N): f, then [4+2N+j] visited_j = 1 once the block came within 0.06 m.
// Success: block within 0.06 m (xy) of the goal spot. Failure: block z off by > 0.2 m (fell).
// Reward: -0.1 per step, +20 success, -20 failure. Potential (shaping): minus the block's distance
// to the spot and 0.2 x the end effector's to the block. Horizon 150 in training and evaluation
// (TASKS.md: 100; here an exhaustive search of three spots takes 120-160 steps).
#pragma once

#include <vector>

#include "env.h"
#include "stretch.h"
#include "teacher.h"

namespace critiq {

class PushBlockSearch : public MujocoEnv {
 public:
  static constexpr int kDefaultOptions = 3, kMinOptions = 2, kMaxOptions = 5;
  static constexpr HorizonRule kHorizons{150, 200, 0, kDefaultOptions};  // steps (docs/tasks.md)
  static constexpr double kReach = 0.06;        // visited / success radius (m)
  static constexpr double kBaseSpeed = 0.1;     // m/s per unit action
  static constexpr double kTableTop = 0.30;     // table surface height (m)
  static constexpr double kBlockHalf = 0.02;    // 4 cm block
  static constexpr double kBlockX = 0.0, kBlockY = 0.70;  // block start (m)
  static constexpr double kArcRadius = 0.22;    // targets on an arc around the block start (m)

  explicit PushBlockSearch(const EnvOptions& opt);
  const char* name() const override { return "push"; }
  int action_dim() const override { return 3; }
  int eval_horizon() const override { return kHorizons.Eval(num_options_); }

  // Target j's xy (world).
  static void TargetXY(int n, int j, double* xy);
  // Minus the block's distance to spot `context` and 0.2 x the end effector's to the block (the
  // authors' push teacher's reward weighed the two so).
  double Potential(const float* x, int context) const override;

 protected:
  int feature_dim() const override { return 4 + 2 * num_options_; }
  void Features(float* out) const override;
  void ResetState(Rng& rng) override;
  void ApplyAction(const float* a) override;
  void UpdateTried() override;
  bool SucceededFor(int context) const override;
  bool Failed() const override;
  double Reward(const StepResult& r) const override;

 private:
  double BlockToTarget(int j) const;
  Stretch robot_;
  int block_joint_, block_body_, rod_geom_;
  std::vector<double> targets_;  // (N x 2)
};

class PushTeacher : public Teacher {
 public:
  explicit PushTeacher(int num_options) : n_(num_options) {}
  void Act(const TeacherObs& obs, float* action) const override;

 private:
  int n_;
};

}  // namespace critiq
