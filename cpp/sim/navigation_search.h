// Navigation Search: drive the Stretch's base to the room (of N) that holds the item.
//
// Action (2): [0] base forward velocity (x 0.3 m/s), [1] base turn rate (x 1 rad/s).
// Features f (2 + 2N), shared by both views:
//   [0] cos(base yaw)  [1] sin(base yaw)  [2+2i .. 3+2i] room i centre minus base xy (m)
// Teacher observation (2 + 3N): f, then [2+2N+i] goal one-hot.
// Student observation (2 + 3N): f, then [2+2N+i] visited_i = 1 once within 1 m of room i.
// Success: within 1 m of the goal room. Failure: base roll or pitch > 0.5 rad.
// Reward: -0.1 per step, -1 per step in collision, -0.1 when ||a|| < 0.25, +10 success,
//   -50 failure. Horizon 400 (500 in evaluation). Potential (shaping): minus the base's distance to
//   the room's centre.
#pragma once

#include <vector>

#include "env.h"
#include "stretch.h"
#include "teacher.h"

namespace critiq {

class NavigationSearch : public MujocoEnv {
 public:
  static constexpr int kDefaultOptions = 4, kMinOptions = 2, kMaxOptions = 6;
  static constexpr HorizonRule kHorizons{400, 500, 100, kDefaultOptions};  // steps (docs/tasks.md)
  static constexpr double kReach = 1.0;       // visited / success radius (m)
  static constexpr double kSpeed = 0.3;       // m/s per unit action (Stretch's maximum)
  static constexpr double kTurnRate = 1.0;    // rad/s per unit action
  static constexpr double kHalfWorld = 5.0;   // 10 x 10 m, walled

  explicit NavigationSearch(const EnvOptions& opt);
  const char* name() const override { return "nav"; }
  int action_dim() const override { return 2; }
  int eval_horizon() const override { return kHorizons.Eval(num_options_); }

  // Room i's centre (world xy): the authors' four, then two more.
  static void RoomXY(int i, double* xy);
  // Minus the base's distance to room `context`'s centre (no wall stands between).
  double Potential(const float* x, int context) const override;

 protected:
  int feature_dim() const override { return 2 + 2 * num_options_; }
  void Features(float* out) const override;
  void ResetState(Rng& rng) override;
  void ApplyAction(const float* a) override;
  void BeforeSubstep() override;
  bool SubstepCollision() const override { return data_->ncon > 0; }
  void UpdateTried() override;
  bool SucceededFor(int context) const override;
  bool Failed() const override;
  double Reward(const StepResult& r) const override;

 private:
  double DistanceToRoom(int i) const;
  Stretch robot_;
  double v_ = 0.0, w_ = 0.0;  // commanded velocities of the current step
  bool small_action_ = false;
};

class NavTeacher : public Teacher {
 public:
  explicit NavTeacher(int num_options) : n_(num_options) {}
  void Act(const TeacherObs& obs, float* action) const override;

 private:
  int n_;
};

}  // namespace critiq
