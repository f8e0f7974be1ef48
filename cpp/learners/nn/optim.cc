// Adam and SGD steps over a network's parameter blocks, and Adam's checkpoint format.
#include "nn/optim.h"

#include <cmath>
#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {
namespace {

constexpr char kAdamMagic[8] = {'C', 'R', 'Q', 'A', 'D', 'A', 'M', '\1'};
constexpr uint32_t kAdamVersion = 1;

using ArrayMap = Eigen::Map<Eigen::ArrayXf>;

template <class Net>
void CheckSize(const Net& net, size_t state_size, const char* who) {
  if (static_cast<int64_t>(state_size) != net.NumParams()) {
    throw std::invalid_argument(std::string(who) + ": built for " + std::to_string(state_size) +
                                " parameters, the network " + net.Describe() + " has " +
                                std::to_string(net.NumParams()));
  }
}

}  // namespace

Adam::Adam(const Mlp& net, const AdamConfig& config)
    : config_(config), m_(net.NumParams(), 0.f), v_(net.NumParams(), 0.f) {}
Adam::Adam(const Gru& net, const AdamConfig& config)
    : config_(config), m_(net.NumParams(), 0.f), v_(net.NumParams(), 0.f) {}

void Adam::Step(Mlp& net) { StepNet(net); }
void Adam::Step(Gru& net) { StepNet(net); }

template <class Net>
void Adam::StepNet(Net& net) {
  CheckSize(net, m_.size(), "Adam::Step");
  ++step_;
  // Bias corrections in double, as torch does them in Python floats.
  const double bc1 = 1.0 - std::pow(static_cast<double>(config_.beta1), static_cast<double>(step_));
  const double bc2 = 1.0 - std::pow(static_cast<double>(config_.beta2), static_cast<double>(step_));
  const float step_size = static_cast<float>(config_.lr / bc1);
  const float bc2_sqrt = static_cast<float>(std::sqrt(bc2));
  const float b1 = config_.beta1, b2 = config_.beta2, eps = config_.eps;
  int64_t offset = 0;
  for (int i = 0; i < net.num_param_blocks(); ++i) {
    const ParamBlock blk = net.param_block(i);
    ArrayMap p(blk.param, blk.size);
    ArrayMap g(blk.grad, blk.size);
    ArrayMap m(m_.data() + offset, blk.size);
    ArrayMap v(v_.data() + offset, blk.size);
    // torch: exp_avg.lerp_(g, 1-b1); exp_avg_sq.mul_(b2).addcmul_(g, g, 1-b2);
    // param.addcdiv_(exp_avg, exp_avg_sq.sqrt() / sqrt(bc2) + eps, -lr/bc1).
    m += (1.f - b1) * (g - m);
    v = b2 * v + (1.f - b2) * g.square();
    p -= step_size * (m / (v.sqrt() / bc2_sqrt + eps));
    offset += blk.size;
  }
}

void Adam::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.PutMagic(kAdamMagic);
  w.Put(kAdamVersion);
  w.Put(step_);
  w.Put(static_cast<uint64_t>(m_.size()));
  w.PutArray(m_.data(), m_.size());
  w.PutArray(v_.data(), v_.size());
  w.Check("Adam state");
}

void Adam::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r(in, "cannot load Adam state from '" + source + "': ");
  r.ExpectMagic(kAdamMagic, "not a critiq Adam state");
  r.ExpectVersion(kAdamVersion, kAdamVersion);
  const auto step = r.Get<int64_t>();
  const auto n = r.Get<uint64_t>();
  if (n != m_.size()) {
    r.Fail("shape mismatch: the state holds " + std::to_string(n) + " parameters, this optimiser " +
           std::to_string(m_.size()));
  }
  // Read into copies so that a truncated state leaves this optimiser as it was.
  AlignedFloats m(n), v(n);
  r.GetArray(m.data(), n);
  r.GetArray(v.data(), n);
  step_ = step;
  m_ = std::move(m);
  v_ = std::move(v);
}

Sgd::Sgd(const Mlp& net, const SgdConfig& config)
    : config_(config), velocity_(config.momentum != 0.f ? net.NumParams() : 0, 0.f) {}
Sgd::Sgd(const Gru& net, const SgdConfig& config)
    : config_(config), velocity_(config.momentum != 0.f ? net.NumParams() : 0, 0.f) {}

void Sgd::Step(Mlp& net) { StepNet(net); }
void Sgd::Step(Gru& net) { StepNet(net); }

template <class Net>
void Sgd::StepNet(Net& net) {
  const bool momentum = config_.momentum != 0.f;
  if (momentum) CheckSize(net, velocity_.size(), "Sgd::Step");
  ++step_;
  const float lr = config_.lr, mu = config_.momentum;
  int64_t offset = 0;
  for (int i = 0; i < net.num_param_blocks(); ++i) {
    const ParamBlock blk = net.param_block(i);
    ArrayMap p(blk.param, blk.size);
    ArrayMap g(blk.grad, blk.size);
    if (momentum) {
      ArrayMap buf(velocity_.data() + offset, blk.size);
      buf = mu * buf + g;
      p -= lr * buf;
    } else {
      p -= lr * g;
    }
    offset += blk.size;
  }
}

}  // namespace critiq
