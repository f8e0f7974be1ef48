// ReTRy's checkpoint: everything a round boundary, or a chunk boundary inside a round, needs to
// continue bit for bit (RunState), in a framed file (binary_io.h) whose payload starts with the
// run's config.json.
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "lanes/collector.h"
#include "lanes/state_bank.h"
#include "policy/student.h"
#include "rl/retry_config.h"
#include "rl/retry_row.h"
#include "run/run_io.h"
#include "sac/replay_buffer.h"
#include "sac/sac.h"
#include "sac/sequence_replay.h"

namespace critiq {

// Sums of one round's update statistics and finished episodes.
struct RoundSums {
  double critic = 0.0, actor = 0.0, alpha_loss = 0.0, entropy = 0.0, q = 0.0;
  int64_t n_stats = 0;
  int64_t bank_starts = 0, successes = 0;
  int64_t initial_starts = 0, initial_successes = 0, recovery_starts = 0, recovery_successes = 0;
  double ret = 0.0;
  double update_s = 0.0;
};

// The round in progress: its row and sums so far, the student steps left of it and the updates
// owed for the last chunk. Checkpointed when a signal stops the run inside a round.
struct RoundProgress {
  bool active = false;
  RetryRow row;
  RoundSums sums;
  int64_t remaining = 0, pending = 0;
  int64_t skipped_before = 0;  // the agent's skipped updates when the round began
};

struct RunState {
  int rounds_done = 0;
  int64_t env_steps = 0, teacher_env_steps = 0, nonfinite_transitions = 0;
  double elapsed_s = 0.0;     // wall time of earlier processes of this run
  double train_time_s = 0.0;  // student phases so far
  bool norm_fitted = false;
  Normalizer norm;
  std::unique_ptr<SacAgent> agent;
  ReplayBuffer buffer;
  SequenceReplay seqs;  // a recurrent actor's windows (memory gru), else empty
  Rng update_rng, bank_rng;
  std::vector<Lane> lanes;
  StateBank bank, student;  // D_teacher, D_student
  double best_success = -1.0, best_return = -std::numeric_limits<double>::infinity();
  int best_round = 0;
  std::vector<float> best_params;
  std::vector<RetryRow> rows;
  RoundProgress round;
};

// A new run's state for config `c` (resolved) on a task of these widths: the agent and buffer, the
// generators, the empty banks, the lanes with their environments (made from `eo`). A resumed
// run loads its checkpoint over it (LoadState).
RunState NewRunState(const RetryConfig& c, const EnvOptions& eo, int obs_dim, int act_dim, int num_options);

// checkpoint.bin: a framed file (binary_io.h) of this magic and version holding the payload.
// Versions: 2 n-step rings, bank_replace; 3 the round in progress; 4 the lanes' random bursts;
// 5 the lanes' hindsight episodes; 6 a recurrent actor's window store, lane states and histories
// and the banks' histories.
inline constexpr Magic kRetryCheckpointMagic = {'C', 'R', 'Q', 'C', 'K', 'P', 'T', '\1'};
inline constexpr uint32_t kRetryCheckpointVersion = 6;
std::string CheckpointPayload(const RetryConfig& c, const RunState& s, double elapsed_s);
// Reads and checks the whole file; returns its payload (missing, foreign, truncated, corrupt
// and other-version files are refused by name).
std::string ReadCheckpointPayload(const std::string& path);
// The config at the payload's start (migrated from older versions).
RetryConfig ConfigFromPayload(const std::string& payload, const std::string& source);
// Fills a RunState built for the payload's config.
void LoadState(const std::string& payload, const std::string& source, RunState* s);

}  // namespace critiq
