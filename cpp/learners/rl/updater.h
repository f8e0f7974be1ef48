// SAC's gradient steps in a ReTRy or SAC run: minibatches from the replay buffer (a recurrent
// actor's windows from the window store too), normalised as the lanes' observations are, with
// the head start's extras (head_start.h). An update with a
// non-finite loss or gradient is skipped and counted; 1,000 in a row stop the run.
#pragma once

#include <cstdint>
#include <string>

#include "rl/head_start.h"
#include "rl/retry_checkpoint.h"
#include "rl/retry_config.h"
#include "run/run_io.h"
#include "sac/replay_buffer.h"

namespace critiq {

class Updater {
 public:
  Updater(const RetryConfig& c, const RunOptions& run, HeadStart* head_start)
      : c_(c), run_(run), head_start_(head_start) {}

  // n gradient steps on this thread from `s`'s buffer and generator, their statistics into
  // `sums`. Too many skipped in a row throw, naming `round` and ending with `resume_hint`.
  void Run(int64_t n, int round, RunState* s, RoundSums* sums, const std::string& resume_hint);

 private:
  const RetryConfig& c_;
  const RunOptions& run_;
  HeadStart* head_start_;
  TransitionBatch tb_;
  SequenceBatch sb_;
  int64_t skipped_in_a_row_ = 0;  // not checkpointed: a resumed run counts from 0
};

}  // namespace critiq
