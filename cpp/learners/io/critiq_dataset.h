// critiq_train's DIR/dataset, the one owner of its format: written by the imitation learners,
// read by ReTRy's head start (its BC term's pairs) and bank (its states). Rows are pairs, in the
// order added:
//   student_obs.npy     float32 (pairs, obs_dim)  the student's observation
//   teacher_action.npy  float32 (pairs, act_dim)  the teacher's action there
//   iteration.npy       int32 (pairs)             the iteration that added it (0: demonstrations)
//   steps_to_go.npy     int32 (pairs)             a rollout pair's teacher steps to its end, else 0
//   label_weight.npy    float32 (pairs)           its weight, when the run weighs its labels
// and for a recurrent student's run (memory gru), whose pairs are sequences:
//   sequence_start.npy  uint8 (pairs)             1 at each sequence's first pair
//   labelled.npy        uint8 (pairs)             0 for a pair that only carries the history of
//                                                 the student's own episode before a teacher
//                                                 rollout (its action is the student's)
// and with --save-states a row per state of a successful teacher rollout:
//   state_pair.npy      int64 (states)            its pair's row above
//   state_context.npy   int32 (states)            the hidden context
//   state_tried.npy     uint8 (states, options)   the memory flags
//   state_sim.npy       float64 (states, sim)     the simulator arrays (EnvSnapshot::sim)
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "env.h"

namespace critiq {

struct CritiqDataset {
  int obs_dim = 0, act_dim = 0;
  std::vector<float> obs, act;                // column-major: (obs_dim, pairs), (act_dim, pairs)
  std::vector<int32_t> iteration, steps_to_go;  // (pairs)
  std::vector<float> label_weight;            // (pairs), or empty: not written
  bool sequences = false;                     // the pairs are sequences: the two below are kept
  std::vector<uint8_t> sequence_start, labelled;  // (pairs) with sequences, else empty
  bool keep_states = false;                   // write the state_*.npy files
  int num_options = 0;
  std::vector<EnvSnapshot> states;
  std::vector<int64_t> state_pair;

  int64_t size() const { return obs_dim ? static_cast<int64_t>(obs.size()) / obs_dim : 0; }
  // With sequences: the indices of the labelled pairs, in order (the teacher's; the others carry
  // only a student's history).
  std::vector<int> LabelledIndices() const {
    std::vector<int> idx;
    for (size_t i = 0; i < labelled.size(); ++i) {
      if (labelled[i]) idx.push_back(static_cast<int>(i));
    }
    return idx;
  }
  // Writes the files above into `dir` (created; files there are replaced).
  void Write(const std::string& dir) const;
};

// The pairs of `dir` for a task of these widths, as (dim, pairs) matrices, and with
// `label_weights` the weights too. Errors read "bc_dataset 'DIR': ...".
struct CritiqPairs {
  Eigen::MatrixXf obs, act;
  std::vector<float> label_weight;  // with label_weights: each pair's, finite and >= 0
};
CritiqPairs ReadCritiqPairs(const std::string& dir, int obs_dim, int act_dim, bool label_weights);

// The states of `dir`, each checked against a task whose snapshots hold `sim_dim` simulator
// values and `num_options` flags. Errors read "bank_dataset 'DIR': ...".
std::vector<EnvSnapshot> ReadCritiqStates(const std::string& dir, int64_t sim_dim, int num_options);

}  // namespace critiq
