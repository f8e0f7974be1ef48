// ReTRy (the paper's Algorithm 2, Resetting to Teacher Recovery) and plain SAC, one function that
// reads top to bottom: a reset bank D_teacher from successful teacher episodes; per round, SAC
// episodes that start from bank states (a share from the task's own initial states) while their
// visited states fill D_student; the teacher rolled out from sampled student states, its
// successful rollouts joining the bank; validation; a checkpoint. Method "sac" is the same loop
// with every episode starting from the task's initial states and no teacher.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "evaluation.h"
#include "metrics.h"
#include "retry_config.h"
#include "run_io.h"
#include "sac.h"
#include "student.h"

namespace critiq {

// One row of metrics.csv (one per round). Stored raw in checkpoints: add fields at the end only
// (and raise the checkpoint version).
struct RetryRow {
  int round = 0;
  double wall_time_s = 0.0;
  int64_t env_steps = 0;           // student env steps so far
  int64_t teacher_env_steps = 0;   // teacher env steps so far (bank building)
  int64_t updates = 0;             // gradient steps applied so far
  double loss_critic = 0.0, loss_actor = 0.0, loss_alpha = 0.0;  // means over the round
  double alpha = 0.0;              // entropy temperature at the round's end
  double entropy = 0.0;            // mean -log pi over the round's updates
  double q_mean = 0.0;             // mean Q over the round's updates
  int train_episodes = 0;          // student episodes finished this round
  double train_return = 0.0, train_success = 0.0;  // their mean return and success
  double train_bank_starts = 0.0;  // share of them that started from a bank state
  double train_success_initial = 0.0;   // success of those from the task's initial states
  double train_success_recovery = 0.0;  // of those from bank states with an option already tried
  int64_t bank_size = 0, student_states = 0;
  double bank_recovery_share = 0.0;     // bank states with at least one option tried
  int teacher_rollouts = 0;        // this round's
  double teacher_success = 0.0;    // share of them that succeeded
  double val_success = 0.0, val_return = 0.0;
  int val_exploration_level = 0;
  int64_t skipped_updates = 0;        // so far: updates with a non-finite loss or gradient
  int64_t nonfinite_transitions = 0;  // so far: steps with a non-finite value, not stored
  double time_train_s = 0.0;       // student phase wall time (collection and updates overlap)
  double time_update_s = 0.0;      // of which the updates
  double time_teacher_s = 0.0, time_eval_s = 0.0;
};

// metrics.csv's columns.
const std::vector<Column<RetryRow>>& RetryColumns();

struct RetryResult {
  RetryConfig config;   // the settings the run used (the checkpoint's on resume)
  StudentNet student;   // the best round's actor on validation (PolicyHead::kTanhGaussian)
  int best_round = 0;
  std::vector<RetryRow> rows;
  EvalResult test;      // the best actor on the test episodes
  int64_t env_steps = 0, teacher_env_steps = 0, updates = 0;
  double train_time_s = 0.0;  // student phases only (for steps per second)
  bool stopped = false;       // returned early at a checkpoint (a stop request or the
                              // stop_after_checkpoints hook): no test, no final files
  int stop_signal = 0;        // the signal that asked for the stop (stop_signal.h), if one did
};

// Runs the method. With a non-empty out_dir it writes config.json, a metrics.csv row per round,
// checkpoint.bin as RunOptions say, then final.json and policy.bin (the caller checks for
// overwrites). With RunOptions::resume, `c` is ignored: the checkpoint's config is used. Throws std::runtime_error on a truncated or foreign checkpoint.
RetryResult TrainRetry(const RetryConfig& c, const std::string& out_dir, const RunOptions& run);

// The config stored in out_dir/checkpoint.bin (validates the file).
RetryConfig ReadCheckpointConfig(const std::string& out_dir);

}  // namespace critiq
