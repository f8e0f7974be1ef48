// The imitation learners: BC, DAgger and CritiQ (the paper's Algorithm 1 and its appendix
// variant), one function that reads top to bottom: demonstrations, BC, then per iteration
// rollout, discriminator, critical-state queries, training, validation.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "evaluation.h"
#include "student.h"

namespace critiq {

struct ImitationConfig {
  std::string task = "drawer";      // drawer, push, nav, coin
  std::string method = "critiq";    // bc, dagger, critiq
  uint64_t seed = 0;                // training seed (demonstrations, rollouts, initialisation)
  int options = 0;                  // number of options; 0 = the task's default
  std::string models_dir;           // empty = the default models directory
  // Data.
  int demos = 30;                   // teacher demonstrations for BC (the start of every method)
  int iterations = 10;              // DAgger / CritiQ iterations after BC
  int rollouts = 20;                // student episodes per iteration
  int horizon = 0;                  // steps per demonstration and rollout; 0 = the task's
                                    // evaluation horizon, so training sees the test's budget
  double beta = 0.0;                // DAgger: chance of executing the teacher's action per step
  // CritiQ.
  float kappa = 0.3f;               // a state is critical when G(s, pi(s)) < kappa
  float lambda = 0.1f;              // weight of -E_student[G(s, pi(s))] in the student's loss
  std::string query = "rollout";    // "state": label critical states (Algorithm 1);
                                    // "rollout": the teacher's whole rollout from one (appendix)
  float support_radius = 0.5f;      // "rollout": next state leaves the data when its nearest
                                    // dataset state is farther than this (normalised units)
  // Student network and training.
  std::vector<int> hidden = {256, 256, 256};  // the authors' BC network: 3 x 256 ReLU, tanh out
  std::string activation = "relu";
  float lr = 1e-3f;                 // Adam
  int batch = 256;
  int bc_steps = 3000;              // gradient steps of the initial BC fit
  int train_steps = 1000;           // gradient steps after each iteration's aggregation
  bool retrain = false;             // re-initialise the student each iteration (else continue)
  // Discriminator G(s, a) = P(the pair came from the teacher).
  std::vector<int> disc_hidden = {64, 64};
  float disc_lr = 1e-3f;
  int disc_steps = 500;             // gradient steps per iteration
  // Evaluation.
  int val_episodes = 30;            // validation episodes per iteration (picks the best iterate)
  int eval_episodes = 100;          // final test episodes
  uint64_t eval_seed = 12345;       // test episodes' seed: the same for every run and method
  bool progress = true;             // progress lines on stderr
};

nlohmann::json ToJson(const ImitationConfig& c);
// Throws std::invalid_argument naming the bad field.
void Validate(const ImitationConfig& c);

// One row of metrics.csv (iteration 0 is BC).
struct ImitationRow {
  int iteration = 0;
  double wall_time_s = 0.0;
  int64_t env_steps = 0;
  int64_t teacher_queries = 0;      // teacher labels so far, demonstrations included
  int64_t dataset_size = 0;
  int critical_states = 0;          // this iteration's
  double train_success = 0.0;       // this iteration's student rollouts
  double loss_imitation = 0.0;      // MSE on the aggregated data after training (the floor)
  double loss_discriminator = 0.0;  // G's binary cross-entropy
  double disc_teacher_mean = 0.0;   // mean G on teacher pairs
  double disc_student_mean = 0.0;   // mean G on student pairs
  double val_success = 0.0;
  int val_exploration_level = 0;
  double time_rollout_s = 0.0, time_query_s = 0.0, time_train_s = 0.0, time_eval_s = 0.0;
};

struct ImitationResult {
  StudentNet student;               // the best iterate on validation
  int best_iteration = 0;
  std::vector<ImitationRow> rows;
  EvalResult test;                  // the best iterate on the test episodes
  int64_t teacher_queries = 0;
  int64_t dataset_size = 0;
};

// Runs the method. With a non-empty out_dir it writes config.json first, a metrics.csv row per
// iteration as it goes, then final.json and policy.bin (the caller checks for overwrites).
ImitationResult TrainImitation(const ImitationConfig& c, const std::string& out_dir);

}  // namespace critiq
