// A learned teacher: a network trained on the teacher's view (retry_train --method sac --view
// teacher) acting as a task's Teacher, and the one place a run picks its teacher.
#pragma once

#include <memory>
#include <string>

#include "env.h"
#include "policy/policy.h"
#include "policy/student.h"
#include "teacher.h"

namespace critiq {

class LearnedTeacher : public Teacher {
 public:
  explicit LearnedTeacher(StudentNet net);
  // Thread-safe (the scratch is per thread), as rollouts on worker threads need.
  void Act(const TeacherObs& obs, float* action) const override;
  const StudentNet& net() const { return net_; }

 private:
  StudentNet net_;
  int width_;  // the widest layer: the size of a workspace that fits
};

// The run's teacher: the task's scripted controller when `policy_path` is empty, else the learned
// teacher in that policy.bin. A file trained on the student's view, for another task or for
// another option count (or whose shapes do not fit `env`) is refused, naming the file and why.
std::unique_ptr<Teacher> MakeRunTeacher(const std::string& policy_path, const std::string& task, const Env& env);

// Refuses, before a run makes its folder, a teacher file MakeRunTeacher would refuse (an empty
// path passes): the task built with `options` (and `models_dir`) to check its shapes.
void CheckRunTeacherFile(const std::string& policy_path, const std::string& task, int options,
                         const std::string& models_dir);

// Reads a learned teacher's policy.bin and checks it as MakeRunTeacher does.
StudentNet LoadLearnedTeacher(const std::string& path, const std::string& task, const Env& env);
// Those checks on a network already read from `path` (throws std::invalid_argument naming it).
void CheckLearnedTeacher(const StudentNet& net, const std::string& path, const std::string& task, const Env& env);

// A trained network as a policy on the view it was trained on; `net` must outlive it.
std::unique_ptr<Policy> MakeNetPolicy(const StudentNet& net);
std::unique_ptr<Policy> MakeNetPolicy(StudentNet&& net) = delete;  // it would outlive a temporary

}  // namespace critiq
