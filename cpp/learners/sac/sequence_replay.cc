// The recurrent actor's window store: per-lane rings, window draws and the checkpoint format.
#include "sac/sequence_replay.h"

#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'S', 'E', 'Q', '\0', '\1'};
constexpr uint32_t kVersion = 1;

}  // namespace

SequenceReplay::SequenceReplay(int obs_dim, int state_dim, int act_dim, int lanes, int64_t capacity_per_lane)
    : obs_dim_(obs_dim), state_dim_(state_dim), act_dim_(act_dim), capacity_(capacity_per_lane) {
  if (obs_dim < 1 || state_dim < 1 || act_dim < 1 || lanes < 1 || capacity_per_lane < 1) {
    throw std::invalid_argument("SequenceReplay: dimensions, lanes and capacity must be positive");
  }
  rings_.resize(lanes);
  for (Ring& r : rings_) {
    r.obs.setZero(obs_dim, capacity_per_lane);
    r.state.setZero(state_dim, capacity_per_lane);
    r.context.assign(capacity_per_lane, 0);
    r.first.assign(capacity_per_lane, 0);
    r.taken.assign(capacity_per_lane, 0);
    r.act.setZero(act_dim, capacity_per_lane);
    r.reward.assign(capacity_per_lane, 0.f);
    r.terminal.assign(capacity_per_lane, 0);
  }
}

void SequenceReplay::Add(int lane, const float* obs, const float* state, int context, bool first, bool taken,
                         const float* act, float reward, bool terminal) {
  Ring& r = rings_.at(lane);
  std::memcpy(r.obs.col(r.next).data(), obs, sizeof(float) * obs_dim_);
  std::memcpy(r.state.col(r.next).data(), state, sizeof(float) * state_dim_);
  r.context[r.next] = context;
  r.first[r.next] = first ? 1 : 0;
  r.taken[r.next] = taken ? 1 : 0;
  if (act) {
    std::memcpy(r.act.col(r.next).data(), act, sizeof(float) * act_dim_);
  } else {
    r.act.col(r.next).setZero();
  }
  r.reward[r.next] = reward;
  r.terminal[r.next] = terminal ? 1 : 0;
  r.next = (r.next + 1) % capacity_;
  if (r.size < capacity_) ++r.size;
}

int64_t SequenceReplay::size() const {
  int64_t n = 0;
  for (const Ring& r : rings_) n += r.size;
  return n;
}

void SequenceReplay::Sample(Rng& rng, int batch, int burn_in, int train, int lookahead, SequenceBatch* out) const {
  const int64_t total = size();
  if (total == 0) throw std::logic_error("SequenceReplay::Sample on an empty store");
  if (batch < 1 || burn_in < 0 || train < 1 || lookahead < 0) {
    throw std::invalid_argument("SequenceReplay::Sample: bad window");
  }
  const int steps = burn_in + train + lookahead;
  out->steps = steps;
  // resize() keeps the storage when the shape is unchanged: no allocation after the first call.
  out->obs.resize(obs_dim_, int64_t{steps} * batch);
  out->h0.resize(state_dim_, batch);
  out->context.resize(1, int64_t{steps} * batch);
  out->weight.resize(1, int64_t{steps} * batch);
  out->valid.resize(1, int64_t{steps} * batch);
  out->act.resize(act_dim_, int64_t{steps} * batch);
  out->reward.resize(1, int64_t{steps} * batch);
  out->terminal.resize(1, int64_t{steps} * batch);
  for (Eigen::MatrixXf* m : {&out->obs, &out->context, &out->weight, &out->valid, &out->act, &out->reward,
                             &out->terminal}) {
    m->setZero();
  }
  for (int b = 0; b < batch; ++b) {
    int64_t k = 0;
    int lane = 0;
    for (int attempt = 0; attempt < 64; ++attempt) {
      k = static_cast<int64_t>(rng.Uniform() * static_cast<double>(total));
      lane = 0;
      while (k >= rings_[lane].size) k -= rings_[lane++].size;
      const Ring& r = rings_[lane];
      if (r.taken[(r.Oldest(capacity_) + k) % capacity_]) break;
    }
    const Ring& r = rings_[lane];
    const int64_t oldest = r.Oldest(capacity_);
    // k is the step's age from the oldest stored; walk back through its episode for the burn-in.
    int64_t age = k;
    int burn = 0;
    while (burn < burn_in && age > 0 && !r.first[(oldest + age) % capacity_]) {
      --age;
      ++burn;
    }
    const int64_t start = (oldest + age) % capacity_;
    std::memcpy(out->h0.col(b).data(), r.state.col(start).data(), sizeof(float) * state_dim_);
    for (int t = 0; t < burn + train + lookahead; ++t) {
      const int64_t p = (oldest + age + t) % capacity_;
      if (t > 0 && (age + t >= r.size || r.first[p])) break;  // the episode or the data ends
      const int64_t col = int64_t{t} * batch + b;
      std::memcpy(out->obs.col(col).data(), r.obs.col(p).data(), sizeof(float) * obs_dim_);
      out->context(0, col) = static_cast<float>(r.context[p]);
      out->weight(0, col) = t >= burn && t < burn + train && r.taken[p] ? 1.f : 0.f;
      out->valid(0, col) = 1.f;
      std::memcpy(out->act.col(col).data(), r.act.col(p).data(), sizeof(float) * act_dim_);
      out->reward(0, col) = r.reward[p];
      out->terminal(0, col) = r.terminal[p] ? 1.f : 0.f;
    }
  }
}

