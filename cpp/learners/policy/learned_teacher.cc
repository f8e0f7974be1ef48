// Learned teachers.
#include "policy/learned_teacher.h"

#include <algorithm>
#include <stdexcept>
#include <vector>

#include "tasks.h"

namespace critiq {
namespace {

// The teacher-view network as a Policy (what LearnedTeacher computes, over a borrowed net).
class NetTeacherPolicy : public Policy {
 public:
  explicit NetTeacherPolicy(const StudentNet& net)
      : net_(net), ws_(net.net.MakeWorkspace()), x_(net.net.input_dim()), y_(net.net.output_dim()) {}
  void Act(const Env& env, Rng&, float* action) override {
    env.TeacherObservation(&obs_);
    NetAction(net_, obs_.x.data(), x_.data(), y_.data(), &ws_, action);
  }

 private:
  const StudentNet& net_;
  InferWorkspace ws_;
  Eigen::VectorXf x_, y_;
  TeacherObs obs_;
};

}  // namespace

LearnedTeacher::LearnedTeacher(StudentNet net) : net_(std::move(net)) {
  const auto& sizes = net_.net.sizes();
  width_ = *std::max_element(sizes.begin(), sizes.end());
}

void LearnedTeacher::Act(const TeacherObs& obs, float* action) const {
  thread_local InferWorkspace ws;
  thread_local std::vector<float> x, y;
  if (ws.a.size() < static_cast<size_t>(width_)) ws = net_.net.MakeWorkspace();
  x.resize(net_.net.input_dim());
  y.resize(net_.net.output_dim());
  NetAction(net_, obs.x.data(), x.data(), y.data(), &ws, action);
}

StudentNet LoadLearnedTeacher(const std::string& path, const std::string& task, const Env& env) {
  StudentNet net = LoadStudent(path);
  CheckLearnedTeacher(net, path, task, env);
  return net;
}

void CheckLearnedTeacher(const StudentNet& net, const std::string& path, const std::string& task, const Env& env) {
  auto refuse = [&](const std::string& why) {
    throw std::invalid_argument("teacher '" + path + "' " + why);
  };
  if (net.view != View::kTeacher) {
    refuse("is a student (trained on the student's view); a teacher is trained with retry_train --method sac --view teacher");
  }
  if (net.task != task) refuse("was trained on " + net.task + ", not " + task);
  if (net.num_options != env.num_options()) {
    refuse("was trained with " + std::to_string(net.num_options) + " options, not " +
           std::to_string(env.num_options()));
  }
  if (net.net.input_dim() != env.teacher_obs_dim() || NetActionDim(net) != env.action_dim()) {
    refuse("does not fit this task's teacher observation (" + std::to_string(env.teacher_obs_dim()) +
           ") and action (" + std::to_string(env.action_dim()) + ")");
  }
}

std::unique_ptr<Teacher> MakeRunTeacher(const std::string& policy_path, const std::string& task, const Env& env) {
  if (policy_path.empty()) return MakeTeacher(task, env.num_options());
  return std::make_unique<LearnedTeacher>(LoadLearnedTeacher(policy_path, task, env));
}

void CheckRunTeacherFile(const std::string& policy_path, const std::string& task, int options,
                         const std::string& models_dir) {
  if (policy_path.empty()) return;
  EnvOptions eo;
  eo.options = options;
  eo.models_dir = models_dir;
  LoadLearnedTeacher(policy_path, task, *MakeEnv(task, eo));
}

std::unique_ptr<Policy> MakeNetPolicy(const StudentNet& net) {
  if (net.view == View::kTeacher) return std::make_unique<NetTeacherPolicy>(net);
  return std::make_unique<StudentNetPolicy>(net);
}

}  // namespace critiq
