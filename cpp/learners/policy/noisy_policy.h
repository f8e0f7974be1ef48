// Observation noise for robustness tests (--perturb obs_noise=S): the wrapped teacher or student
// reads its own view, with Gaussian noise on the features, drawn from the episode's generator.
#pragma once

#include "perturbation.h"
#include "policy/policy.h"

namespace critiq {

class NoisyTeacherPolicy : public Policy {
 public:
  NoisyTeacherPolicy(const Teacher& teacher, double std) : teacher_(teacher), std_(std) {}
  void Act(const Env& env, Rng& rng, float* action) override {
    env.TeacherObservation(&obs_);
    AddObservationNoise(std_, env.teacher_obs_dim() - env.num_options(), rng, obs_.x.data());
    teacher_.Act(obs_, action);
  }

 private:
  const Teacher& teacher_;
  double std_;
  TeacherObs obs_;
};

class NoisyStudentPolicy : public Policy {
 public:
  NoisyStudentPolicy(StudentPolicy& student, double std) : student_(student), std_(std) {}
  void Reset() override { student_.Reset(); }
  void Act(const Env& env, Rng& rng, float* action) override {
    env.StudentObservation(&obs_);
    // The features: both views' (the student's flags, when it has them, stay clean).
    AddObservationNoise(std_, env.teacher_obs_dim() - env.num_options(), rng, obs_.x.data());
    student_.ActStudent(obs_, rng, action);
  }

 private:
  StudentPolicy& student_;
  double std_;
  StudentObs obs_;
};

}  // namespace critiq