void SequenceReplay::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.PutMagic(kMagic);
  w.Put(kVersion);
  w.Put(static_cast<int32_t>(obs_dim_));
  w.Put(static_cast<int32_t>(state_dim_));
  w.Put(static_cast<int32_t>(act_dim_));
  w.Put(static_cast<int32_t>(rings_.size()));
  w.Put(capacity_);
  for (const Ring& r : rings_) {
    w.Put(r.size);
    w.Put(r.next);
    // The filled slots are columns [0, size): the ring fills from slot 0 and wraps once full.
    w.PutArray(r.obs.data(), static_cast<size_t>(obs_dim_) * r.size);
    w.PutArray(r.state.data(), static_cast<size_t>(state_dim_) * r.size);
    w.PutArray(r.context.data(), static_cast<size_t>(r.size));
    w.PutArray(r.first.data(), static_cast<size_t>(r.size));
    w.PutArray(r.taken.data(), static_cast<size_t>(r.size));
    w.PutArray(r.act.data(), static_cast<size_t>(act_dim_) * r.size);
    w.PutArray(r.reward.data(), static_cast<size_t>(r.size));
    w.PutArray(r.terminal.data(), static_cast<size_t>(r.size));
  }
  w.Check("the sequence store");
}

void SequenceReplay::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r(in, "cannot load sequence store from '" + source + "': ");
  r.ExpectMagic(kMagic, "not a sequence store");
  r.ExpectVersion(kVersion, kVersion);
  const auto obs_dim = r.Get<int32_t>(), state_dim = r.Get<int32_t>(), act_dim = r.Get<int32_t>();
  const auto lanes = r.Get<int32_t>();
  const auto capacity = r.Get<int64_t>();
  if (obs_dim != obs_dim_ || state_dim != state_dim_ || act_dim != act_dim_ ||
      lanes != static_cast<int32_t>(rings_.size()) || capacity != capacity_) {
    r.Fail("shape mismatch: the file holds " + std::to_string(obs_dim) + "/" + std::to_string(state_dim) + " x " +
           std::to_string(lanes) + " lanes x " + std::to_string(capacity) + ", this store is " +
           std::to_string(obs_dim_) + "/" + std::to_string(state_dim_) + " x " + std::to_string(rings_.size()) +
           " lanes x " + std::to_string(capacity_));
  }
  for (Ring& g : rings_) {
    const auto size = r.Get<int64_t>(), next = r.Get<int64_t>();
    // A ring that is not full has written slots [0, size) and writes `size` next.
    if (size < 0 || size > capacity_ || next < 0 || next >= capacity_ || (size < capacity_ && next != size)) {
      r.Fail("corrupt header");
    }
    r.GetArray(g.obs.data(), static_cast<size_t>(obs_dim_) * size);
    r.GetArray(g.state.data(), static_cast<size_t>(state_dim_) * size);
    r.GetArray(g.context.data(), static_cast<size_t>(size));
    r.GetArray(g.first.data(), static_cast<size_t>(size));
    r.GetArray(g.taken.data(), static_cast<size_t>(size));
    r.GetArray(g.act.data(), static_cast<size_t>(act_dim_) * size);
    r.GetArray(g.reward.data(), static_cast<size_t>(size));
    r.GetArray(g.terminal.data(), static_cast<size_t>(size));
    g.size = size;
    g.next = next;
  }
}

}  // namespace critiq
