// Navigation Search: scene generation, task logic and the privileged teacher.
#include "navigation_search.h"

#include <cmath>
#include <cstdio>
#include <string>

namespace critiq {
namespace {

int Options(const EnvOptions& opt) {
  return CheckOptions("nav", opt.options, NavigationSearch::kDefaultOptions,
                      NavigationSearch::kMinOptions, NavigationSearch::kMaxOptions);
}

constexpr double kRooms[6][2] = {{-3.75, 3.75}, {3.25, -3.25}, {2.75, 2.75},
                                 {-2.75, -3.25}, {0.5, 4.0},   {0.5, -4.0}};

std::string RoomsXml(int n) {
  std::string s;
  char buf[256];
  for (int i = 0; i < n; ++i) {
    std::snprintf(buf, sizeof(buf),
                  "<geom name=\"room%d\" type=\"cylinder\" size=\"%.2f 0.002\" pos=\"%.3f %.3f "
                  "0.002\" contype=\"0\" conaffinity=\"0\" rgba=\"0.3 0.6 0.9 0.5\"/>\n",
                  i, NavigationSearch::kReach, kRooms[i][0], kRooms[i][1]);
    s += buf;
  }
  return s;
}

UniqueMjModel BuildModel(const EnvOptions& opt) {
  const std::string dir = opt.models_dir.empty() ? DefaultModelsDir() : opt.models_dir;
  return LoadModel(dir, "navigation_search.xml",
                   {{"OPTIONS", RoomsXml(Options(opt))}, {"END_EFFECTOR", ""}});
}

double WrapAngle(double a) { return std::remainder(a, 2.0 * M_PI); }

}  // namespace

void NavigationSearch::RoomXY(int i, double* xy) {
  xy[0] = kRooms[i][0];
  xy[1] = kRooms[i][1];
}

NavigationSearch::NavigationSearch(const EnvOptions& opt)
    : MujocoEnv(BuildModel(opt), Options(opt), /*frame_skip=*/40, opt.horizon > 0 ? opt.horizon : kHorizons.Train(Options(opt))),
      robot_(model_.get()) {
  robot_.SetBaseDrive(model_.get(), 1000.0, 200.0);
}

double NavigationSearch::DistanceToRoom(int i) const {
  const mjtNum* b = data_->xpos + 3 * robot_.base_body;
  return std::hypot(kRooms[i][0] - b[0], kRooms[i][1] - b[1]);
}

void NavigationSearch::Features(float* out) const {
  const mjtNum* b = data_->xpos + 3 * robot_.base_body;
  const double yaw = robot_.base_yaw(data_.get());
  out[0] = static_cast<float>(std::cos(yaw));
  out[1] = static_cast<float>(std::sin(yaw));
  for (int i = 0; i < num_options_; ++i) {
    out[2 + 2 * i] = static_cast<float>(kRooms[i][0] - b[0]);
    out[3 + 2 * i] = static_cast<float>(kRooms[i][1] - b[1]);
  }
}

void NavigationSearch::ResetState(Rng& rng) {
  mjData* d = data_.get();
  const mjModel* m = model_.get();
  // The authors' start: (-4, 0) facing 180 degrees, with a little noise.
  d->qpos[m->jnt_qposadr[robot_.base_x_joint]] = -4.0 + rng.Uniform(-0.1, 0.1);
  d->qpos[m->jnt_qposadr[robot_.base_y_joint]] = rng.Uniform(-0.1, 0.1);
  d->qpos[m->jnt_qposadr[robot_.base_yaw_joint]] = M_PI + rng.Uniform(-0.1, 0.1);
  robot_.SetServo(d, robot_.lift_joint, robot_.lift_act, 0.2);
  robot_.SetServo(d, robot_.arm_joint, robot_.arm_act, 0.0);
  robot_.SetServo(d, robot_.wrist_yaw_joint, robot_.wrist_yaw_act, 0.0);
  robot_.SetServo(d, robot_.finger_l_joint, robot_.finger_l_act, 0.0);
  robot_.SetServo(d, robot_.finger_r_joint, robot_.finger_r_act, 0.0);
  v_ = w_ = 0.0;
  robot_.CommandBase(d, 0.0, 0.0);
}

void NavigationSearch::ApplyAction(const float* a) {
  v_ = kSpeed * a[0];
  w_ = kTurnRate * a[1];
  small_action_ = std::hypot(a[0], a[1]) < 0.25;
}

void NavigationSearch::BeforeSubstep() { robot_.CommandBase(data_.get(), v_, w_); }

void NavigationSearch::UpdateTried() {
  for (int i = 0; i < num_options_; ++i) {
    if (DistanceToRoom(i) < kReach) tried_[i] = 1;
  }
}

double NavigationSearch::Potential(const float* x, int context) const {
  return -std::hypot(x[2 + 2 * context], x[3 + 2 * context]);
}

bool NavigationSearch::SucceededFor(int context) const { return DistanceToRoom(context) < kReach; }

bool NavigationSearch::Failed() const {
  const mjData* d = data_.get();
  return std::abs(robot_.base_roll(d)) > 0.5 || std::abs(robot_.base_pitch(d)) > 0.5;
}

double NavigationSearch::Reward(const StepResult& r) const {
  return -0.1 - (r.collision ? 1.0 : 0.0) - (small_action_ ? 0.1 : 0.0) +
         (r.success ? 10.0 : 0.0) - (r.failure ? 50.0 : 0.0);
}

// Turn toward the goal room's centre and drive; slow down only while the heading is far off.
void NavTeacher::Act(const TeacherObs& obs, float* a) const {
  const Eigen::VectorXf& x = obs.x;
  const int n = n_;
  int goal = 0;
  for (int i = 1; i < n; ++i) {
    if (x[2 + 2 * n + i] > x[2 + 2 * n + goal]) goal = i;
  }
  const double yaw = std::atan2(x[1], x[0]);
  const double dx = x[2 + 2 * goal], dy = x[3 + 2 * goal];
  const double err = WrapAngle(std::atan2(dy, dx) - yaw);
  a[1] = Clip1(2.0 * err);
  a[0] = std::abs(err) < 0.6 ? Clip1(std::cos(err)) : 0.0f;
}

}  // namespace critiq
