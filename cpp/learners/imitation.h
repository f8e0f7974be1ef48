// The imitation learners: BC, DAgger and CritiQ (the paper's Algorithm 1 and its appendix
// variant), one function that reads top to bottom: demonstrations, BC, then per iteration
// rollout, discriminator, critical-state queries, training, validation.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "evaluation.h"
#include "imitation_config.h"
#include "metrics.h"
#include "run_io.h"
#include "student.h"

namespace critiq {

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

// metrics.csv's columns.
const std::vector<Column<ImitationRow>>& ImitationColumns();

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
// RunOptions: progress only (the loop is single-threaded, never checkpointed).
ImitationResult TrainImitation(const ImitationConfig& c, const std::string& out_dir, const RunOptions& run = {});

}  // namespace critiq
