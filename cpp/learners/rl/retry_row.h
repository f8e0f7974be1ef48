// ReTRy's and SAC's metrics row (one per round): metrics.csv's columns, live.bin's rows and the
// checkpoint's, from one list (metrics.h).
#pragma once

#include <cstdint>
#include <vector>

#include "run/metrics.h"
namespace critiq {

// The struct's member order is metrics.csv's column order; bank/student_states comes before
// bank/recovery_share (the member order of the checkpoints' rows since version 1).
#define CRITIQ_RETRY_ROW(X) \
  X(int, round, "round", "%d", "the round (1-based)") \
  X(double, wall_time_s, "wall_time_s", "%.3f", "wall time since the start (a resumed run counts on)") \
  X(int64_t, env_steps, "env_steps", "%d", "student env steps so far") \
  X(int64_t, teacher_env_steps, "teacher_env_steps", "%d", "teacher env steps so far (bank building)") \
  X(int64_t, updates, "updates", "%d", "gradient steps applied so far") \
  X(double, loss_critic, "loss/critic", "%.6g", "mean critic loss over the round") \
  X(double, loss_actor, "loss/actor", "%.6g", "mean actor loss over the round") \
  X(double, loss_alpha, "loss/alpha", "%.6g", "mean temperature loss over the round") \
  X(double, alpha, "sac/alpha", "%.6g", "entropy temperature at the round's end") \
  X(double, entropy, "sac/entropy", "%.6g", "mean -log pi over the round's updates") \
  X(double, q_mean, "sac/q_mean", "%.6g", "mean Q over the round's updates") \
  X(int, train_episodes, "train/episodes", "%d", "student episodes finished this round") \
  X(double, train_return, "train/return", "%.4f", "their mean return") \
  X(double, train_success, "train/success", "%.4f", "their success") \
  X(double, train_bank_starts, "train/bank_starts", "%.4f", "share of them that started from a bank state") \
  X(double, train_success_initial, "train/success_initial", "%.4f", "success from the initial states") \
  X(double, train_success_recovery, "train/success_recovery", "%.4f", "success from bank states past an option") \
  X(int64_t, bank_size, "bank/size", "%d", "D_teacher states") \
  X(int64_t, student_states, "bank/student_states", "%d", "D_student states") \
  X(double, bank_recovery_share, "bank/recovery_share", "%.4f", "bank states past an option") \
  X(int, teacher_rollouts, "bank/teacher_rollouts", "%d", "this round's teacher rollouts") \
  X(double, teacher_success, "bank/teacher_success", "%.4f", "share of them that succeeded") \
  X(double, val_success, "eval/val_success", "%.4f", "validation success") \
  X(double, val_return, "eval/val_return", "%.4f", "validation mean return") \
  X(int, val_exploration_level, "eval/val_exploration_level", "%d", "validation: most options tried") \
  X(int64_t, skipped_updates, "faults/skipped_updates", "%d", "so far: non-finite loss or gradient") \
  X(int64_t, nonfinite_transitions, "faults/nonfinite_transitions", "%d", "so far: non-finite steps, not stored") \
  X(double, time_train_s, "time/train_s", "%.3f", "student phase (collection || updates)") \
  X(double, time_update_s, "time/update_s", "%.3f", "of which the updates") \
  X(double, time_teacher_s, "time/teacher_s", "%.3f", "teacher phase wall time") \
  X(double, time_eval_s, "time/eval_s", "%.3f", "validation wall time")

struct RetryRow {
  CRITIQ_RETRY_ROW(CRITIQ_ROW_MEMBER)
};

inline const std::vector<Column<RetryRow>>& RetryColumns() {
  using Row = RetryRow;
  static const std::vector<Column<Row>> kColumns = {CRITIQ_RETRY_ROW(CRITIQ_ROW_COLUMN)};
  return kColumns;
}

}  // namespace critiq
