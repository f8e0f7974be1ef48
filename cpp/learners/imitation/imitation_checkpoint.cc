// An imitation run's checkpoint payload, written and read back.
#include "imitation/imitation_checkpoint.h"

#include <sstream>

#include "run/run_io.h"

namespace critiq {
namespace {
constexpr Magic kCkptEnd = {'C', 'R', 'Q', 'I', 'E', 'N', 'D', '\1'};
}  // namespace

std::string ImitationPayload(const ImitationConfig& c, const ImitationState& s, double elapsed_s,
                             const StudentNet& student, StudentTrainer& trainer,
                             const std::vector<ImitationRow>& rows) {
  std::ostringstream out(std::ios::binary);
  BinaryWriter w(out);
  w.PutString(ToJson(c).dump());
  w.Put(s.rng.GetState());
  w.Put(s.episode_counter);
  w.Put(s.env_steps);
  w.Put(s.queries);
  w.Put(s.live_episodes);
  w.Put(s.teacher_rollouts);
  w.Put(s.teacher_failed);
  w.Put(elapsed_s);
  s.data.Put(w);
  student.norm.Put(w);
  if (student.memory == Memory::kGru) {
    student.gru.SaveTo(out);
    trainer.gru_adam().SaveTo(out);
  }
  student.net.SaveTo(out);
  trainer.adam().SaveTo(out);
  trainer.disc().SaveTo(out);
  w.PutVec(s.best.params);
  w.PutVec(trainer.average());
  w.Put(s.best.val_success);
  w.Put(static_cast<int32_t>(s.best.iteration));
  w.Put(static_cast<int32_t>(s.best.top.size()));
  for (const BestIterate::Candidate& k : s.best.top) {
    w.Put(k.iteration);
    w.PutVec(k.params);
  }
  w.PutVec(rows);
  w.PutMagic(kCkptEnd);
  w.Check("the checkpoint");
  return out.str();
}

void LoadImitationPayload(const std::string& payload, const std::string& source, const ImitationConfig& c,
                          int obs_dim, int num_options, int iterations, ImitationState* state, StudentNet* student_net,
                          StudentTrainer* trainer_ptr, std::vector<ImitationRow>* rows_out) {
  ImitationState& s = *state;
  StudentNet& student = *student_net;
  StudentTrainer& trainer = *trainer_ptr;
  std::vector<ImitationRow>& rows = *rows_out;
  std::istringstream in(payload, std::ios::binary);
  BinaryReader r = CheckpointPayloadReader(in, source);
  r.set_truncated_message("unexpected end");
  r.GetString(1 << 20);  // the config, read before this run was built
  s.rng.SetState(r.Get<Rng::State>());
  s.episode_counter = r.Get<uint64_t>();
  s.env_steps = r.Get<int64_t>();
  s.queries = r.Get<int64_t>();
  s.live_episodes = r.Get<int64_t>();
  s.teacher_rollouts = r.Get<int64_t>();
  s.teacher_failed = r.Get<int64_t>();
  s.elapsed_s = r.Get<double>();
  s.data.Get(r);
  student.norm.Get(r, obs_dim);
  Rng scratch(0);
  trainer.Build(scratch, c.task, num_options);
  if (student.memory == Memory::kGru) {
    const Gru gru = Gru::LoadFrom(in, source);
    if (gru.input_dim() != student.gru.input_dim() || gru.hidden_dim() != student.gru.hidden_dim()) {
      r.Fail("GRU shape " + gru.Describe() + ", the config's " + student.gru.Describe());
    }
    student.gru.CopyFrom(gru);
    trainer.gru_adam().LoadFrom(in, source);
  }
  student.net.LoadWeightsFrom(in, source);
  trainer.adam().LoadFrom(in, source);
  trainer.disc().LoadFrom(in, source);
  r.GetVec(&s.best.params, 1ull << 32);
  r.GetVec(&trainer.average(), 1ull << 32);
  s.best.val_success = r.Get<double>();
  s.best.iteration = r.Get<int32_t>();
  const int32_t candidates = r.Get<int32_t>();
  if (candidates < 0 || candidates > c.select_top) r.Fail("candidates (" + std::to_string(candidates) + ")");
  s.best.top.assign(candidates, BestIterate::Candidate{});
  for (BestIterate::Candidate& k : s.best.top) {
    k.iteration = r.Get<int32_t>();
    r.GetVec(&k.params, 1ull << 32);
    if (k.params.size() != s.best.params.size()) r.Fail("candidate size");
  }
  r.GetVec(&rows, 1 << 20);
  r.ExpectEnd(kCkptEnd);
  if (s.best.params.size() != static_cast<size_t>(student.NumParams())) r.Fail("best student size");
  if (trainer.average().size() != (c.ema > 0.f ? s.best.params.size() : 0)) r.Fail("weight average size");
  if (rows.empty() || rows.back().iteration >= iterations ||
      rows.back().iteration != static_cast<int>(rows.size()) - 1) {
    r.Fail("iteration rows (" + std::to_string(rows.size()) + " for " + std::to_string(iterations) +
           " iterations)");
  }
  for (const BestIterate::Candidate& k : s.best.top) {
    if (k.iteration < 0 || k.iteration >= static_cast<int>(rows.size())) r.Fail("candidate iteration");
  }
  s.data.current_iteration = rows.back().iteration;
}

}  // namespace critiq
