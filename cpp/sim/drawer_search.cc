// Drawer Search: scene generation, task logic and the privileged teacher.
#include "drawer_search.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

namespace critiq {
namespace {

int Options(const EnvOptions& opt) {
  return CheckOptions("drawer", opt.options, DrawerSearch::kDefaultOptions,
                      DrawerSearch::kMinOptions, DrawerSearch::kMaxOptions);
}

double HandleZ(int i) { return DrawerSearch::kBottomZ + DrawerSearch::kPitchZ * i; }

// The cabinet shell (world, bit 1) and N drawers (bit 8: they touch only the robot).
std::string CabinetXml(int n) {
  const double y = DrawerSearch::kFrontY;
  const double top = HandleZ(n - 1) + 0.105;
  std::string s;
  char buf[4096];
  std::snprintf(buf, sizeof(buf),
                "<body name=\"cabinet\" pos=\"0 %.4f 0\">\n"
                "  <geom name=\"cab_left\" type=\"box\" size=\"0.015 0.21 %.4f\" pos=\"0.165 0.21 %.4f\" contype=\"1\" conaffinity=\"6\" rgba=\"0.55 0.4 0.25 1\"/>\n"
                "  <geom name=\"cab_right\" type=\"box\" size=\"0.015 0.21 %.4f\" pos=\"-0.165 0.21 %.4f\" contype=\"1\" conaffinity=\"6\" rgba=\"0.55 0.4 0.25 1\"/>\n"
                "  <geom name=\"cab_back\" type=\"box\" size=\"0.18 0.01 %.4f\" pos=\"0 0.43 %.4f\" contype=\"1\" conaffinity=\"6\" rgba=\"0.55 0.4 0.25 1\"/>\n"
                "  <geom name=\"cab_top\" type=\"box\" size=\"0.18 0.22 0.01\" pos=\"0 0.21 %.4f\" contype=\"1\" conaffinity=\"6\" rgba=\"0.55 0.4 0.25 1\"/>\n"
                "  <geom name=\"cab_plinth\" type=\"box\" size=\"0.15 0.21 %.4f\" pos=\"0 0.21 %.4f\" contype=\"1\" conaffinity=\"6\" rgba=\"0.45 0.32 0.2 1\"/>\n"
                "</body>\n",
                y, top / 2, top / 2, top / 2, top / 2, top / 2, top / 2, top + 0.01,
                (HandleZ(0) - 0.105) / 2, (HandleZ(0) - 0.105) / 2);
  s += buf;
  for (int i = 0; i < n; ++i) {
    std::snprintf(
        buf, sizeof(buf),
        "<body name=\"drawer%d\" pos=\"0 %.4f %.4f\">\n"
        "  <joint name=\"drawer%d\" type=\"slide\" axis=\"0 -1 0\" range=\"0 0.21\" damping=\"5\" frictionloss=\"5\"/>\n"
        "  <inertial pos=\"0 0.2 0\" mass=\"1.5\" diaginertia=\"0.02 0.01 0.02\"/>\n"
        "  <geom name=\"front%d\" type=\"box\" size=\"0.148 0.01 0.1\" pos=\"0 0.01 0\" contype=\"8\" conaffinity=\"2\" rgba=\"0.75 0.6 0.4 1\"/>\n"
        "  <geom name=\"handle%d\" type=\"capsule\" fromto=\"0 %.4f -0.04 0 %.4f 0.04\" size=\"0.008\" contype=\"8\" conaffinity=\"2\" rgba=\"0.7 0.7 0.75 1\"/>\n"
        "  <geom type=\"box\" size=\"0.006 0.025 0.005\" pos=\"0 -0.025 0.045\" contype=\"8\" conaffinity=\"2\" rgba=\"0.7 0.7 0.75 1\"/>\n"
        "  <geom type=\"box\" size=\"0.006 0.025 0.005\" pos=\"0 -0.025 -0.045\" contype=\"8\" conaffinity=\"2\" rgba=\"0.7 0.7 0.75 1\"/>\n"
        "  <geom type=\"box\" size=\"0.14 0.19 0.005\" pos=\"0 0.21 -0.09\" contype=\"0\" conaffinity=\"0\" rgba=\"0.65 0.5 0.35 1\"/>\n"
        "  <geom type=\"box\" size=\"0.005 0.19 0.06\" pos=\"0.135 0.21 -0.03\" contype=\"0\" conaffinity=\"0\" rgba=\"0.65 0.5 0.35 1\"/>\n"
        "  <geom type=\"box\" size=\"0.005 0.19 0.06\" pos=\"-0.135 0.21 -0.03\" contype=\"0\" conaffinity=\"0\" rgba=\"0.65 0.5 0.35 1\"/>\n"
        "  <site name=\"handle%d\" pos=\"0 %.4f 0\" size=\"0.004\"/>\n"
        "</body>\n",
        i, y, HandleZ(i), i, i, i, -DrawerSearch::kHandleOut, -DrawerSearch::kHandleOut, i,
        -DrawerSearch::kHandleOut);
    s += buf;
  }
  return s;
}

UniqueMjModel BuildModel(const EnvOptions& opt) {
  const std::string dir = opt.models_dir.empty() ? DefaultModelsDir() : opt.models_dir;
  return LoadModel(dir, "drawer_search.xml",
                   {{"OPTIONS", CabinetXml(Options(opt))}, {"END_EFFECTOR", ""}});
}

}  // namespace

DrawerSearch::DrawerSearch(const EnvOptions& opt)
    : MujocoEnv(BuildModel(opt), Options(opt), /*frame_skip=*/20, opt.horizon > 0 ? opt.horizon : kHorizons.Train(Options(opt))),
      robot_(model_.get()) {
  // The base never moves here: stiff damping holds it against the drawers' pull.
  robot_.SetBaseDrive(model_.get(), 2e4, 2e3);
  for (int i = 0; i < num_options_; ++i) {
    const std::string name = "drawer" + std::to_string(i);
    drawer_joint_.push_back(JointId(model_.get(), name.c_str()));
    handle_site_.push_back(SiteId(model_.get(), ("handle" + std::to_string(i)).c_str()));
  }
}

double DrawerSearch::opening(int i) const {
  return data_->qpos[model_->jnt_qposadr[drawer_joint_[i]]];
}

void DrawerSearch::Features(float* out) const {
  const mjData* d = data_.get();
  out[0] = static_cast<float>(robot_.q(d, robot_.lift_joint));
  out[1] = static_cast<float>(robot_.q(d, robot_.wrist_yaw_joint));
  out[2] = static_cast<float>(robot_.q(d, robot_.finger_l_joint));
  out[3] = static_cast<float>(robot_.q(d, robot_.arm_joint));
  const mjtNum* grip = d->site_xpos + 3 * robot_.grip_site;
  for (int i = 0; i < num_options_; ++i) {
    const mjtNum* h = d->site_xpos + 3 * handle_site_[i];
    float* o = out + 4 + 4 * i;
    for (int k = 0; k < 3; ++k) o[k] = static_cast<float>(h[k] - grip[k]);
    o[3] = static_cast<float>(opening(i));
  }
}

void DrawerSearch::ResetState(Rng& rng) {
  mjData* d = data_.get();
  robot_.SetServo(d, robot_.lift_joint, robot_.lift_act, 0.4 + rng.Uniform(-0.05, 0.05));
  robot_.SetServo(d, robot_.arm_joint, robot_.arm_act, rng.Uniform(0.0, 0.05));
  robot_.SetServo(d, robot_.wrist_yaw_joint, robot_.wrist_yaw_act, rng.Uniform(-0.05, 0.05));
  const double g = rng.Uniform(0.02, 0.04);
  robot_.SetServo(d, robot_.finger_l_joint, robot_.finger_l_act, g);
  robot_.SetServo(d, robot_.finger_r_joint, robot_.finger_r_act, g);
  robot_.CommandBase(d, 0.0, 0.0);
}

void DrawerSearch::ApplyAction(const float* a) {
  const mjModel* m = model_.get();
  mjData* d = data_.get();
  robot_.AddToTarget(m, d, robot_.lift_act, a[0]);
  robot_.AddToTarget(m, d, robot_.arm_act, a[1]);
  robot_.AddToTarget(m, d, robot_.wrist_yaw_act, a[2]);
  robot_.AddToTarget(m, d, robot_.finger_l_act, a[3]);
  robot_.AddToTarget(m, d, robot_.finger_r_act, a[3]);
}

void DrawerSearch::UpdateTried() {
  for (int i = 0; i < num_options_; ++i) {
    if (opening(i) > kOpened) tried_[i] = 1;
  }
}

bool DrawerSearch::SucceededFor(int context) const {
  if (opening(context) <= kOpened) return false;
  for (int i = 0; i < num_options_; ++i) {
    if (i != context && opening(i) > kClosed) return false;
  }
  return true;
}

bool DrawerSearch::Failed() const {
  const mjData* d = data_.get();
  return std::abs(robot_.base_roll(d)) > 0.05 || std::abs(robot_.base_yaw(d)) > M_PI / 8;
}

double DrawerSearch::Reward(const StepResult& r) const {
  return -0.1 + (r.success ? 10.0 : 0.0) - (r.failure ? 10.0 : 0.0);
}

// The teacher closes any wrong drawer that is open, then opens the goal drawer: retract in front
// of every handle before changing height, align height, open the fingers, advance until the bar
// sits in the pocket, close, pull.
void DrawerTeacher::Act(const TeacherObs& obs, float* a) const {
  const Eigen::VectorXf& x = obs.x;
  const int n = n_;
  const double yaw = x[1], grip = x[2];
  auto rel = [&](int i, int k) { return static_cast<double>(x[4 + 4 * i + k]); };
  auto open = [&](int i) { return static_cast<double>(x[7 + 4 * i]); };
  int goal = 0;
  for (int i = 1; i < n; ++i) {
    if (x[4 + 4 * n + i] > x[4 + 4 * n + goal]) goal = i;
  }
  a[0] = a[1] = a[3] = 0.0f;
  a[2] = Clip1(-yaw / Stretch::kJointDelta);

  int wrong = -1;
  for (int i = 0; i < n; ++i) {
    if (i != goal && open(i) > 0.008 && (wrong < 0 || open(i) > open(wrong))) wrong = i;
  }
  const int target = wrong >= 0 ? wrong : goal;
  // A handle bar between the fingers (the pocket spans about +-0.03 in x and z).
  auto in_pocket = [&](int i) {
    return std::abs(rel(i, 2)) < 0.03 && std::abs(rel(i, 0)) < 0.03 && rel(i, 1) > -0.03 &&
           rel(i, 1) < 0.04;
  };
  for (int i = 0; i < n; ++i) {
    if (i != target && in_pocket(i)) {  // holding the wrong handle: let go, back off
      if (grip < 0.035) {
        a[3] = 1.0f;
      } else {
        a[1] = -1.0f;
      }
      return;
    }
  }
  double ymin = 1e9;
  for (int i = 0; i < n; ++i) ymin = std::min(ymin, rel(i, 1));
  const double rx = rel(target, 0), ry = rel(target, 1), rz = rel(target, 2);
  const bool pocketed = in_pocket(target);

  if (std::abs(rz) > 0.012 && !pocketed) {
    // Change height only with the fingers clear in front of every handle.
    if (ymin < 0.055) {
      a[1] = -1.0f;
    } else {
      a[0] = Clip1(0.7 * rz / Stretch::kJointDelta);
    }
    if (wrong < 0) a[3] = 1.0f;
    return;
  }
  a[0] = Clip1(0.7 * rz / Stretch::kJointDelta);
  if (wrong >= 0) {
    // Close it: advance; the palm (or the closed fingers) push the bar.
    if (std::abs(rx) < 0.02) a[1] = 1.0f;
    return;
  }
  const bool captured = pocketed && grip < 0.012 && std::abs(ry) < 0.02;
  if (captured) {
    a[1] = -1.0f;
    a[3] = -1.0f;
    return;
  }
  if (std::abs(ry) > 0.005) {
    if (grip < 0.035) {
      a[3] = 1.0f;
      if (ry < 0.06) return;  // open the fingers before the bar gets near them
    }
    if (std::abs(rx) > 0.015 && ry < 0.06) return;  // wait for the wrist to line up
    a[1] = Clip1(0.6 * ry / Stretch::kJointDelta);
    return;
  }
  a[3] = -1.0f;  // bar at the pocket centre: close
}

}  // namespace critiq
