// A ReTRy or SAC run's bookkeeping over its RunState (retry_checkpoint.h): what a lane's chunk
// and the teacher's rollouts add to the buffer, the banks and the round's sums; the round's row
// from its sums; live.bin's counters; the stop rule on validation.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "eval/rollout.h"
#include "io/live_file.h"
#include "lanes/collector.h"
#include "rl/retry_checkpoint.h"
#include "rl/retry_row.h"

namespace critiq {

// Lane `lane`'s chunk into the replay buffer (a transition with a non-finite value is counted,
// not stored), with a recurrent actor its steps into the window store, D_student and the round's
// episode counts.
void MergeLane(const Lane& l, int lane, int obs_dim, int act_dim, RunState* s, RetryRow* row, RoundSums* sums);

// Counts the teacher's steps and offers every state of its successful rollouts to D_teacher, in
// rollout order; returns how many succeeded. A recurrent actor's bank (histories_kept) gets each
// state's history: rollout i's start history (`starts`, null: empty ones) and the features of
// the teacher's steps before it (the rollouts' `features`).
int AddSuccessfulRollouts(const std::vector<TeacherRollout>& ro, RunState* s,
                          const std::vector<const History*>* starts = nullptr);

// The row's counters and means at the round's end (the state's steps, the sums' means, the banks'
// sizes), before its wall time.
void FillRow(const RunState& s, int64_t updates, double alpha, int64_t skipped_updates, const RoundSums& sums,
             RetryRow* r);

// live.bin's counters during `row` (a round in progress; its episodes so far in `sums`).
LiveCounters RoundCounters(const RunState& s, int64_t steps, int64_t updates, double wall_time_s, const RetryRow& row,
                           const RoundSums& sums);

// A copy of the weights without the training caches.
Mlp WeightsOnly(const Mlp& src);

// The actor's weights in StudentNet::GetParams() order (a recurrent actor's GRU first).
std::vector<float> ActorParams(const SacAgent& agent);

// The student (policy.bin) of the actor's current weights, or of `params` (the best round's, in
// ActorParams() order). A recurrent actor's is a memory gru student (the normaliser's feature
// rows, no flags).
StudentNet ActorStudent(const RunState& s, const std::string& task, int num_options, View view,
                        const std::vector<float>* params);

// The stop rule: validation at `target` in `current` and the `rounds` - 1 rows before it
// (target <= 0: never).
bool TargetHeld(const std::vector<RetryRow>& rows, const RetryRow& current, double target, int rounds);

}  // namespace critiq
