// Multilayer perceptron on Eigen (float): explicit Forward/Backward over visible caches, seeded
// PyTorch-style init, losses with gradients, and a versioned binary weight format.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "core/enum_names.h"
#include "rng.h"

namespace critiq {

// Activation codes are stored in weight files: never renumber.
enum class Activation : uint32_t { kNone = 0, kRelu = 1, kTanh = 2 };
CRITIQ_ENUM_NAMES(Activation, {Activation::kNone, "none"}, {Activation::kRelu, "relu"},
                  {Activation::kTanh, "tanh"});

// ReLU's backward: dz = dy where z > 0, else 0 (vectorised; dz is resized).
void ReluBackward(const Eigen::MatrixXf& z, const Eigen::MatrixXf& dy, Eigen::MatrixXf* dz);

// "none", "relu", "tanh"; ParseActivation throws std::invalid_argument on anything else.
const char* ActivationName(Activation act);
Activation ParseActivation(const std::string& name);

// ---- Layers. Batches are column-major: (features, batch), one sample per column. ----

// Dense: y = w x + b.  w (out, in), b (out), x (in, batch), y (out, batch).
void DenseForward(const Eigen::MatrixXf& w, const Eigen::VectorXf& b, const Eigen::MatrixXf& x,
                  Eigen::MatrixXf* y);
// Accumulates dw += dy x^T (out, in) and db += dy 1 (out); writes dx = w^T dy (in, batch) unless
// dx is null.
void DenseBackward(const Eigen::MatrixXf& w, const Eigen::MatrixXf& x, const Eigen::MatrixXf& dy,
                   Eigen::MatrixXf* dw, Eigen::VectorXf* db, Eigen::MatrixXf* dx);
// out = w^T dy (in, batch), the input gradient of a dense layer; with relu_mask (in, batch), the
// elements where relu_mask <= 0 are 0 (ReLU's backward through the layer below, whose z it is).
void TransposeTimes(const Eigen::MatrixXf& w, const Eigen::MatrixXf& dy, Eigen::MatrixXf* out,
                    const Eigen::MatrixXf* relu_mask = nullptr);
// Elementwise y = act(z); z and y have the same shape.
void ActivationForward(Activation act, const Eigen::MatrixXf& z, Eigen::MatrixXf* y);
// dz = dy * act'(z), using the forward caches z and y = act(z) (tanh' = 1 - y^2, relu' = [z > 0]).
void ActivationBackward(Activation act, const Eigen::MatrixXf& z, const Eigen::MatrixXf& y,
                        const Eigen::MatrixXf& dy, Eigen::MatrixXf* dz);

// ---- Losses: each returns the loss and writes d loss / d input (same shape as the input). ----

// Mean over all elements of (pred - target)^2, as torch.nn.MSELoss().
float MseLoss(const Eigen::MatrixXf& pred, const Eigen::MatrixXf& target, Eigen::MatrixXf* dpred);
// Welsch (correntropy) loss per column (sample): scale^2 (1 - exp(-|pred - target|^2 / scale^2)),
// summed over the columns and divided by pred.size(), so that it tends to MseLoss as scale grows.
// Its gradient is MseLoss's weighted by exp(-|r|^2 / scale^2) per sample: a label far from the
// prediction pulls little, so where the labels of one input conflict the fit settles on one
// of them (a mode) instead of their mean. scale > 0.
float WelschLoss(const Eigen::MatrixXf& pred, const Eigen::MatrixXf& target, float scale,
                 Eigen::MatrixXf* dpred);
// Binary cross-entropy on logits, targets in [0, 1], computed as max(x,0) - x t + log1p(exp(-|x|))
// so that no logit overflows. Mean over all elements, as torch.nn.BCEWithLogitsLoss(); for a
// discriminator's (1, batch) logits that is the mean over the batch.
float BceWithLogitsLoss(const Eigen::MatrixXf& logits, const Eigen::MatrixXf& target,
                        Eigen::MatrixXf* dlogits);

// One dense layer, its activation, its gradients and the caches of the last Forward/Backward.
struct DenseLayer {
  Activation act = Activation::kNone;
  Eigen::MatrixXf w;   // (out, in)
  Eigen::VectorXf b;   // (out)
  Eigen::MatrixXf dw;  // (out, in) accumulated d loss / d w
  Eigen::VectorXf db;  // (out) accumulated d loss / d b
  Eigen::MatrixXf z;   // (out, batch) pre-activation w x + b
  Eigen::MatrixXf y;   // (out, batch) output act(z)
  Eigen::MatrixXf dz;  // (out, batch) d loss / d z (unused when act is kNone: dz is dy itself)
  Eigen::MatrixXf dx;  // (in, batch) d loss / d input of this layer

