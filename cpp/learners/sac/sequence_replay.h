// A recurrent actor's memory: each lane's steps in the order they were taken, with the acting
// GRU's state before each one, drawn as windows for backpropagation through time: R2D2's stored
// state and burn-in (Kapturowski et al. 2019). The critics' transitions stay in ReplayBuffer.
// An episode from a bank state begins with the history the actor replayed there (steps it read
// but did not take: never a loss's), so that gradients reach back through what led there.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "rng.h"

namespace critiq {

// Windows of `steps` steps, step t of window b in column t * batch + b (gru.h's layout).
struct SequenceBatch {
  int steps = 0;
  Eigen::MatrixXf obs;      // (obs_dim, steps * batch) the observations (zero past a window's end)
  Eigen::MatrixXf h0;       // (state_dim, batch) the stored state before each window's first step
  Eigen::MatrixXf context;  // (1, steps * batch) the episode's hidden context
  Eigen::MatrixXf weight;   // (1, steps * batch) 1 on the steps a loss counts, 0 on the burn-in
                            // and past the end of the episode or of what is stored
  int batch() const { return steps > 0 ? static_cast<int>(obs.cols()) / steps : 0; }
};

class SequenceReplay {
 public:
  SequenceReplay() = default;
  // All memory is allocated here: `lanes` rings of capacity_per_lane steps each.
  SequenceReplay(int obs_dim, int state_dim, int lanes, int64_t capacity_per_lane);

  // Appends lane's next step (overwriting its oldest once full): the observation the actor
  // read, its state before reading it (zero at an episode's start), the episode's context;
  // `first`: the episode's first step; `taken`: false for a replayed history's step.
  void Add(int lane, const float* obs, const float* state, int context, bool first, bool taken = true);

  // `batch` windows (size() > 0): a stored step taken uniformly among all (a history's step
  // drawn is drawn again, at most 64 times), then the `train` steps of its episode from there
  // (fewer at the episode's end or at the newest step stored; weight 1 on those taken) after up
  // to `burn_in` steps of the same episode before it (fewer at its start or at the oldest
  // stored); h0 is the stored state before the window's first step. out->steps = burn_in + train.
  void Sample(Rng& rng, int batch, int burn_in, int train, SequenceBatch* out) const;

  int64_t size() const;  // steps stored, over all lanes
  int lanes() const { return static_cast<int>(rings_.size()); }
  int obs_dim() const { return obs_dim_; }
  int state_dim() const { return state_dim_; }

  // Checkpoint format: magic "CRQSEQ\0\1", uint32 version (1), dims, lanes, capacity, then per
  // lane its size, next slot and stored columns (observations, states, contexts, first, taken). Errors are one-line std::runtime_error naming
  // `source`.
  void SaveTo(std::ostream& out) const;
  void LoadFrom(std::istream& in, const std::string& source);

 private:
  struct Ring {
    int64_t size = 0, next = 0;
    Eigen::MatrixXf obs;           // (obs_dim, capacity)
    Eigen::MatrixXf state;         // (state_dim, capacity)
    std::vector<int32_t> context;  // (capacity)
    std::vector<uint8_t> first;    // (capacity) 1 = its episode's first step
    std::vector<uint8_t> taken;    // (capacity) 0 = a replayed history's step
    int64_t Oldest(int64_t capacity) const { return (next - size + capacity) % capacity; }
  };

  int obs_dim_ = 0, state_dim_ = 0;
  int64_t capacity_ = 0;  // per lane
  std::vector<Ring> rings_;
};

}  // namespace critiq
