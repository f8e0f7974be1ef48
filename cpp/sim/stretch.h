// The simulated Stretch shared by every task: ids looked up once, joint readings, and the
// actions of TASKS.md (joint deltas of 0.01 x action on the control target; base velocities).
#pragma once

#include <mujoco/mujoco.h>

namespace critiq {

class Stretch {
 public:
  static constexpr double kJointDelta = 0.01;  // control-target change per unit action per step

  // Looks up every id (throws naming a missing one) and sets the lift's gravity bias.
  explicit Stretch(mjModel* m);

  // Base drive: joint damping D (implicit under Euler) and motor gear D, so ctrl = velocity.
  void SetBaseDrive(mjModel* m, double linear_damping, double yaw_damping) const;

  // Writes a servo's position and its control target together (episode start).
  void SetServo(mjData* d, int joint, int actuator, double q) const;
  // Adds kJointDelta * a to an actuator's control target, clamped to its control range.
  void AddToTarget(const mjModel* m, mjData* d, int actuator, double a) const;
  // Commands the base velocity: forward v (m/s along the base heading) and turn w (rad/s).
  void CommandBase(mjData* d, double v, double w) const;

  double q(const mjData* d, int joint) const;
  double base_yaw(const mjData* d) const { return q(d, base_yaw_joint); }
  double base_roll(const mjData* d) const;
  double base_pitch(const mjData* d) const;

  // Joints.
  int base_x_joint, base_y_joint, base_yaw_joint, lift_joint, arm_joint, wrist_yaw_joint,
      finger_l_joint, finger_r_joint;
  // Actuators.
  int base_x_act, base_y_act, base_yaw_act, lift_act, arm_act, wrist_yaw_act, finger_l_act,
      finger_r_act;
  int base_body, grip_site;

 private:
  const mjModel* m_;
};

}  // namespace critiq
