// Optimisers over a network's accumulated gradients (an Mlp's or a Gru's): Adam and SGD with
// momentum, as torch.optim.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "nn/gru.h"
#include "nn/mlp.h"

namespace critiq {

struct AdamConfig {
  float lr = 1e-3f;      // learning rate (torch's default)
  float beta1 = 0.9f;    // decay of the first-moment estimate
  float beta2 = 0.999f;  // decay of the second-moment estimate
  float eps = 1e-8f;     // added to the bias-corrected sqrt(v), as torch.optim.Adam
};

// Adam with bias correction, step for step the arithmetic of torch.optim.Adam (no weight decay).
class Adam {
 public:
  explicit Adam(const Mlp& net, const AdamConfig& config = {});
  explicit Adam(const Gru& net, const AdamConfig& config = {});

  // One update from net's accumulated gradients (which it leaves as they are).
  void Step(Mlp& net);
  void Step(Gru& net);

  const AdamConfig& config() const { return config_; }
  void set_lr(float lr) { config_.lr = lr; }
  int64_t step_count() const { return step_; }
  const AlignedFloats& m() const { return m_; }
  const AlignedFloats& v() const { return v_; }

  // Moments and step count, for checkpoints: magic "CRQADAM\1", uint32 version, int64 steps,
  // uint64 n, then n float32 m and n float32 v. Errors are one-line std::runtime_error naming source.
  void SaveTo(std::ostream& out) const;
  void LoadFrom(std::istream& in, const std::string& source = "<stream>");

 private:
  template <class Net>
  void StepNet(Net& net);

  AdamConfig config_;
  int64_t step_ = 0;
  AlignedFloats m_;  // (NumParams) first moments, in Mlp::GetParams() order (aligned: mlp.h)
  AlignedFloats v_;  // (NumParams) second moments, same order
};

struct SgdConfig {
  float lr = 1e-2f;      // learning rate
  float momentum = 0.f;  // heavy-ball momentum (torch's dampening 0, no Nesterov)
};

// p -= lr * buf with buf = momentum * buf + g, as torch.optim.SGD.
class Sgd {
 public:
  explicit Sgd(const Mlp& net, const SgdConfig& config = {});
  explicit Sgd(const Gru& net, const SgdConfig& config = {});

  void Step(Mlp& net);
  void Step(Gru& net);

  const SgdConfig& config() const { return config_; }
  void set_lr(float lr) { config_.lr = lr; }
  int64_t step_count() const { return step_; }

 private:
  template <class Net>
  void StepNet(Net& net);

  SgdConfig config_;
  int64_t step_ = 0;
  AlignedFloats velocity_;  // (NumParams) momentum buffer, in Mlp::GetParams() order
};

}  // namespace critiq
