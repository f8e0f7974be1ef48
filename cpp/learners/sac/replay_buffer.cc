// Replay buffer storage, sampling and its checkpoint format.
#include "sac/replay_buffer.h"

#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'R', 'P', 'L', 'Y', '\1'};
constexpr uint32_t kVersion = 3;  // 2: a steps column (version 1 files read as 1-step);
                                  // 3: a context column (older files read as context 0)

}  // namespace

ReplayBuffer::ReplayBuffer(int obs_dim, int act_dim, int64_t capacity)
    : obs_dim_(obs_dim), act_dim_(act_dim), capacity_(capacity) {
  if (obs_dim < 1 || act_dim < 1 || capacity < 1) {
    throw std::invalid_argument("ReplayBuffer: dimensions and capacity must be positive");
  }
  obs_.setZero(obs_dim, capacity);
  act_.setZero(act_dim, capacity);
  reward_.setZero(capacity);
  next_obs_.setZero(obs_dim, capacity);
  terminal_.setZero(capacity);
  steps_.setOnes(capacity);
  context_.setZero(capacity);
}

void ReplayBuffer::Add(const float* obs, const float* act, float reward, const float* next_obs,
                       bool terminal, int steps, int context) {
  std::memcpy(obs_.col(next_).data(), obs, sizeof(float) * obs_dim_);
  std::memcpy(act_.col(next_).data(), act, sizeof(float) * act_dim_);
  reward_[next_] = reward;
  std::memcpy(next_obs_.col(next_).data(), next_obs, sizeof(float) * obs_dim_);
  terminal_[next_] = terminal ? 1.f : 0.f;
  steps_[next_] = static_cast<float>(steps);
  context_[next_] = static_cast<float>(context);
  next_ = (next_ + 1) % capacity_;
  if (size_ < capacity_) ++size_;
}

void ReplayBuffer::Sample(Rng& rng, int batch, TransitionBatch* out) const {
  if (size_ == 0) throw std::logic_error("ReplayBuffer::Sample on an empty buffer");
  // resize() keeps the storage when the shape is unchanged: no allocation after the first call.
  out->obs.resize(obs_dim_, batch);
  out->act.resize(act_dim_, batch);
  out->reward.resize(1, batch);
  out->next_obs.resize(obs_dim_, batch);
  out->terminal.resize(1, batch);
  out->steps.resize(1, batch);
  out->context.resize(1, batch);
  for (int k = 0; k < batch; ++k) {
    const int64_t i = static_cast<int64_t>(rng.Uniform() * static_cast<double>(size_));
    std::memcpy(out->obs.col(k).data(), obs_.col(i).data(), sizeof(float) * obs_dim_);
    std::memcpy(out->act.col(k).data(), act_.col(i).data(), sizeof(float) * act_dim_);
    out->reward(0, k) = reward_[i];
    std::memcpy(out->next_obs.col(k).data(), next_obs_.col(i).data(), sizeof(float) * obs_dim_);
    out->terminal(0, k) = terminal_[i];
    out->steps(0, k) = steps_[i];
    out->context(0, k) = context_[i];
  }
}

void ReplayBuffer::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.PutMagic(kMagic);
  w.Put(kVersion);
  w.Put(static_cast<int32_t>(obs_dim_));
  w.Put(static_cast<int32_t>(act_dim_));
  w.Put(capacity_);
  w.Put(size_);
  w.Put(next_);
  // Only the filled slots: columns [0, size) are contiguous in column-major storage.
  auto cols = [&](const float* p, int rows) { w.PutArray(p, static_cast<size_t>(rows) * size_); };
  cols(obs_.data(), obs_dim_);
  cols(act_.data(), act_dim_);
  cols(reward_.data(), 1);
  cols(next_obs_.data(), obs_dim_);
  cols(terminal_.data(), 1);
  cols(steps_.data(), 1);
  cols(context_.data(), 1);
  w.Check("the replay buffer");
}

void ReplayBuffer::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r(in, "cannot load replay buffer from '" + source + "': ");
  r.ExpectMagic(kMagic, "not a replay buffer");
  const uint32_t version = r.ExpectVersion(kVersion, 1);
  const auto obs_dim = r.Get<int32_t>(), act_dim = r.Get<int32_t>();
  const auto capacity = r.Get<int64_t>(), size = r.Get<int64_t>(), next = r.Get<int64_t>();
  if (obs_dim != obs_dim_ || act_dim != act_dim_ || capacity != capacity_) {
    r.Fail("shape mismatch: the file holds " + std::to_string(obs_dim) + "/" + std::to_string(act_dim) +
           " x " + std::to_string(capacity) + ", this buffer is " + std::to_string(obs_dim_) + "/" +
           std::to_string(act_dim_) + " x " + std::to_string(capacity_));
  }
  if (size < 0 || size > capacity || next < 0 || next >= capacity) r.Fail("corrupt header");
  auto cols = [&](float* p, int rows) { r.GetArray(p, static_cast<size_t>(rows) * size); };
  cols(obs_.data(), obs_dim_);
  cols(act_.data(), act_dim_);
  cols(reward_.data(), 1);
  cols(next_obs_.data(), obs_dim_);
  cols(terminal_.data(), 1);
  if (version >= 2) {
    cols(steps_.data(), 1);
  } else {
    steps_.setOnes();
  }
  if (version >= 3) {
    cols(context_.data(), 1);
  } else {
    context_.setZero();
  }
  size_ = size;
  next_ = next;
}

NStepRing::NStepRing(int n, int obs_dim, int act_dim, float gamma)
    : n_(n), obs_dim_(obs_dim), act_dim_(act_dim), gamma_(gamma) {
  if (n < 1 || obs_dim < 1 || act_dim < 1) {
    throw std::invalid_argument("NStepRing: n and dimensions must be positive");
  }
  obs_.assign(static_cast<size_t>(n) * obs_dim, 0.f);
  act_.assign(static_cast<size_t>(n) * act_dim, 0.f);
  ret_.assign(n, 0.f);
  pow_.assign(n, 1.f);
  k_.assign(n, 0);
}

float* NStepRing::Open(const float* obs) {
  if (count_ == n_) throw std::logic_error("NStepRing::Open: the previous step was not closed");
  const int q = Slot(count_++);
  std::memcpy(&obs_[static_cast<size_t>(q) * obs_dim_], obs, sizeof(float) * obs_dim_);
  ret_[q] = 0.f;
  pow_[q] = 1.f;
  k_[q] = 0;
  return &act_[static_cast<size_t>(q) * act_dim_];
}

void NStepRing::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.Put(static_cast<int32_t>(n_));
  w.Put(static_cast<int32_t>(head_));
  w.Put(static_cast<int32_t>(count_));
  w.PutArray(obs_.data(), obs_.size());
  w.PutArray(act_.data(), act_.size());
  w.PutArray(ret_.data(), ret_.size());
  w.PutArray(pow_.data(), pow_.size());
  w.PutArray(k_.data(), k_.size());
}

void NStepRing::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r(in, "cannot load n-step ring from '" + source + "': ");
  const auto n = r.Get<int32_t>(), head = r.Get<int32_t>(), count = r.Get<int32_t>();
  if (n != n_ || head < 0 || head >= n || count < 0 || count > n) r.Fail("corrupt header");
  head_ = head;
  count_ = count;
  r.GetArray(obs_.data(), obs_.size());
  r.GetArray(act_.data(), act_.size());
  r.GetArray(ret_.data(), ret_.size());
  r.GetArray(pow_.data(), pow_.size());
  r.GetArray(k_.data(), k_.size());
}

}  // namespace critiq
