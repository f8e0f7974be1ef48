// The off-policy learners' memory: a preallocated ring of transitions that tells termination
// (no bootstrap) from time-limit truncation (bootstrap), sampled into preallocated batches.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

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
  Eigen::MatrixXf steps;     // (1, batch) env steps from obs to next_obs (n-step returns: the
                             // reward is their discounted sum, the bootstrap is gamma^steps)
  Eigen::MatrixXf context;   // (1, batch) the episode's hidden context (an option index; the
                             // same at obs and next_obs), for critics that see it
  int size() const { return static_cast<int>(obs.cols()); }
};

class ReplayBuffer {
 public:
  ReplayBuffer() = default;
  // All memory is allocated here: capacity transitions of obs_dim / act_dim floats.
  ReplayBuffer(int obs_dim, int act_dim, int64_t capacity);

  // Overwrites the oldest transition once full. `terminal`: the step ended the episode by a
  // terminal event (not by the horizon). `steps`: env steps covered (1 for a plain transition).
  // `context`: the episode's hidden context (asymmetric critics see it; the actor never does).
  void Add(const float* obs, const float* act, float reward, const float* next_obs, bool terminal,
           int steps = 1, int context = 0);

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
  Eigen::VectorXf steps_;     // (capacity) env steps of each transition
  Eigen::VectorXf context_;   // (capacity) the episode's context
};

// n-step returns for one stream of steps (one environment): each step opens an entry (its
// observation and action); every later reward is added to the open entries, discounted by their
// age; an entry n steps old, and every entry at an episode's end, becomes one transition
// (obs, act, discounted reward sum, the latest next_obs, terminal, steps). With n = 1 each step
// is its own transition, reward unchanged. The open entries are state: they live across
// collection chunks and go into checkpoints.
class NStepRing {
 public:
  NStepRing() = default;
  NStepRing(int n, int obs_dim, int act_dim, float gamma);

  // Opens an entry for the step about to be taken; returns where its action goes.
  float* Open(const float* obs);
  // The step's outcome; emit(obs, act, reward, next_obs, terminal, steps) for each finished
  // entry, oldest first. `done`: the episode ended (terminal or truncated).
  template <typename Emit>
  void Close(float reward, const float* next_obs, bool terminal, bool done, Emit&& emit) {
    for (int j = 0; j < count_; ++j) {
      const int q = Slot(j);
      ret_[q] += pow_[q] * reward;
      pow_[q] *= gamma_;
      ++k_[q];
    }
    if (done) {
      for (int j = 0; j < count_; ++j) Emit1(Slot(j), next_obs, terminal, emit);
      head_ = count_ = 0;
    } else if (count_ > 0 && k_[head_] == n_) {
      Emit1(head_, next_obs, false, emit);
      head_ = (head_ + 1) % n_;
      --count_;
    }
  }
  int open() const { return count_; }  // steps whose transition is not complete yet
  int n() const { return n_; }
  float gamma() const { return gamma_; }

  void SaveTo(std::ostream& out) const;
  void LoadFrom(std::istream& in, const std::string& source);

 private:
  int Slot(int j) const { return (head_ + j) % n_; }
  template <typename Emit>
  void Emit1(int q, const float* next_obs, bool terminal, Emit& emit) const {
    emit(&obs_[static_cast<size_t>(q) * obs_dim_], &act_[static_cast<size_t>(q) * act_dim_],
         ret_[q], next_obs, terminal, k_[q]);
  }

  int n_ = 1, obs_dim_ = 0, act_dim_ = 0;
  float gamma_ = 1.f;
  int head_ = 0, count_ = 0;
  std::vector<float> obs_, act_, ret_, pow_;
  std::vector<int32_t> k_;
};

}  // namespace critiq
