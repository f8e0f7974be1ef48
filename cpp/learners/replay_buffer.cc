// Replay buffer storage, sampling and its checkpoint format.
#include "replay_buffer.h"

#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'R', 'P', 'L', 'Y', '\1'};
constexpr uint32_t kVersion = 2;  // 2: a steps column (version 1 files read as 1-step)

[[noreturn]] void LoadError(const std::string& source, const std::string& problem) {
  throw std::runtime_error("cannot load replay buffer from '" + source + "': " + problem);
}

template <typename T>
void Put(std::ostream& out, const T& v) {
  out.write(reinterpret_cast<const char*>(&v), sizeof(T));
}

void ReadExactly(std::istream& in, void* dst, size_t bytes, const std::string& source) {
  in.read(static_cast<char*>(dst), static_cast<std::streamsize>(bytes));
  if (in.gcount() != static_cast<std::streamsize>(bytes)) LoadError(source, "truncated");
}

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
}

void ReplayBuffer::Add(const float* obs, const float* act, float reward, const float* next_obs,
                       bool terminal, int steps) {
  std::memcpy(obs_.col(next_).data(), obs, sizeof(float) * obs_dim_);
  std::memcpy(act_.col(next_).data(), act, sizeof(float) * act_dim_);
  reward_[next_] = reward;
  std::memcpy(next_obs_.col(next_).data(), next_obs, sizeof(float) * obs_dim_);
  terminal_[next_] = terminal ? 1.f : 0.f;
  steps_[next_] = static_cast<float>(steps);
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
  for (int k = 0; k < batch; ++k) {
    const int64_t i = static_cast<int64_t>(rng.Uniform() * static_cast<double>(size_));
    std::memcpy(out->obs.col(k).data(), obs_.col(i).data(), sizeof(float) * obs_dim_);
    std::memcpy(out->act.col(k).data(), act_.col(i).data(), sizeof(float) * act_dim_);
    out->reward(0, k) = reward_[i];
    std::memcpy(out->next_obs.col(k).data(), next_obs_.col(i).data(), sizeof(float) * obs_dim_);
    out->terminal(0, k) = terminal_[i];
    out->steps(0, k) = steps_[i];
  }
}

void ReplayBuffer::SaveTo(std::ostream& out) const {
  out.write(kMagic, sizeof(kMagic));
  Put(out, kVersion);
  Put(out, static_cast<int32_t>(obs_dim_));
  Put(out, static_cast<int32_t>(act_dim_));
  Put(out, capacity_);
  Put(out, size_);
  Put(out, next_);
  // Only the filled slots: columns [0, size) are contiguous in column-major storage.
  auto cols = [&](const float* p, int rows) {
    out.write(reinterpret_cast<const char*>(p), sizeof(float) * rows * size_);
  };
  cols(obs_.data(), obs_dim_);
  cols(act_.data(), act_dim_);
  cols(reward_.data(), 1);
  cols(next_obs_.data(), obs_dim_);
  cols(terminal_.data(), 1);
  cols(steps_.data(), 1);
  if (!out) throw std::runtime_error("cannot write the replay buffer: stream error");
}

void ReplayBuffer::LoadFrom(std::istream& in, const std::string& source) {
  char magic[8];
  in.read(magic, 8);
  const auto got = static_cast<size_t>(in.gcount());
  if (std::memcmp(magic, kMagic, got) != 0) LoadError(source, "bad magic (not a replay buffer)");
  if (got < 8) LoadError(source, "truncated");
  uint32_t version;
  int32_t obs_dim, act_dim;
  int64_t capacity, size, next;
  ReadExactly(in, &version, sizeof(version), source);
  if (version != kVersion && version != 1) LoadError(source, "unsupported version " + std::to_string(version));
  ReadExactly(in, &obs_dim, sizeof(obs_dim), source);
  ReadExactly(in, &act_dim, sizeof(act_dim), source);
  ReadExactly(in, &capacity, sizeof(capacity), source);
  ReadExactly(in, &size, sizeof(size), source);
  ReadExactly(in, &next, sizeof(next), source);
  if (obs_dim != obs_dim_ || act_dim != act_dim_ || capacity != capacity_) {
    LoadError(source, "shape mismatch: the file holds " + std::to_string(obs_dim) + "/" +
                          std::to_string(act_dim) + " x " + std::to_string(capacity) +
                          ", this buffer is " + std::to_string(obs_dim_) + "/" +
                          std::to_string(act_dim_) + " x " + std::to_string(capacity_));
  }
  if (size < 0 || size > capacity || next < 0 || next >= capacity) LoadError(source, "corrupt header");
  auto cols = [&](float* p, int rows) { ReadExactly(in, p, sizeof(float) * rows * size, source); };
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
  Put(out, static_cast<int32_t>(n_));
  Put(out, static_cast<int32_t>(head_));
  Put(out, static_cast<int32_t>(count_));
  out.write(reinterpret_cast<const char*>(obs_.data()), sizeof(float) * obs_.size());
  out.write(reinterpret_cast<const char*>(act_.data()), sizeof(float) * act_.size());
  out.write(reinterpret_cast<const char*>(ret_.data()), sizeof(float) * ret_.size());
  out.write(reinterpret_cast<const char*>(pow_.data()), sizeof(float) * pow_.size());
  out.write(reinterpret_cast<const char*>(k_.data()), sizeof(int32_t) * k_.size());
}

void NStepRing::LoadFrom(std::istream& in, const std::string& source) {
  int32_t n, head, count;
  ReadExactly(in, &n, sizeof(n), source);
  ReadExactly(in, &head, sizeof(head), source);
  ReadExactly(in, &count, sizeof(count), source);
  if (n != n_ || head < 0 || head >= n || count < 0 || count > n) {
    throw std::runtime_error("cannot load n-step ring from '" + source + "': corrupt header");
  }
  head_ = head;
  count_ = count;
  ReadExactly(in, obs_.data(), sizeof(float) * obs_.size(), source);
  ReadExactly(in, act_.data(), sizeof(float) * act_.size(), source);
  ReadExactly(in, ret_.data(), sizeof(float) * ret_.size(), source);
  ReadExactly(in, pow_.data(), sizeof(float) * pow_.size(), source);
  ReadExactly(in, k_.data(), sizeof(int32_t) * k_.size(), source);
}

}  // namespace critiq
