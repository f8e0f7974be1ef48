// Replay buffer storage, sampling and its checkpoint format.
#include "replay_buffer.h"

#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'R', 'P', 'L', 'Y', '\1'};
constexpr uint32_t kVersion = 1;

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
}

void ReplayBuffer::Add(const float* obs, const float* act, float reward, const float* next_obs,
                       bool terminal) {
  std::memcpy(obs_.col(next_).data(), obs, sizeof(float) * obs_dim_);
  std::memcpy(act_.col(next_).data(), act, sizeof(float) * act_dim_);
  reward_[next_] = reward;
  std::memcpy(next_obs_.col(next_).data(), next_obs, sizeof(float) * obs_dim_);
  terminal_[next_] = terminal ? 1.f : 0.f;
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
  for (int k = 0; k < batch; ++k) {
    const int64_t i = static_cast<int64_t>(rng.Uniform() * static_cast<double>(size_));
    std::memcpy(out->obs.col(k).data(), obs_.col(i).data(), sizeof(float) * obs_dim_);
    std::memcpy(out->act.col(k).data(), act_.col(i).data(), sizeof(float) * act_dim_);
    out->reward(0, k) = reward_[i];
    std::memcpy(out->next_obs.col(k).data(), next_obs_.col(i).data(), sizeof(float) * obs_dim_);
    out->terminal(0, k) = terminal_[i];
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
  if (version != kVersion) LoadError(source, "unsupported version " + std::to_string(version));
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
  size_ = size;
  next_ = next;
}

}  // namespace critiq
