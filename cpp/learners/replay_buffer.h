// The off-policy learners' memory: a preallocated ring of transitions that tells termination
// (no bootstrap) from time-limit truncation (bootstrap), sampled into preallocated batches.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <iosfwd>
#include <string>

#include "rng.h"

namespace critiq {

// One minibatch, one transition per column; sized once by ReplayBuffer::Sample.
struct TransitionBatch {
  Eigen::MatrixXf obs;       // (obs_dim, batch) student observation before the step
  Eigen::MatrixXf act;       // (act_dim, batch) the action taken, in [-1, 1]
  Eigen::MatrixXf reward;    // (1, batch)
  Eigen::MatrixXf next_obs;  // (obs_dim, batch) observation after the step
  Eigen::MatrixXf terminal;  // (1, batch) 1 = success or failure (no bootstrap), 0 = otherwise
                             // (a truncated step bootstraps from next_obs)
  int size() const { return static_cast<int>(obs.cols()); }
};

class ReplayBuffer {
 public:
  ReplayBuffer() = default;
  // All memory is allocated here: capacity transitions of obs_dim / act_dim floats.
  ReplayBuffer(int obs_dim, int act_dim, int64_t capacity);

  // Overwrites the oldest transition once full. `terminal`: the step ended the episode by a
  // terminal event (not by the horizon).
  void Add(const float* obs, const float* act, float reward, const float* next_obs, bool terminal);

  // `batch` uniform draws with replacement from what is stored (size() > 0), into `out` (which
  // keeps its storage from one call to the next).
  void Sample(Rng& rng, int batch, TransitionBatch* out) const;

  int64_t size() const { return size_; }
  int64_t capacity() const { return capacity_; }
  int obs_dim() const { return obs_dim_; }
  int act_dim() const { return act_dim_; }
  // Stored observations (obs_dim, size()) in slot order, e.g. to fit a normaliser.
  Eigen::Map<const Eigen::MatrixXf> observations() const {
    return {obs_.data(), obs_dim_, static_cast<Eigen::Index>(size_)};
  }

  // Checkpoint format: magic "CRQRPLY\1", uint32 version, dims, capacity, size, next slot, then
  // the stored columns of each array. Errors are one-line std::runtime_error naming `source`.
  void SaveTo(std::ostream& out) const;
  void LoadFrom(std::istream& in, const std::string& source);

 private:
  int obs_dim_ = 0, act_dim_ = 0;
  int64_t capacity_ = 0;
  int64_t size_ = 0;  // transitions stored
  int64_t next_ = 0;  // slot the next Add writes
  Eigen::MatrixXf obs_;       // (obs_dim, capacity)
  Eigen::MatrixXf act_;       // (act_dim, capacity)
  Eigen::VectorXf reward_;    // (capacity)
  Eigen::MatrixXf next_obs_;  // (obs_dim, capacity)
  Eigen::VectorXf terminal_;  // (capacity) 1 or 0
};

}  // namespace critiq
