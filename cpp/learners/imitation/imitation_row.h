// BC's, DAgger's and CritiQ's metrics row (one per iteration): metrics.csv's columns, live.bin's
// rows and the checkpoint's, from one list (metrics.h).
#pragma once

#include <cstdint>
#include <vector>

#include "run/metrics.h"
namespace critiq {

#define CRITIQ_IMITATION_ROW(X) \
  X(int, iteration, "iteration", "%d", "the iteration (0: the BC warm start)") \
  X(double, wall_time_s, "wall_time_s", "%.3f", "wall time since the start") \
  X(int64_t, env_steps, "env_steps", "%d", "env steps so far, the teacher's included") \
  X(int64_t, teacher_queries, "teacher_queries", "%d", "teacher labels so far, demonstrations included") \
  X(int64_t, teacher_rollouts, "teacher_rollouts", "%d", "teacher rollouts so far, demonstrations included") \
  X(int64_t, teacher_failed, "teacher_failed", "%d", "of them, those that failed (labels kept but by the band gate)") \
  X(int64_t, dataset_size, "dataset_size", "%d", "aggregated pairs") \
  X(int, critical_states, "critical_states", "%d", "this iteration's") \
  X(double, train_success, "train/success", "%.4f", "this iteration's student rollouts") \
  X(double, loss_imitation, "loss/imitation", "%.6f", "MSE on all pairs after training") \
  X(double, loss_discriminator, "loss/discriminator", "%.6f", "G's binary cross-entropy") \
  X(double, disc_teacher_mean, "disc/teacher_mean", "%.4f", "mean G on teacher pairs") \
  X(double, disc_student_mean, "disc/student_mean", "%.4f", "mean G on student pairs") \
  X(double, val_success, "eval/val_success", "%.4f", "validation success") \
  X(int, val_exploration_level, "eval/val_exploration_level", "%d", "validation: most options tried") \
  X(double, time_rollout_s, "time/rollout_s", "%.3f", "student rollouts wall time") \
  X(double, time_query_s, "time/query_s", "%.3f", "teacher queries wall time") \
  X(double, time_train_s, "time/train_s", "%.3f", "training wall time") \
  X(double, time_eval_s, "time/eval_s", "%.3f", "validation wall time")

struct ImitationRow {
  CRITIQ_IMITATION_ROW(CRITIQ_ROW_MEMBER)
};

inline const std::vector<Column<ImitationRow>>& ImitationColumns() {
  using Row = ImitationRow;
  static const std::vector<Column<Row>> kColumns = {CRITIQ_IMITATION_ROW(CRITIQ_ROW_COLUMN)};
  return kColumns;
}

}  // namespace critiq
