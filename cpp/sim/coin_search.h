// Coin Search: the paper's Figure 1 as a tiny non-MuJoCo task. A coin is in one of N boxes spread
// on a unit half-circle around the start (left / up / right for N = 3); the student sees only its
// position and which boxes it has opened. Fast enough for learning tests.
//
// Action (2): [0] x velocity, [1] y velocity (0.1 per step per unit action).
// Features f (2): [0] x  [1] y.
// Teacher observation (2 + N): f, then [2+i] goal one-hot.
// Student observation (2 + N): f, then [2+i] opened_i = 1 once within 0.15 of box i.
// Success: the goal box opened. Reward: -0.1 per step, +10 success. Horizon 60.
#pragma once

#include <vector>

#include "env.h"
#include "teacher.h"

namespace critiq {

class CoinSearch : public Env {
 public:
  static constexpr int kDefaultOptions = 3, kMinOptions = 2, kMaxOptions = 6;
  static constexpr HorizonRule kHorizons{60, 60, 0, kDefaultOptions};  // steps (docs/tasks.md)
  static constexpr double kStep = 0.1;   // distance per step per unit action
  static constexpr double kOpen = 0.15;  // a box opens within this distance

  explicit CoinSearch(const EnvOptions& opt);
  const char* name() const override { return "coin"; }
  int action_dim() const override { return 2; }
  int eval_horizon() const override { return kHorizons.Eval(num_options_); }
  void ZeroVelocities() override {}

  static void BoxXY(int n, int i, double* xy);

 protected:
  int feature_dim() const override { return 2; }
  void Features(float* out) const override;
  void ResetSim(Rng& rng) override;
  void ApplyAction(const float* a) override;
  bool Simulate(bool* collision) override;
  void SaveSim(std::vector<double>* out) const override;
  bool RestoreSim(const std::vector<double>& in) override;
  void UpdateTried() override;
  bool SucceededFor(int context) const override;
  bool Failed() const override { return false; }
  double Reward(const StepResult& r) const override;

 private:
  double Distance(int i) const;
  double x_ = 0.0, y_ = 0.0, vx_ = 0.0, vy_ = 0.0;
};

class CoinTeacher : public Teacher {
 public:
  explicit CoinTeacher(int num_options) : n_(num_options) {}
  void Act(const TeacherObs& obs, float* action) const override;

 private:
  int n_;
};

}  // namespace critiq
