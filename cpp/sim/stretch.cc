// The simulated Stretch: id lookup, servo targets and base velocity commands.
#include "stretch.h"

#include <algorithm>
#include <cmath>

#include "mujoco_util.h"

namespace critiq {

Stretch::Stretch(mjModel* m) : m_(m) {
  base_x_joint = JointId(m, "base_x");
  base_y_joint = JointId(m, "base_y");
  base_yaw_joint = JointId(m, "base_yaw");
  lift_joint = JointId(m, "lift");
  arm_joint = JointId(m, "arm");
  wrist_yaw_joint = JointId(m, "wrist_yaw");
  finger_l_joint = JointId(m, "finger_l");
  finger_r_joint = JointId(m, "finger_r");
  base_x_act = ActuatorId(m, "base_x");
  base_y_act = ActuatorId(m, "base_y");
  base_yaw_act = ActuatorId(m, "base_yaw");
  lift_act = ActuatorId(m, "lift");
  arm_act = ActuatorId(m, "arm");
  wrist_yaw_act = ActuatorId(m, "wrist_yaw");
  finger_l_act = ActuatorId(m, "finger_l");
  finger_r_act = ActuatorId(m, "finger_r");
  base_body = BodyId(m, "base");
  grip_site = SiteId(m, "grip");
  // Gravity compensation for everything the lift carries (2.2.2 has no gravcomp).
  const int carriage = BodyId(m, "lift_carriage");
  m->actuator_biasprm[lift_act * mjNBIAS + 0] =
      -m->opt.gravity[2] * m->body_subtreemass[carriage];
}

void Stretch::SetBaseDrive(mjModel* m, double linear_damping, double yaw_damping) const {
  m->dof_damping[m->jnt_dofadr[base_x_joint]] = linear_damping;
  m->dof_damping[m->jnt_dofadr[base_y_joint]] = linear_damping;
  m->dof_damping[m->jnt_dofadr[base_yaw_joint]] = yaw_damping;
  m->actuator_gear[base_x_act * 6] = linear_damping;
  m->actuator_gear[base_y_act * 6] = linear_damping;
  m->actuator_gear[base_yaw_act * 6] = yaw_damping;
}

void Stretch::SetServo(mjData* d, int joint, int actuator, double q) const {
  d->qpos[m_->jnt_qposadr[joint]] = q;
  d->ctrl[actuator] = q;
}

void Stretch::AddToTarget(const mjModel* m, mjData* d, int actuator, double a) const {
  const double lo = m->actuator_ctrlrange[2 * actuator];
  const double hi = m->actuator_ctrlrange[2 * actuator + 1];
  d->ctrl[actuator] = std::clamp(d->ctrl[actuator] + kJointDelta * a, lo, hi);
}

void Stretch::CommandBase(mjData* d, double v, double w) const {
  const double yaw = base_yaw(d);
  d->ctrl[base_x_act] = v * std::cos(yaw);
  d->ctrl[base_y_act] = v * std::sin(yaw);
  d->ctrl[base_yaw_act] = w;
}

double Stretch::q(const mjData* d, int joint) const { return d->qpos[m_->jnt_qposadr[joint]]; }

double Stretch::base_roll(const mjData* d) const {
  // Roll and pitch from the base frame's z axis (always 0 with this planar base; kept so the
  // failure checks of TASKS.md are real code, not assumptions).
  const mjtNum* R = d->xmat + 9 * base_body;
  return std::atan2(R[7], R[8]);
}

double Stretch::base_pitch(const mjData* d) const {
  const mjtNum* R = d->xmat + 9 * base_body;
  return std::asin(std::clamp(-R[6], -1.0, 1.0));
}

}  // namespace critiq
