// Push Block Search: scene generation, task logic and the privileged pushing teacher.
#include "push_block_search.h"

#include <cmath>
#include <cstdio>
#include <string>

namespace critiq {
namespace {

int Options(const EnvOptions& opt) {
  return CheckOptions("push", opt.options, PushBlockSearch::kDefaultOptions,
                      PushBlockSearch::kMinOptions, PushBlockSearch::kMaxOptions);
}

std::string TargetsXml(int n) {
  std::string s;
  char buf[256];
  for (int j = 0; j < n; ++j) {
    double xy[2];
    PushBlockSearch::TargetXY(n, j, xy);
    std::snprintf(buf, sizeof(buf),
                  "<geom name=\"target%d\" type=\"cylinder\" size=\"%.3f 0.001\" pos=\"%.4f %.4f "
                  "%.4f\" contype=\"0\" conaffinity=\"0\" rgba=\"0.2 0.5 0.9 0.6\"/>\n",
                  j, PushBlockSearch::kReach, xy[0], xy[1], PushBlockSearch::kTableTop + 0.001);
    s += buf;
  }
  return s;
}

// The rod end effector (radius 0.01, half-length 0.05) under the gripper's pocket centre.
const char* kRodXml =
    "<geom name=\"rod\" type=\"capsule\" size=\"0.01 0.05\" pos=\"0 0.0725 -0.08\" "
    "rgba=\"0.9 0.3 0.2 1\" mass=\"0.05\"/>";

UniqueMjModel BuildModel(const EnvOptions& opt) {
  const std::string dir = opt.models_dir.empty() ? DefaultModelsDir() : opt.models_dir;
  return LoadModel(dir, "push_block_search.xml",
                   {{"OPTIONS", TargetsXml(Options(opt))}, {"END_EFFECTOR", kRodXml}});
}

// Lift that puts the rod's bottom 5 mm above the table.
constexpr double kLift = PushBlockSearch::kTableTop + 0.045;
constexpr double kBaseY = 0.15;  // the base sits 0.15 m to the side so the rod reaches 0.57-1.09

}  // namespace

void PushBlockSearch::TargetXY(int n, int j, double* xy) {
  // Evenly spread on an arc from 150 to 30 degrees around the block's start.
  const double phi = (150.0 - 120.0 * j / (n - 1)) * M_PI / 180.0;
  xy[0] = kBlockX + kArcRadius * std::cos(phi);
  xy[1] = kBlockY + kArcRadius * std::sin(phi);
}

PushBlockSearch::PushBlockSearch(const EnvOptions& opt)
    : MujocoEnv(BuildModel(opt), Options(opt), /*frame_skip=*/20, opt.horizon > 0 ? opt.horizon : kHorizons.Train(Options(opt))),
      robot_(model_.get()) {
  robot_.SetBaseDrive(model_.get(), 2e4, 2e3);
  block_joint_ = JointId(model_.get(), "block");
  block_body_ = BodyId(model_.get(), "block");
  rod_geom_ = GeomId(model_.get(), "rod");
  targets_.resize(2 * num_options_);
  for (int j = 0; j < num_options_; ++j) TargetXY(num_options_, j, &targets_[2 * j]);
}

double PushBlockSearch::BlockToTarget(int j) const {
  const mjtNum* b = data_->xpos + 3 * block_body_;
  return std::hypot(targets_[2 * j] - b[0], targets_[2 * j + 1] - b[1]);
}

void PushBlockSearch::Features(float* out) const {
  const mjData* d = data_.get();
  const mjtNum* b = d->xpos + 3 * block_body_;
  const mjtNum* ee = d->geom_xpos + 3 * rod_geom_;
  out[0] = static_cast<float>(robot_.q(d, robot_.wrist_yaw_joint));
  out[1] = static_cast<float>(robot_.q(d, robot_.arm_joint));
  out[2] = static_cast<float>(b[0] - ee[0]);
  out[3] = static_cast<float>(b[1] - ee[1]);
  for (int j = 0; j < num_options_; ++j) {
    out[4 + 2 * j] = static_cast<float>(targets_[2 * j] - b[0]);
    out[5 + 2 * j] = static_cast<float>(targets_[2 * j + 1] - b[1]);
  }
}

void PushBlockSearch::ResetState(Rng& rng) {
  mjData* d = data_.get();
  const mjModel* m = model_.get();
  d->qpos[m->jnt_qposadr[robot_.base_x_joint]] = rng.Uniform(-0.01, 0.01);
  d->qpos[m->jnt_qposadr[robot_.base_y_joint]] = kBaseY;
  robot_.SetServo(d, robot_.lift_joint, robot_.lift_act, kLift);
  // Rod starts behind the block (y about 0.62-0.65).
  robot_.SetServo(d, robot_.arm_joint, robot_.arm_act, rng.Uniform(0.05, 0.08));
  robot_.SetServo(d, robot_.wrist_yaw_joint, robot_.wrist_yaw_act, rng.Uniform(-0.05, 0.05));
  robot_.SetServo(d, robot_.finger_l_joint, robot_.finger_l_act, 0.0);
  robot_.SetServo(d, robot_.finger_r_joint, robot_.finger_r_act, 0.0);
  robot_.CommandBase(d, 0.0, 0.0);
  mjtNum* q = d->qpos + m->jnt_qposadr[block_joint_];
  q[0] = kBlockX + rng.Uniform(-0.01, 0.01);
  q[1] = kBlockY + rng.Uniform(-0.01, 0.01);
  q[2] = kTableTop + kBlockHalf;
  q[3] = 1.0;
  q[4] = q[5] = q[6] = 0.0;
}

void PushBlockSearch::ApplyAction(const float* a) {
  const mjModel* m = model_.get();
  mjData* d = data_.get();
  robot_.CommandBase(d, kBaseSpeed * a[0], 0.0);
  robot_.AddToTarget(m, d, robot_.arm_act, a[1]);
  robot_.AddToTarget(m, d, robot_.wrist_yaw_act, a[2]);
}

void PushBlockSearch::UpdateTried() {
  for (int j = 0; j < num_options_; ++j) {
    if (BlockToTarget(j) < kReach) tried_[j] = 1;
  }
}

bool PushBlockSearch::SucceededFor(int context) const { return BlockToTarget(context) < kReach; }

bool PushBlockSearch::Failed() const {
  const double z = data_->xpos[3 * block_body_ + 2];
  return std::abs(z - (kTableTop + kBlockHalf)) > 0.2;
}

double PushBlockSearch::Potential(const float* x, int context) const {
  const float* spot = x + 4 + 2 * context;  // target minus block
  return -(std::hypot(spot[0], spot[1]) + 0.2 * std::hypot(x[2], x[3]));
}

double PushBlockSearch::Reward(const StepResult& r) const {
  return -0.1 + (r.success ? 20.0 : 0.0) - (r.failure ? 20.0 : 0.0);
}

// Classic quasi-static pushing: get behind the block on the line from the goal through the
// block (going around it if needed), then push along that line, steering back onto it.
void PushTeacher::Act(const TeacherObs& obs, float* a) const {
  const Eigen::VectorXf& x = obs.x;
  const int n = n_;
  int goal = 0;
  for (int j = 1; j < n; ++j) {
    if (x[4 + 2 * n + j] > x[4 + 2 * n + goal]) goal = j;
  }
  const double ex = -x[2], ey = -x[3];  // end effector relative to the block
  double ux = x[4 + 2 * goal], uy = x[5 + 2 * goal];
  const double dist = std::hypot(ux, uy) + 1e-9;
  ux /= dist;
  uy /= dist;
  const double px = -uy, py = ux;  // left of the push direction
  const double along = ex * ux + ey * uy, lat = ex * px + ey * py;
  const double side = lat >= 0 ? 1.0 : -1.0;

  double vx, vy;  // end-effector velocity, in units of 0.01 m per step
  if (along < -0.015 && std::abs(lat) < 0.03) {
    // Behind the block and on the line: push, steering the contact back onto the line.
    const double steer = -30.0 * lat;
    vx = 0.7 * ux + steer * px;
    vy = 0.7 * uy + steer * py;
    if (along < -0.05) {  // not touching yet: close in
      vx += 0.5 * ux;
      vy += 0.5 * uy;
    }
  } else if (along < -0.045) {
    // Behind but off the line: slide sideways onto it at a standoff of 0.06 m.
    const double gx = -0.06 * ux - ex, gy = -0.06 * uy - ey;
    vx = 60.0 * gx;
    vy = 60.0 * gy;
  } else if (std::abs(lat) < 0.055) {
    vx = side * px;  // beside or in front: step out sideways first
    vy = side * py;
  } else {
    vx = -ux;  // then go back past the block
    vy = -uy;
  }
  const double norm = std::hypot(vx, vy);
  if (norm > 1.0) {
    vx /= norm;
    vy /= norm;
  }
  a[0] = Clip1(vx);
  a[1] = Clip1(vy);
  a[2] = Clip1(-0.5 * x[0] / Stretch::kJointDelta);
}

}  // namespace critiq
