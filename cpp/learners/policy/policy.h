// What evaluation and rollouts call: a policy reads the one view it is allowed to see.
#pragma once

#include <utility>
#include <vector>

#include "env.h"
#include "rng.h"
#include "teacher.h"

namespace critiq {

class Policy {
 public:
  virtual ~Policy() = default;
  // At the start of every episode, before its first Act (a recurrent student forgets).
  virtual void Reset() {}
  virtual void Act(const Env& env, Rng& rng, float* action) = 0;
};

// The privileged teacher (reads the teacher observation).
class TeacherPolicy : public Policy {
 public:
  explicit TeacherPolicy(const Teacher& teacher) : teacher_(teacher) {}
  void Act(const Env& env, Rng&, float* action) override {
    env.TeacherObservation(&obs_);
    teacher_.Act(obs_, action);
  }

 private:
  const Teacher& teacher_;
  TeacherObs obs_;
};

// Any student: sees only the student observation.
class StudentPolicy : public Policy {
 public:
  void Act(const Env& env, Rng& rng, float* action) final {
    env.StudentObservation(&obs_);
    ActStudent(obs_, rng, action);
  }
  virtual void ActStudent(const StudentObs& obs, Rng& rng, float* action) = 0;

 private:
  StudentObs obs_;
};

// Uniform actions in [-1, 1].
class RandomPolicy : public StudentPolicy {
 public:
  explicit RandomPolicy(int action_dim) : n_(action_dim) {}
  void ActStudent(const StudentObs&, Rng& rng, float* a) override {
    for (int i = 0; i < n_; ++i) a[i] = static_cast<float>(rng.Uniform(-1.0, 1.0));
  }

 private:
  int n_;
};

class ZeroPolicy : public StudentPolicy {
 public:
  explicit ZeroPolicy(int action_dim) : n_(action_dim) {}
  void ActStudent(const StudentObs&, Rng&, float* a) override {
    for (int i = 0; i < n_; ++i) a[i] = 0.0f;
  }

 private:
  int n_;
};

// The realizable ceiling: the teacher told only what the student knows. It reads the student
// observation (features and tried flags) and hands the teacher, as the goal, the first option
// not yet tried in a fixed order (the last one once all are tried). Both views share their
// features (env.h), so the teacher sees exactly the student's state.
class SearcherPolicy : public StudentPolicy {
 public:
  SearcherPolicy(const Teacher& teacher, std::vector<int> order) : teacher_(teacher), order_(std::move(order)) {}
  void ActStudent(const StudentObs& obs, Rng&, float* action) override {
    const int n = static_cast<int>(order_.size());
    const int f = static_cast<int>(obs.x.size()) - n;
    int goal = order_.back();
    for (int o : order_) {
      if (obs.x[f + o] < 0.5f) {
        goal = o;
        break;
      }
    }
    teacher_obs_.x = obs.x;
    for (int i = 0; i < n; ++i) teacher_obs_.x[f + i] = i == goal ? 1.0f : 0.0f;
    teacher_.Act(teacher_obs_, action);
  }

 private:
  const Teacher& teacher_;
  std::vector<int> order_;
  TeacherObs teacher_obs_;
};

}  // namespace critiq
