// Drawer Search: N drawers stacked in one cabinet in front of the Stretch; the object is in one.
// The base stays put; the robot must open the right drawer with the others closed.
//
// Action (4): [0] lift, [1] arm extension, [2] wrist yaw, [3] gripper (both fingers);
//   each adds 0.01 x action to its servo target (m or rad).
// Features f (4 + 4N), shared by both views:
//   [0] lift (m)  [1] wrist yaw (rad)  [2] gripper finger opening (m)  [3] arm extension (m)
//   [4+4i .. 6+4i] handle i minus grip point, world xyz (m)   [7+4i] drawer i opening (m)
// Teacher observation (4 + 5N): f, then [4+4N+i] goal one-hot.
// Student observation (4 + 5N): f, then [4+4N+i] opened_i = 1 once drawer i opened > 0.07 m.
// Success: goal drawer open > 0.07 m and every other drawer <= 0.025 m.
// Failure: base roll > 0.05 rad or base yaw off by > pi/8.
// Reward: -0.1 per step, +10 success, -10 failure. Horizon 150 (200 in evaluation); TASKS.md
// says 100 (150), but here the teacher needs ~50 steps for its first drawer and ~65 for each
// further one (close, move, open), so an exhaustive search of three takes ~180.
#pragma once

#include <vector>

#include "env.h"
#include "stretch.h"
#include "teacher.h"

namespace critiq {

class DrawerSearch : public MujocoEnv {
 public:
  static constexpr int kDefaultOptions = 3, kMinOptions = 2, kMaxOptions = 5;
  static constexpr HorizonRule kHorizons{150, 200, 80, kDefaultOptions};  // steps (docs/tasks.md)
  static constexpr double kOpened = 0.07;      // opened_i and success threshold (m)
  static constexpr double kClosed = 0.025;     // other drawers must be at most this open (m)
  static constexpr double kFrontY = 0.63;      // cabinet front face, world y (m)
  static constexpr double kHandleOut = 0.05;   // handle bar in front of the drawer face (m)
  static constexpr double kBottomZ = 0.25;     // bottom drawer's handle height (m)
  static constexpr double kPitchZ = 0.21;      // vertical spacing of the drawers (m)

  explicit DrawerSearch(const EnvOptions& opt);
  const char* name() const override { return "drawer"; }
  int action_dim() const override { return 4; }
  int eval_horizon() const override { return kHorizons.Eval(num_options_); }

  double opening(int i) const;

 protected:
  int feature_dim() const override { return 4 + 4 * num_options_; }
  void Features(float* out) const override;
  void ResetState(Rng& rng) override;
  void ApplyAction(const float* a) override;
  void UpdateTried() override;
  bool SucceededFor(int context) const override;
  bool Failed() const override;
  double Reward(const StepResult& r) const override;

 private:
  Stretch robot_;
  std::vector<int> drawer_joint_, handle_site_;
};

class DrawerTeacher : public Teacher {
 public:
  explicit DrawerTeacher(int num_options) : n_(num_options) {}
  void Act(const TeacherObs& obs, float* action) const override;

 private:
  int n_;
};

}  // namespace critiq
