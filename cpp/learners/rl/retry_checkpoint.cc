// The checkpoint payload: config, counters, normaliser, agent, replay buffer, generators, lanes,
// banks, the best round so far and the rows, then an end marker.
#include "rl/retry_checkpoint.h"

#include <algorithm>
#include <sstream>

#include "io/binary_io.h"
#include "rl/round_book.h"
#include "tasks.h"

namespace critiq {
namespace {

constexpr Magic kCkptEnd = {'C', 'R', 'Q', 'E', 'N', 'D', '\0', '\1'};

void PutBank(BinaryWriter& w, const StateBank& b) {
  w.Put(b.offered);
  w.Put(static_cast<uint64_t>(b.items.size()));
  for (const auto& s : b.items) PutSnapshot(w, s);
}
void GetBank(BinaryReader& r, StateBank* b) {
  b->offered = r.Get<int64_t>();
  const auto n = r.Get<uint64_t>();
  if (n > static_cast<uint64_t>(b->capacity)) r.Fail("a bank of " + std::to_string(n) + " states");
  b->items.resize(n);
  for (auto& s : b->items) GetSnapshot(r, &s);
  b->Recount();
}

}  // namespace

RunState NewRunState(const RetryConfig& c, const EnvOptions& eo, int obs_dim, int act_dim, int num_options) {
  RunState s;
  Rng init_rng = Rng::Stream(c.seed, 0x1417);
  // Memory gru: the actor's GRU reads the features (the observation without its trailing flags).
  const bool gru = c.memory == Memory::kGru;
  ActorMemory memory{gru ? obs_dim - num_options : 0, gru ? c.gru_hidden : 0};
  if (gru) memory.chrono = c.gru_chrono == -1 ? MakeEnv(c.task, eo)->horizon() : c.gru_chrono;
  s.agent = std::make_unique<SacAgent>(obs_dim, act_dim, c.sac, init_rng, c.critic_context ? num_options : 0, memory);
  s.buffer = ReplayBuffer(obs_dim, act_dim, c.buffer);
  if (gru) {
    s.seqs = SequenceReplay(obs_dim, memory.hidden, act_dim, c.lanes, std::max<int64_t>(1, c.seq_buffer / c.lanes));
    s.bank.histories_kept = s.student.histories_kept = true;
  }
  s.norm = Normalizer::Identity(obs_dim);
  s.update_rng = Rng::Stream(c.seed, 0x0DA7E);
  s.bank_rng = Rng::Stream(c.seed, 0xBA4C);
  s.bank.capacity = c.bank_size;
  s.bank.reservoir = c.bank_replace == BankReplace::kReservoir;
  s.student.capacity = c.student_states;
  s.student.reservoir = false;
  s.lanes.resize(c.lanes);
  for (int i = 0; i < c.lanes; ++i) {
    Lane& l = s.lanes[i];
    l.env = MakeEnv(c.task, eo);
    l.rng = Rng::Stream(c.seed, 0x1A0E0000ull + i);
    l.ws = s.agent->actor().MakeWorkspace();
    l.ring = NStepRing(c.n_step, obs_dim, act_dim, c.sac.gamma);
    l.x.resize(obs_dim);
    l.head.resize(2 * act_dim);
    if (gru) l.h.setZero(memory.hidden);
  }
  return s;
}

std::string CheckpointPayload(const RetryConfig& c, const RunState& s, double elapsed_s) {
  std::ostringstream out(std::ios::binary);
  BinaryWriter w(out);
  w.PutString(ToJson(c).dump());
  w.Put(static_cast<int32_t>(s.rounds_done));
  w.Put(s.env_steps);
  w.Put(s.teacher_env_steps);
  w.Put(s.nonfinite_transitions);
  w.Put(elapsed_s);
  w.Put(s.train_time_s);
  w.Put(static_cast<uint8_t>(s.norm_fitted));
  s.norm.Put(w);
  s.agent->SaveTo(out);
  s.buffer.SaveTo(out);
  w.Put(s.update_rng.GetState());
  w.Put(s.bank_rng.GetState());
  w.Put(static_cast<uint32_t>(s.lanes.size()));
  EnvSnapshot snap;
  for (const Lane& l : s.lanes) {
    w.Put(l.rng.GetState());
    w.Put(static_cast<uint8_t>(l.in_episode));
    w.Put(static_cast<uint8_t>(l.from_bank));
    w.Put(static_cast<int32_t>(l.start_tried));
    w.Put(l.ep_return);
    w.Put(static_cast<int32_t>(l.ep_length));
    l.ring.SaveTo(out);
    l.env->Save(&snap);
    PutSnapshot(w, snap);
  }
  PutBank(w, s.bank);
  PutBank(w, s.student);
  w.Put(s.best_success);
  w.Put(s.best_return);
  w.Put(static_cast<int32_t>(s.best_round));
  w.PutVec(s.best_params);
  w.PutVec(s.rows);
  w.Put(static_cast<uint8_t>(s.round.active));
  if (s.round.active) {
    w.Put(s.round.row);
    w.Put(s.round.sums);
    w.Put(s.round.remaining);
    w.Put(s.round.pending);
    w.Put(s.round.skipped_before);
  }
  std::vector<int32_t> bursts;
  for (const Lane& l : s.lanes) bursts.push_back(l.burst_left);
  w.PutVec(bursts);
  // Hindsight's episodes so far: a lane count (0 without hindsight), then each lane's.
  const bool hindsight = !s.lanes.empty() && !s.lanes[0].hs_done.empty();
  w.Put(static_cast<uint32_t>(hindsight ? s.lanes.size() : 0));
  for (size_t i = 0; hindsight && i < s.lanes.size(); ++i) {
    const Lane& l = s.lanes[i];
    w.PutVec(l.hs_obs);
    w.PutVec(l.hs_act);
    w.PutVec(l.hs_reward);
    w.PutVec(l.hs_done);
  }
  // A recurrent actor's: the window store, each lane's state and history, the banks' histories.
  const bool recurrent = s.agent->recurrent();
  w.Put(static_cast<uint8_t>(recurrent));
  if (recurrent) {
    s.seqs.SaveTo(out);
    for (const Lane& l : s.lanes) {
      w.PutVec(std::vector<float>(l.h.data(), l.h.data() + l.h.size()));
      w.PutVec(l.history);
    }
    for (const StateBank* b : {&s.bank, &s.student}) {
      for (const History& h : b->histories) w.PutVec(h);
    }
  }
  w.PutMagic(kCkptEnd);
  w.Check("the checkpoint");
  return out.str();
}

std::string ReadCheckpointPayload(const std::string& path) {
  FramedPayload f = ReadFramedFileVersions(path, kRetryCheckpointMagic, 2, kRetryCheckpointVersion, "checkpoint");
  if (f.version == 2 && f.payload.size() >= sizeof(Magic)) {
    // A version-2 payload is a version-3 one stopped at a round boundary: insert its "no round
    // in progress" byte before the end marker.
    f.payload.insert(f.payload.size() - sizeof(Magic), 1, '\0');
  }
  if (f.version <= 3 && f.payload.size() >= sizeof(Magic)) {
    // Versions 2 and 3 had no random bursts: an empty burst list (a uint64 0) before the end.
    f.payload.insert(f.payload.size() - sizeof(Magic), sizeof(uint64_t), '\0');
  }
  if (f.version <= 4 && f.payload.size() >= sizeof(Magic)) {
    // Versions 2 to 4 had no hindsight: a lane count of 0 before the end.
    f.payload.insert(f.payload.size() - sizeof(Magic), sizeof(uint32_t), '\0');
  }
  if (f.version <= 5 && f.payload.size() >= sizeof(Magic)) {
    // Versions 2 to 5 had no recurrent actor: a 0 byte before the end.
    f.payload.insert(f.payload.size() - sizeof(Magic), 1, '\0');
  }
  return std::move(f.payload);
}

RetryConfig ConfigFromPayload(const std::string& payload, const std::string& source) {
  return ConfigAtPayloadStart(payload, source, RetryConfigFromJson);
}

void LoadState(const std::string& payload, const std::string& source, RunState* s) {
  std::istringstream in(payload, std::ios::binary);
  BinaryReader r = CheckpointPayloadReader(in, source);
  r.set_truncated_message("unexpected end");
  r.GetString(1 << 20);  // the config, read before the state was built
  s->rounds_done = r.Get<int32_t>();
  s->env_steps = r.Get<int64_t>();
  s->teacher_env_steps = r.Get<int64_t>();
  s->nonfinite_transitions = r.Get<int64_t>();
  s->elapsed_s = r.Get<double>();
  s->train_time_s = r.Get<double>();
  s->norm_fitted = r.Get<uint8_t>() != 0;
  s->norm.Get(r, static_cast<int>(s->norm.mean.size()));
  s->agent->LoadFrom(in, source);
  s->buffer.LoadFrom(in, source);
  s->update_rng.SetState(r.Get<Rng::State>());
  s->bank_rng.SetState(r.Get<Rng::State>());
  if (r.Get<uint32_t>() != s->lanes.size()) r.Fail("lane count");
  EnvSnapshot snap;
  for (Lane& l : s->lanes) {
    l.rng.SetState(r.Get<Rng::State>());
    l.in_episode = r.Get<uint8_t>() != 0;
    l.from_bank = r.Get<uint8_t>() != 0;
    l.start_tried = r.Get<int32_t>();
    l.ep_return = r.Get<double>();
    l.ep_length = r.Get<int32_t>();
    l.ring.LoadFrom(in, source);
    GetSnapshot(r, &snap);
    l.env->Restore(snap);
  }
  GetBank(r, &s->bank);
  GetBank(r, &s->student);
  s->best_success = r.Get<double>();
  s->best_return = r.Get<double>();
  s->best_round = r.Get<int32_t>();
  r.GetVec(&s->best_params, 1ull << 32);
  r.GetVec(&s->rows, 1 << 20);
  s->round = RoundProgress();
  s->round.active = r.Get<uint8_t>() != 0;
  if (s->round.active) {
    s->round.row = r.Get<RetryRow>();
    s->round.sums = r.Get<RoundSums>();
    s->round.remaining = r.Get<int64_t>();
    s->round.pending = r.Get<int64_t>();
    s->round.skipped_before = r.Get<int64_t>();
    const RetryRow& row = s->round.row;
    if (row.round != s->rounds_done + 1 || s->round.remaining <= 0 || s->round.pending < 0) {
      r.Fail("the round in progress (round " + std::to_string(row.round) + " after " +
             std::to_string(s->rounds_done) + " done, " + std::to_string(s->round.remaining) + " steps left)");
    }
  }
  std::vector<int32_t> bursts;
  r.GetVec(&bursts, 1 << 20);
  if (!bursts.empty() && bursts.size() != s->lanes.size()) r.Fail("burst count");
  for (size_t i = 0; i < s->lanes.size(); ++i) s->lanes[i].burst_left = bursts.empty() ? 0 : bursts[i];
  const auto hindsight_lanes = r.Get<uint32_t>();
  if (hindsight_lanes != 0 && hindsight_lanes != s->lanes.size()) r.Fail("hindsight lane count");
  for (uint32_t i = 0; i < hindsight_lanes; ++i) {
    Lane& l = s->lanes[i];
    r.GetVec(&l.hs_obs, 1ull << 30);
    r.GetVec(&l.hs_act, 1ull << 30);
    r.GetVec(&l.hs_reward, 1ull << 28);
    r.GetVec(&l.hs_done, 1 << 10);
    const size_t n = l.hs_reward.size();
    if (l.hs_done.size() != static_cast<size_t>(l.env->num_options()) ||
        l.hs_obs.size() != n * static_cast<size_t>(l.env->teacher_obs_dim()) ||
        l.hs_act.size() != n * static_cast<size_t>(l.env->action_dim())) {
      r.Fail("hindsight episode of lane " + std::to_string(i));
    }
  }
  const bool recurrent = r.Get<uint8_t>() != 0;
  if (recurrent != s->agent->recurrent()) {
    r.Fail(recurrent ? "a recurrent actor's state, for a config without one" : "no recurrent actor's state");
  }
  if (recurrent) {
    s->seqs.LoadFrom(in, source);
    const size_t hd = s->agent->memory().hidden, f = s->agent->memory().features;
    std::vector<float> h;
    for (Lane& l : s->lanes) {
      r.GetVec(&h, 1 << 20);
      r.GetVec(&l.history, 1ull << 32);
      if (h.size() != hd || l.history.size() % f != 0) r.Fail("a lane's recurrent state");
      l.h = Eigen::Map<const Eigen::VectorXf>(h.data(), static_cast<Eigen::Index>(hd));
    }
    for (StateBank* b : {&s->bank, &s->student}) {
      b->histories.resize(b->items.size());
      for (History& bh : b->histories) {
        r.GetVec(&bh, 1ull << 32);
        if (bh.size() % f != 0) r.Fail("a bank state's history");
      }
    }
  }
  r.ExpectEnd(kCkptEnd);
  if (s->best_params.size() != ActorParams(*s->agent).size()) r.Fail("best actor size");
}

}  // namespace critiq
