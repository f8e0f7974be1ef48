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

#include "eval/evaluation.h"
#include "policy/student.h"
#include "rl/retry_config.h"
#include "rl/retry_row.h"
#include "run/metrics.h"
#include "run/run_io.h"
#include "sac/sac.h"

namespace critiq {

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