  int in_dim() const { return static_cast<int>(w.cols()); }
  int out_dim() const { return static_cast<int>(w.rows()); }
};

// Where a buffer lies must not change a number. Eigen computes the elements of a destination
// before its first vector-aligned address (and after its last whole vector) in scalar code,
// whose rounding can differ from the vector body's by an ulp (FMA contraction, the fast tanh and
// logistic): so a result would depend on the heap's layout, which moves with a run folder's
// path and with a resume. The single-sample paths therefore compute in scratch used from its
// first 64-byte boundary on (AlignedScratch), where every address is fixed by the shapes alone,
// and copy their results out; optimiser state lives in AlignedFloats.
constexpr int kAlignSlack = 16;  // floats of scratch room for the boundary
inline float* AlignedScratch(std::vector<float>* buf, size_t n) {
  if (buf->size() < n + kAlignSlack) buf->resize(n + kAlignSlack);
  const auto p = reinterpret_cast<uintptr_t>(buf->data());
  return buf->data() + ((64 - p % 64) % 64) / sizeof(float);
}
using AlignedFloats = std::vector<float, Eigen::aligned_allocator<float>>;

// Scratch for Mlp::Infer: two activation buffers of the widest layer (and kAlignSlack). One per
// thread.
struct InferWorkspace {
  std::vector<float> a;  // (max width + kAlignSlack)
  std::vector<float> b;  // (max width + kAlignSlack)
};

// A raw view of one parameter tensor and its gradient, for optimisers.
struct ParamBlock {
  float* param;
  float* grad;
  int64_t size;
};

class Mlp {
 public:
  Mlp() = default;
  // sizes = {in, hidden..., out}, at least two entries. Weights are zero until Init().
  Mlp(const std::vector<int>& sizes, Activation hidden, Activation output);
  // As above, then Init(rng).
  Mlp(const std::vector<int>& sizes, Activation hidden, Activation output, Rng& rng);

  // PyTorch's nn.Linear default: w and b ~ U(-1/sqrt(in), 1/sqrt(in)), layer by layer, w in
  // storage (column-major) order then b. Zeroes the gradients.
  void Init(Rng& rng);

  // x (in, batch) -> output (out, batch). Keeps the caches; reuses them when the batch is unchanged.
  const Eigen::MatrixXf& Forward(const Eigen::MatrixXf& x);
  // dy (out, batch) of the last Forward -> dx (in, batch). Adds into the parameter gradients.
  const Eigen::MatrixXf& Backward(const Eigen::MatrixXf& dy);
  // Backward for the parameter gradients only: d loss / d input is not formed (layer 0's dx is
  // left as it was).
  void BackwardParams(const Eigen::MatrixXf& dy);
  void ZeroGrad();

  // Single sample x (in) -> y (out), without allocating once ws has MakeWorkspace()'s size (a
  // smaller one grows); safe from many threads on a const Mlp, each with its own workspace.
  // The layers compute in the workspace's aligned scratch (AlignedScratch) and y gets a copy.
  void Infer(const float* x, float* y, InferWorkspace* ws) const;
  InferWorkspace MakeWorkspace() const;

  // Caches of the last Forward: layer i's input is layer i-1's y (the copied x for i = 0).
  const Eigen::MatrixXf& layer_input(int i) const { return i == 0 ? input_ : layers_[i - 1].y; }
  const Eigen::MatrixXf& output() const { return layers_.back().y; }

  int num_layers() const { return static_cast<int>(layers_.size()); }
  const DenseLayer& layer(int i) const { return layers_[i]; }
  DenseLayer& layer(int i) { return layers_[i]; }
  const std::vector<int>& sizes() const { return sizes_; }
  int input_dim() const { return sizes_.front(); }
  int output_dim() const { return sizes_.back(); }
  Activation hidden_activation() const { return hidden_; }
  Activation output_activation() const { return output_; }
  bool SameArchitecture(const Mlp& other) const;
  // e.g. "32-64-64-8 relu/tanh".
  std::string Describe() const;

  // Parameters: 2 blocks per layer (w, then b); flattened in the same order.
  int64_t NumParams() const;
  int num_param_blocks() const { return 2 * num_layers(); }
  ParamBlock param_block(int i);
  std::vector<float> GetParams() const;
  void SetParams(const std::vector<float>& params);  // size must be NumParams()
  std::vector<float> GetGrads() const;

  // Weights only (not gradients or caches); the architectures must match.
  void CopyFrom(const Mlp& source);
  // this = (1 - tau) this + tau source, the soft target update of SAC.
  void PolyakUpdate(const Mlp& source, float tau);

  // Binary format: magic "CRQMLP\0\1", uint32 version, uint32 number of sizes, uint32 sizes,
  // uint32 hidden and output activation codes, uint64 number of parameters, then float32 params
  // in GetParams() order (all little-endian). Load errors are one-line std::runtime_error that
  // name `source` (the path for files).
  void Save(const std::string& path) const;  // atomic: temporary file and rename
  void SaveTo(std::ostream& out) const;
  static Mlp Load(const std::string& path);  // any architecture
  static Mlp LoadFrom(std::istream& in, const std::string& source = "<stream>");
  // Into this network's architecture; a different one in the file is a "shape mismatch" error.
  void LoadWeights(const std::string& path);
  void LoadWeightsFrom(std::istream& in, const std::string& source = "<stream>");

 private:
  int MaxWidth() const;  // the widest of sizes_
  void CheckSame(const Mlp& other, const char* what) const;
  void BackwardImpl(const Eigen::MatrixXf& dy, bool input_grad);

  std::vector<int> sizes_;
  Activation hidden_ = Activation::kRelu;
  Activation output_ = Activation::kNone;
  std::vector<DenseLayer> layers_;
  Eigen::MatrixXf input_;  // (in, batch) copy of the last Forward's x, needed for dw of layer 0
};

}  // namespace critiq
