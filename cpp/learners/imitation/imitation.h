// The imitation learners: BC, DAgger and CritiQ (the paper's Algorithm 1 and its appendix
// variant), one function that reads top to bottom: demonstrations, BC, then per iteration
// rollout, discriminator, critical-state queries, training, validation.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/evaluation.h"
#include "imitation/imitation_config.h"
#include "imitation/imitation_row.h"
#include "policy/student.h"
#include "run/metrics.h"
#include "run/run_io.h"

namespace critiq {

// One row of metrics.csv (iteration 0 is BC).
struct ImitationResult {
  ImitationConfig config;           // what ran (a resumed run's from its checkpoint)
  StudentNet student;               // the best iterate on validation
  int best_iteration = 0;
  std::vector<ImitationRow> rows;
  EvalResult test;                  // the best iterate on the test episodes
  int64_t teacher_queries = 0;
  int64_t dataset_size = 0;
  bool stopped = false;       // returned early (a stop request, the stop_after_checkpoints hook):
                              // no test, no final files
  int stop_signal = 0;        // the signal that asked for the stop (stop_signal.h), if one did
  bool checkpointed = false;  // stopped with a checkpoint to resume (none before iteration 1)
};

// Runs the method. With a non-empty out_dir it writes config.json first, a metrics.csv row per
// iteration as it goes, DIR/checkpoint.bin after every iteration but the last (BC has none),
// then final.json, policy.bin and DIR/dataset/ (the caller checks for overwrites). RunOptions:
// progress, checkpoints (checkpoint_every_s < 0: none; every iteration otherwise, they are
// small), resume (config from the checkpoint: the same numbers as an uninterrupted run), the
// stop hook. A stop request (stop_signal.h) ends the run at once: it goes back to its last
// checkpoint. Single-threaded.
ImitationResult TrainImitation(const ImitationConfig& c, const std::string& out_dir, const RunOptions& run = {});

// DIR/checkpoint.bin's format version (2: the weight average; 3: select_top's candidates; 4: the
// pairs' steps to go; 5: the teacher rollouts' counts; other versions are refused by name).
constexpr uint32_t kImitationCheckpointVersion = 5;

// DIR/checkpoint.bin's payload and the config at its start (errors name the file).
std::string ImitationCheckpointPayload(const std::string& path);
ImitationConfig ImitationConfigFromPayload(const std::string& payload, const std::string& source);

}  // namespace critiq
