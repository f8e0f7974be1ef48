// An imitation run's checkpoint (DIR/checkpoint.bin, a framed file of binary_io.h): the config,
// then all an iteration boundary needs to continue bit for bit, then an end marker. What is
// rebuilt each iteration (the rollouts, their snapshots and states) is not kept; the environments
// are reset at every episode's start.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "imitation/best_iterate.h"
#include "imitation/dataset.h"
#include "imitation/imitation.h"
#include "imitation/imitation_config.h"
#include "imitation/imitation_row.h"
#include "imitation/student_trainer.h"
#include "io/binary_io.h"
#include "policy/student.h"
#include "rng.h"

namespace critiq {

inline constexpr Magic kImitationCheckpointMagic = {'C', 'R', 'Q', 'I', 'M', 'C', 'K', '\1'};

// What a run carries from one iteration to the next, beside its networks and rows.
struct ImitationState {
  explicit ImitationState(uint64_t seed) : rng(seed) {}
  Rng rng;                       // the run's generator
  uint64_t episode_counter = 0;  // training episodes so far (their seeds' stream)
  int64_t env_steps = 0, queries = 0;
  int64_t teacher_rollouts = 0, teacher_failed = 0;  // labelled teacher rollouts, and the failed
  int64_t live_episodes = 0;     // episodes live.bin counts
  double elapsed_s = 0.0;        // wall time of earlier processes of this run
  Dataset data;
  BestIterate best;
};

// The payload: the config, `s` (with `elapsed_s`, this process's time included), the student,
// its optimiser, G and the weight average, the best iterate and the rows.
std::string ImitationPayload(const ImitationConfig& c, const ImitationState& s, double elapsed_s,
                             const StudentNet& student, StudentTrainer& trainer, const std::vector<ImitationRow>& rows);

// Fills a run built for the payload's config: `state`, the student (its normaliser read, then
// the trainer built from a scratch generator and every weight loaded over it) and the rows. A
// payload that does not fit is refused naming `source`.
void LoadImitationPayload(const std::string& payload, const std::string& source, const ImitationConfig& c,
                          int obs_dim, int num_options, int iterations, ImitationState* state, StudentNet* student_net,
                          StudentTrainer* trainer_ptr, std::vector<ImitationRow>* rows_out);

}  // namespace critiq
