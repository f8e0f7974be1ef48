// A recurrent actor's memory: each lane's steps in the order they were taken, with the acting
// GRU's state before each one, drawn as windows for backpropagation through time: R2D2's stored
// state and burn-in (Kapturowski et al. 2019): each step's action, reward and termination go with
// it, so that the critics' targets too are taken on windows, from the GRU run fresh over them.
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
  Eigen::MatrixXf weight;   // (1, steps * batch) 1 on the steps a loss counts, 0 on the burn-in,
                            // the lookahead and past the end of the episode or of what is stored
  Eigen::MatrixXf valid;    // (1, steps * batch) 1 where a stored step is (0: padding)
  Eigen::MatrixXf act;      // (act_dim, steps * batch) the action taken (0 on a history's steps)
  Eigen::MatrixXf reward;   // (1, steps * batch) its reward
  Eigen::MatrixXf terminal; // (1, steps * batch) 1: the step ended its episode by a terminal event
  int batch() const { return steps > 0 ? static_cast<int>(obs.cols()) / steps : 0; }
};

class SequenceReplay {
 public:
  SequenceReplay() = default;
  // All memory is allocated here: `lanes` rings of capacity_per_lane steps each.
  SequenceReplay(int obs_dim, int state_dim, int act_dim, int lanes, int64_t capacity_per_lane);

  // Appends lane's next step (overwriting its oldest once full): the observation the actor
  // read, its state before reading it (zero at an episode's start), the episode's context;
  // `first`: the episode's first step; `taken`: false for a replayed history's step (act null,
  // reward 0); `terminal`: the step ended the episode by a terminal event (not by the horizon).
  void Add(int lane, const float* obs, const float* state, int context, bool first, bool taken, const float* act,
           float reward, bool terminal);

  // `batch` windows (size() > 0): a stored step taken uniformly among all (a history's step
  // drawn is drawn again, at most 64 times), then the `train` steps of its episode from there
  // (fewer at the episode's end or at the newest step stored; weight 1 on those taken) after up
  // to `burn_in` steps of the same episode before it (fewer at its start or at the oldest
  // stored), then up to `lookahead` more (weight 0: the n-step targets' later states); h0 is the
  // stored state before the window's first step. out->steps = burn_in + train + lookahead.
  void Sample(Rng& rng, int batch, int burn_in, int train, int lookahead, SequenceBatch* out) const;

  int64_t size() const;  // steps stored, over all lanes
  int lanes() const { return static_cast<int>(rings_.size()); }
  int obs_dim() const { return obs_dim_; }
  int state_dim() const { return state_dim_; }
  int act_dim() const { return act_dim_; }

  // Checkpoint format: magic "CRQSEQ\0\1", uint32 version (1), dims, lanes, capacity, then per
  // lane its size, next slot and stored columns (observations, states, contexts, first, taken,
  // actions, rewards, terminal). Errors are one-line std::runtime_error naming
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
    Eigen::MatrixXf act;           // (act_dim, capacity)
    std::vector<float> reward;     // (capacity)
    std::vector<uint8_t> terminal; // (capacity)
    int64_t Oldest(int64_t capacity) const { return (next - size + capacity) % capacity; }
  };

  int obs_dim_ = 0, state_dim_ = 0, act_dim_ = 0;
  int64_t capacity_ = 0;  // per lane
  std::vector<Ring> rings_;
};

}  // namespace critiq
