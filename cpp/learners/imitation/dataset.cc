// The imitation learners' aggregated data and the labelled teacher rollout.
#include "imitation/dataset.h"

#include <algorithm>
#include <string>

#include "eval/rollout.h"
#include "io/snapshot_io.h"

namespace critiq {

void Dataset::Put(BinaryWriter& w) const {
  w.PutVec(obs);
  w.PutVec(act);
  w.PutVec(iteration);
  w.PutVec(steps_to_go);
  if (sequences) {
    w.PutVec(sequence_start);
    w.PutVec(labelled);
  }
  if (!keep_states) return;
  w.Put(static_cast<uint64_t>(states.size()));
  for (const EnvSnapshot& st : states) PutSnapshot(w, st);
  w.PutVec(state_pair);
}
void Dataset::Get(BinaryReader& r) {
  r.GetVec(&obs, 1ull << 34);
  r.GetVec(&act, 1ull << 34);
  r.GetVec(&iteration, 1ull << 32);
  r.GetVec(&steps_to_go, 1ull << 32);
  if (obs.size() % obs_dim != 0 || act.size() != static_cast<size_t>(size()) * act_dim ||
      iteration.size() != static_cast<size_t>(size()) || steps_to_go.size() != iteration.size()) {
    r.Fail("dataset shape (" + std::to_string(obs.size()) + " observation, " + std::to_string(act.size()) +
           " action, " + std::to_string(iteration.size()) + " iteration and " +
           std::to_string(steps_to_go.size()) + " steps-to-go values)");
  }
  if (sequences) {
    r.GetVec(&sequence_start, 1ull << 32);
    r.GetVec(&labelled, 1ull << 32);
    if (sequence_start.size() != iteration.size() || labelled.size() != iteration.size()) {
      r.Fail("dataset sequence markers (" + std::to_string(sequence_start.size()) + " and " +
             std::to_string(labelled.size()) + " for " + std::to_string(iteration.size()) + " pairs)");
    }
  }
  if (!keep_states) return;
  const auto n = r.Get<uint64_t>();
  if (n > static_cast<uint64_t>(size())) {
    r.Fail("saved states (" + std::to_string(n) + " for " + std::to_string(size()) + " pairs)");
  }
  states.resize(n);
  for (EnvSnapshot& st : states) GetSnapshot(r, &st);
  r.GetVec(&state_pair, 1ull << 32);
  if (state_pair.size() != states.size()) r.Fail("saved states' pairs");
}

bool LabelTeacherRollout(Env& env, const Teacher& teacher, float demo_noise, Rng& rng, Dataset* data,
                         int64_t* queries, int64_t* env_steps, bool keep_failed) {
  StudentObs sobs;
  TeacherObs tobs;
  std::vector<float> buf(env.action_dim());
  const int64_t first = data->size();
  std::vector<EnvSnapshot> states;  // keep_states: one per pair
  const StepResult end = Rollout(
      env, buf.data(),
      [&](const Env& e, float* action) {
        e.StudentObservation(&sobs);
        e.TeacherObservation(&tobs);
        if (data->keep_states) {
          states.emplace_back();
          e.Save(&states.back());
        }
        teacher.Act(tobs, action);
        data->Add(sobs.x.data(), action);
        ++*queries;
        if (demo_noise > 0.f) {
          for (int i = 0; i < e.action_dim(); ++i) {
            action[i] = std::clamp(action[i] + demo_noise * static_cast<float>(rng.Normal()), -1.f, 1.f);
          }
        }
      },
      [&](const Env&, const float*, const StepResult&) { ++*env_steps; });
  if (!end.success && !keep_failed) {
    data->Truncate(first);
    return false;
  }
  data->EndRollout(first);
  if (data->keep_states && end.success) data->AddStates(first, &states);
  return end.success;
}

}  // namespace critiq
