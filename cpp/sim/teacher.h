// A privileged scripted controller: reads the teacher observation (it knows the context) and acts
// closed-loop from any state, recovering from wrong choices. Stateless, so it can be queried at
// any student state (DAgger, CritiQ, ReTRy).
#pragma once

#include "env.h"

namespace critiq {

class Teacher {
 public:
  virtual ~Teacher() = default;
  // Writes action_dim values in [-1, 1].
  virtual void Act(const TeacherObs& obs, float* action) const = 0;
};

inline float Clip1(double v) { return static_cast<float>(v < -1.0 ? -1.0 : (v > 1.0 ? 1.0 : v)); }

}  // namespace critiq
