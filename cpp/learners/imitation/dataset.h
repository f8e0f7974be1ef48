// The imitation learners' aggregated data: the pairs of critiq_dataset.h growing as the run
// labels them, in its checkpoint; and the labelled teacher rollout that adds them.
#pragma once

#include <cstdint>
#include <vector>

#include "env.h"
#include "imitation/discriminator.h"
#include "io/binary_io.h"
#include "io/critiq_dataset.h"
#include "rng.h"
#include "teacher.h"

namespace critiq {

// Column-major growing store of (student observation, teacher action) pairs, the files of
// critiq_dataset.h. Each pair records the iteration that added it (0: the demonstrations) and,
// for a pair of a teacher rollout, the teacher's steps from it to the rollout's end (0 for a
// single label); with save_states, the simulator state at each pair of a successful rollout.
struct Dataset : CritiqDataset {
  int32_t current_iteration = 0;
  void Add(const float* s, const float* a) { AddPair(s, a, true); }
  // With sequences: the next pair added starts a sequence (a demonstration, a student episode,
  // a student's history before a teacher rollout).
  void BeginSequence() { starts_next_ = true; }
  // With sequences: a pair of a student's history that carries no label (its own action).
  void AddContext(const float* s, const float* a) { AddPair(s, a, false); }
  // The pairs from `first` on are one teacher rollout's, in step order, to its end.
  void EndRollout(int64_t first) {
    for (int64_t i = first; i < size(); ++i) steps_to_go[i] = static_cast<int32_t>(size() - 1 - i);
  }
  // Drops the pairs from `first` on (none of them has a saved state).
  void Truncate(int64_t first) {
    obs.resize(static_cast<size_t>(first) * obs_dim);
    act.resize(static_cast<size_t>(first) * act_dim);
    iteration.resize(first);
    steps_to_go.resize(first);
    if (sequences) {
      sequence_start.resize(first);
      labelled.resize(first);
    }
  }
  // The states of the pairs from `first` on, one per pair.
  void AddStates(int64_t first, std::vector<EnvSnapshot>* s) {
    for (size_t k = 0; k < s->size(); ++k) {
      states.push_back(std::move((*s)[k]));
      state_pair.push_back(first + static_cast<int64_t>(k));
    }
  }
  // In the checkpoint: the pairs, with sequences their two markers, then with keep_states the
  // states (Get checks the shapes).
  void Put(BinaryWriter& w) const;
  void Get(BinaryReader& r);
  ConstMap Obs() const { return {obs.data(), obs_dim, size()}; }
  ConstMap Act() const { return {act.data(), act_dim, size()}; }

 private:
  void AddPair(const float* s, const float* a, bool label) {
    obs.insert(obs.end(), s, s + obs_dim);
    act.insert(act.end(), a, a + act_dim);
    iteration.push_back(current_iteration);
    steps_to_go.push_back(0);
    if (sequences) {
      sequence_start.push_back(starts_next_ || size() == 1 ? 1 : 0);
      labelled.push_back(label ? 1 : 0);
      starts_next_ = false;
    }
  }
  bool starts_next_ = false;
};

// The teacher from the env's state to the episode's end, every step labelled with its action
// (the executed one perturbed by demo_noise, DART, from `rng`; the label clean) into `data`,
// counting the labels in `queries` and the steps in `env_steps` (a rollout's labels count as
// queries whether kept or not). Without keep_failed, a rollout that does not succeed leaves
// `data` as it was. Returns whether it succeeded.
bool LabelTeacherRollout(Env& env, const Teacher& teacher, float demo_noise, Rng& rng, Dataset* data,
                         int64_t* queries, int64_t* env_steps, bool keep_failed = true);

}  // namespace critiq
