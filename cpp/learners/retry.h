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
#include "sac.h"
#include "student.h"

namespace critiq {

struct RetryConfig {
  std::string task = "drawer";     // drawer, push, nav, coin, pendulum
  std::string method = "retry";    // "sac": the task's initial states only; "retry": bank resets
  uint64_t seed = 0;               // training seed (networks, episodes, banks)
  int options = 0;                 // number of options; 0 = the task's default
  int horizon = 0;                 // training episode horizon; 0 = the task's training horizon
  std::string models_dir;          // empty = the default models directory
  // Budget and schedule.
  int64_t steps = 300000;          // student env steps (the RL budget; teacher steps not included)
  int rounds = 15;                 // rounds = evaluation periods: each ends with validation, a
                                   // metrics row, the teacher phase and possibly a checkpoint
  int lanes = 2;                   // environments stepping the student side by side (the results
                                   // depend on lanes, never on threads)
  int chunk = 50;                  // steps per lane between update phases
  int64_t warmup = 5000;           // first env steps act uniformly at random; no updates before
  double updates_per_step = 1.0;   // gradient steps per env step after warm-up
  int batch = 128;                 // minibatch size
  int n_step = 5;                  // n-step returns: each stored transition sums n rewards and
                                   // bootstraps with gamma^n (fewer at an episode's end); 1 is
                                   // plain SAC (what SB3 does, and the Pendulum yardstick)
  int64_t buffer = 1000000;        // replay capacity (transitions)
  bool normalize = true;           // fit the observation normaliser on the warm-up data, then fix it
  float norm_min_std = 0.05f;      // floor on each fitted std: warm-up data can barely move a
                                   // feature (a drawer's opening) that later spans 0.2
  SacConfig sac;                   // networks and update settings
  // ReTRy.
  int teacher_episodes = 200;      // initial bank: teacher episodes from the task's initial states
  int teacher_rollouts = 300;      // per round: teacher rollouts from sampled student states
  int64_t bank_size = 50000;       // D_teacher capacity
  std::string bank_replace = "uniform";  // once D_teacher is full: "uniform" (a new state replaces
                                   // a uniformly chosen one, so the bank follows the recent
                                   // recoveries) or "reservoir" (a uniform sample of every state
                                   // ever offered, so the first teacher episodes never fade)
  std::string bank_sampling = "uniform";  // how student resets draw from D_teacher and teacher
                                   // starts from D_student: "uniform" over the states (the
                                   // paper), or "by_level": a level (the number of options
                                   // already tried) uniformly among those present, then a state
                                   // of it, so the last option's few states are not drowned
  bool student_from_initial = true;  // D_student keeps only states of student episodes that
                                   // started from the task's initial states (the states the
                                   // deployed student reaches), not of those from bank resets
  int64_t student_states = 50000;  // D_student capacity (once full, a new state replaces a
                                   // uniformly chosen one: it follows the recent visits)
  int state_stride = 1;            // every k-th state of an episode is offered to the banks
  double reset_share = 0.5;        // share of student episodes from the task's initial states
                                   // (where the student opens wrong options, which the teacher
                                   // then recovers from)
  bool zero_velocities = true;     // bank resets zero the velocities (as the authors did)
  // Evaluation.
  int val_episodes = 30;           // validation episodes per round (picks the best round)
  int eval_episodes = 100;         // final test episodes
  uint64_t eval_seed = 12345;      // test episodes' seed: the same for every run and method
  // Execution (does not change the results).
  int threads = 1;                 // worker threads, the calling one included
};

nlohmann::json ToJson(const RetryConfig& c);
RetryConfig RetryConfigFromJson(const nlohmann::json& j);
// Throws std::invalid_argument naming the bad field.
void Validate(const RetryConfig& c);

// How a run is driven, beside what it computes.
struct RunOptions {
  bool progress = true;             // progress lines on stderr
  double checkpoint_every_s = 300;  // checkpoint at the first round end this long after the last
                                    // (0: every round; < 0: never)
  bool keep_checkpoint = false;     // keep checkpoint.bin after the run completes
  bool resume = false;              // continue from out_dir/checkpoint.bin (its config wins)
  int extend_rounds = 0;            // with resume: run to this many rounds of the checkpoint's
                                    // size instead (0: its own). The same numbers as a run
                                    // started with that budget; needs steps % rounds == 0 and
                                    // more rounds than the checkpoint has done.
  int stop_after_checkpoints = 0;   // test hook: return after writing this many (0: never)
  int64_t inject_nan_every = 0;     // test hook: every n-th update gets a NaN reward (0: never)
};

// One row of metrics.csv (one per round).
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

struct RetryResult {
  RetryConfig config;   // the settings the run used (the checkpoint's on resume)
  StudentNet student;   // the best round's actor on validation (PolicyHead::kTanhGaussian)
  int best_round = 0;
  std::vector<RetryRow> rows;
  EvalResult test;      // the best actor on the test episodes
  int64_t env_steps = 0, teacher_env_steps = 0, updates = 0;
  double train_time_s = 0.0;  // student phases only (for steps per second)
  bool stopped = false;       // the stop_after_checkpoints hook returned early: no test, no files
};

// Runs the method. With a non-empty out_dir it writes config.json, a metrics.csv row per round,
// checkpoint.bin as RunOptions say, then final.json and policy.bin (the caller checks for
// overwrites). With RunOptions::resume, `c` is ignored except for threads: the checkpoint's
// config is used. Throws std::runtime_error on a truncated or foreign checkpoint.
RetryResult TrainRetry(const RetryConfig& c, const std::string& out_dir, const RunOptions& run);

// The config stored in out_dir/checkpoint.bin (validates the file).
RetryConfig ReadCheckpointConfig(const std::string& out_dir);

}  // namespace critiq
