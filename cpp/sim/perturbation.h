// Changed dynamics and noisy observations for robustness tests (a stand-in for the paper's
// real-robot test): `evaluate --perturb drawer_friction=2,obs_noise=0.01`.
#pragma once

#include <mujoco/mujoco.h>

#include <string>
#include <utility>
#include <vector>

#include "rng.h"

namespace critiq {

// Every key of --perturb. Factors multiply the model's own values (1 = unchanged).
struct Perturbation {
  double drawer_friction = 1.0;  // factor on the frictionloss of every drawer joint (drawer)
  double drawer_damping = 1.0;   // factor on the damping of every drawer joint (drawer)
  double block_mass = 1.0;       // factor on the block's mass and inertia (push)
  // Factor on the block's and the table's sliding friction (push): MuJoCo uses the larger of
  // the two geoms' coefficients in a contact, so both are scaled.
  double block_friction = 1.0;
  // Factor on the stiffness kp of the lift, arm, wrist and finger servos (gainprm[0] and
  // biasprm[1] together; the lift's gravity bias stays) (drawer, push).
  double actuator_gain = 1.0;
  // Standard deviation (absolute units) of Gaussian noise added to the observation features a
  // policy sees, teacher or student; the trailing option flags stay exact (every task).
  double obs_noise = 0.0;
  // Uniform random actions (a whole number of steps) before the policy acts: each episode
  // starts where they leave it, not at the task's own start (every task; a learned teacher must
  // recover from anywhere). The same as evaluate --random-start-steps.
  double random_starts = 0.0;

  // The keys whose values differ from the defaults, in the order of PerturbationKeys().
  std::vector<std::pair<std::string, double>> Changed() const;
  // True when a model parameter changes (Apply has something to do).
  bool ChangesModel() const;
  // Edits a task's model in place. Throws naming a body, joint or actuator it cannot find.
  void Apply(mjModel* m) const;
};

// All keys, in a fixed order.
const std::vector<std::string>& PerturbationKeys();
// The keys that apply to `task` (an explicit list per task).
std::vector<std::string> PerturbationKeys(const std::string& task);

// Parses "KEY=VALUE,KEY=VALUE" for `task`. Throws std::runtime_error with one line on an
// unknown key, a key that does not apply to the task, a repeated key, or a value that is not a
// finite number >= 0 (block_mass > 0; random_starts a whole number up to 100000).
Perturbation ParsePerturbation(const std::string& spec, const std::string& task);

// Adds N(0, std^2) noise to x[0 .. num_features) (an observation's features, not its flags).
void AddObservationNoise(double std, int num_features, Rng& rng, float* x);

}  // namespace critiq
