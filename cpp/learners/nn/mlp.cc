// The Mlp network and its binary weight format (activations and losses: activations.cc).
#include "nn/mlp.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <istream>
#include <ostream>
#include <sstream>
#include <stdexcept>

#include "io/binary_io.h"
#include "nn/dense_kernels.h"

#if defined(__SSE2__)
#include <immintrin.h>
#endif

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'M', 'L', 'P', '\0', '\1'};
constexpr uint32_t kVersion = 1;
// Bounds that only a corrupt header exceeds; they keep a bad file from asking for terabytes.
constexpr uint32_t kMaxSizes = 64;
constexpr uint32_t kMaxWidth = 1u << 20;

[[noreturn]] void LoadError(const std::string& source, const std::string& problem) {
  throw std::runtime_error("cannot load MLP from '" + source + "': " + problem);
}

int64_t CountParams(const std::vector<int>& sizes) {
  int64_t n = 0;
  for (size_t i = 0; i + 1 < sizes.size(); ++i) n += int64_t{sizes[i + 1]} * (sizes[i] + 1);
  return n;
}

// What a weight file says about the network it holds.
struct Header {
  std::vector<int> sizes;
  Activation hidden;
  Activation output;
  uint64_t num_params;
};

std::string DescribeArch(const std::vector<int>& sizes, Activation hidden, Activation output) {
  std::string s;
  for (size_t i = 0; i < sizes.size(); ++i) s += (i ? "-" : "") + std::to_string(sizes[i]);
  return s + " " + ActivationName(hidden) + "/" + ActivationName(output);
}

Activation ReadActivation(BinaryReader& r) {
  const auto code = r.Get<uint32_t>();
  if (code > static_cast<uint32_t>(Activation::kTanh)) {
    r.Fail("corrupt header: unknown activation code " + std::to_string(code));
  }
  return static_cast<Activation>(code);
}

BinaryReader MlpReader(std::istream& in, const std::string& source) {
  return BinaryReader(in, "cannot load MLP from '" + source + "': ");
}

Header ReadHeader(BinaryReader& r) {
  r.ExpectMagic(kMagic, "not a critiq MLP file");
  r.ExpectVersion(kVersion, kVersion);
  const auto num_sizes = r.Get<uint32_t>();
  if (num_sizes < 2 || num_sizes > kMaxSizes) {
    r.Fail("corrupt header: " + std::to_string(num_sizes) + " layer sizes");
  }
  Header h;
  for (uint32_t i = 0; i < num_sizes; ++i) {
    const auto size = r.Get<uint32_t>();
    if (size < 1 || size > kMaxWidth) r.Fail("corrupt header: layer size " + std::to_string(size));
    h.sizes.push_back(static_cast<int>(size));
  }
  h.hidden = ReadActivation(r);
  h.output = ReadActivation(r);
  h.num_params = r.Get<uint64_t>();
  if (h.num_params != static_cast<uint64_t>(CountParams(h.sizes))) {
    r.Fail("corrupt header: " + std::to_string(h.num_params) + " parameters, but the sizes need " +
           std::to_string(CountParams(h.sizes)));
  }
  // Nothing is allocated for more parameters than the file still holds.
  if (h.num_params > r.Remaining() / sizeof(float)) {
    r.Fail("truncated: the header promises " + std::to_string(h.num_params) + " parameters, " +
           std::to_string(r.Remaining()) + " bytes are left");
  }
  return h;
}

std::vector<float> ReadParams(BinaryReader& r, const Header& h) {
  std::vector<float> params(h.num_params);
  r.GetArray(params.data(), params.size());
  for (float v : params) {
    if (!std::isfinite(v)) r.Fail("non-finite parameter (a diverged network?)");
  }
  return params;
}

// Opens `path` for reading, or says why not.
std::ifstream OpenForLoad(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) LoadError(path, "no such file");
  std::ifstream in(path, std::ios::binary);
  if (!in) LoadError(path, "cannot open for reading");
  return in;
}

void CheckAtEnd(std::istream& in, const std::string& source) {
  MlpReader(in, source).ExpectEof("the weights");
}

}  // namespace


namespace {

// The kernels pay off from 16 output rows (one vector); narrower products stay with Eigen.
bool UseKernels(Eigen::Index rows) { return dense::kFastDense && rows >= 16; }

// C (m, n) = A (m, k) B with B's element (kk, j) at b[kk * b_row + j * b_col]; A and C are
// dense column-major matrices of m rows (every product of a layer is one).
dense::Product ProductOf(int64_t m, int64_t n, int64_t k, const float* a, const float* b, int64_t b_row,
                         int64_t b_col, float* c) {
  dense::Product p;
  p.m = static_cast<int>(m);
  p.n = static_cast<int>(n);
  p.k = static_cast<int>(k);
  p.a = a;
  p.lda = m;
  p.b = b;
  p.b_row = b_row;
  p.b_col = b_col;
  p.c = c;
  p.ldc = m;
  return p;
}

// y (out, batch) = w x + b, and relu_out = max(y, 0) unless null, in one kernel pass.
void KernelDenseForward(const Eigen::MatrixXf& w, const Eigen::VectorXf& b, const Eigen::MatrixXf& x,
                        Eigen::MatrixXf* y, Eigen::MatrixXf* relu_out) {
  y->resize(w.rows(), x.cols());
  dense::Product p = ProductOf(w.rows(), x.cols(), w.cols(), w.data(), x.data(), 1, x.rows(), y->data());
  p.bias = b.data();
  if (relu_out) {
    relu_out->resize(y->rows(), y->cols());
    p.relu_out = relu_out->data();
  }
  dense::Multiply(p);
}

}  // namespace

void TransposeTimes(const Eigen::MatrixXf& w, const Eigen::MatrixXf& dy, Eigen::MatrixXf* out,
                    const Eigen::MatrixXf* relu_mask) {
  if (!UseKernels(w.cols())) {
    out->noalias() = w.transpose() * dy;
    if (relu_mask) ReluBackward(*relu_mask, *out, out);
    return;
  }
  // w^T, column-major, in a per-thread buffer that only grows (no allocation once warm).
  thread_local std::vector<float> wt;
  const Eigen::Index in = w.cols(), o = w.rows();
  if (static_cast<Eigen::Index>(wt.size()) < in * o) wt.resize(in * o);
  Eigen::Map<Eigen::MatrixXf>(wt.data(), in, o) = w.transpose();
  out->resize(in, dy.cols());
  dense::Product p = ProductOf(in, dy.cols(), o, wt.data(), dy.data(), 1, dy.rows(), out->data());
  if (relu_mask) p.relu_mask = relu_mask->data();
  dense::Multiply(p);
}

void DenseForward(const Eigen::MatrixXf& w, const Eigen::VectorXf& b, const Eigen::MatrixXf& x,
                  Eigen::MatrixXf* y) {
  if (UseKernels(w.rows())) {
    KernelDenseForward(w, b, x, y, nullptr);
    return;
  }
  y->noalias() = w * x;
  // Column by column: Eigen 3.4 leaves colwise() += b scalar, which was 11% of a SAC update.
  if (y->rows() == 1) {
    y->array() += b[0];
  } else {
    for (Eigen::Index j = 0; j < y->cols(); ++j) y->col(j) += b;
  }
}

void DenseBackward(const Eigen::MatrixXf& w, const Eigen::MatrixXf& x, const Eigen::MatrixXf& dy,
                   Eigen::MatrixXf* dw, Eigen::VectorXf* db, Eigen::MatrixXf* dx) {
  if (UseKernels(dy.rows())) {
    // dw += dy x^T: B = x^T, whose element (batch j, input c) is x[j * in + c].
    dense::Product p = ProductOf(dy.rows(), x.rows(), dy.cols(), dy.data(), x.data(), x.rows(), 1, dw->data());
    p.accumulate = true;
    dense::Multiply(p);
  } else {
    dw->noalias() += dy * x.transpose();
  }
  *db += dy.rowwise().sum();
  if (dx) TransposeTimes(w, dy, dx);
}

Mlp::Mlp(const std::vector<int>& sizes, Activation hidden, Activation output)
    : sizes_(sizes), hidden_(hidden), output_(output) {
  if (sizes.size() < 2) throw std::invalid_argument("Mlp needs at least an input and an output size");
  for (int s : sizes) {
    if (s < 1) throw std::invalid_argument("Mlp sizes must be positive: " + Describe());
  }
  layers_.resize(sizes.size() - 1);
  for (size_t i = 0; i < layers_.size(); ++i) {
    DenseLayer& l = layers_[i];
    l.act = i + 1 < layers_.size() ? hidden : output;
    l.w.setZero(sizes[i + 1], sizes[i]);
    l.b.setZero(sizes[i + 1]);
    l.dw.setZero(sizes[i + 1], sizes[i]);
    l.db.setZero(sizes[i + 1]);
  }
}

Mlp::Mlp(const std::vector<int>& sizes, Activation hidden, Activation output, Rng& rng)
    : Mlp(sizes, hidden, output) {
  Init(rng);
}

void Mlp::Init(Rng& rng) {
  for (DenseLayer& l : layers_) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(l.in_dim()));
    for (int64_t k = 0; k < l.w.size(); ++k) l.w.data()[k] = static_cast<float>(rng.Uniform(-bound, bound));
    for (int64_t k = 0; k < l.b.size(); ++k) l.b.data()[k] = static_cast<float>(rng.Uniform(-bound, bound));
  }
  ZeroGrad();
}

const Eigen::MatrixXf& Mlp::Forward(const Eigen::MatrixXf& x) {
  if (layers_.empty()) throw std::logic_error("Mlp::Forward on an empty network");
  if (x.rows() != input_dim()) {
    throw std::invalid_argument("Mlp::Forward: input has " + std::to_string(x.rows()) +
                                " rows, the network " + Describe() + " takes " +
                                std::to_string(input_dim()));
  }
  // A copy, so that Backward does not depend on the caller keeping x alive and unchanged.
  input_ = x;
  for (int i = 0; i < num_layers(); ++i) {
    DenseLayer& l = layers_[i];
    if (l.act == Activation::kRelu && UseKernels(l.w.rows())) {
      KernelDenseForward(l.w, l.b, layer_input(i), &l.z, &l.y);  // z and y in one pass
      continue;
    }
    DenseForward(l.w, l.b, layer_input(i), &l.z);
    ActivationForward(l.act, l.z, &l.y);
  }
  return output();
}

const Eigen::MatrixXf& Mlp::Backward(const Eigen::MatrixXf& dy) {
  BackwardImpl(dy, true);
  return layers_[0].dx;
}

void Mlp::BackwardParams(const Eigen::MatrixXf& dy) { BackwardImpl(dy, false); }

void Mlp::BackwardImpl(const Eigen::MatrixXf& dy, bool input_grad) {
  if (layers_.empty() || dy.rows() != output().rows() || dy.cols() != output().cols()) {
    throw std::invalid_argument("Mlp::Backward: dy is " + std::to_string(dy.rows()) + "x" +
                                std::to_string(dy.cols()) + ", the last Forward gave " +
                                std::to_string(layers_.empty() ? 0 : output().rows()) + "x" +
                                std::to_string(layers_.empty() ? 0 : output().cols()));
  }
  const Eigen::MatrixXf* g = &dy;  // d loss / d (output of the current layer)
  bool masked = false;             // g is already d loss / d z of the current layer
  for (int i = num_layers() - 1; i >= 0; --i) {
    DenseLayer& l = layers_[i];
    if (l.act != Activation::kNone && !masked) {
      ActivationBackward(l.act, l.z, l.y, *g, &l.dz);
      g = &l.dz;
    }
    if (i > 0 && layers_[i - 1].act == Activation::kRelu && UseKernels(l.w.cols())) {
      // The kernels apply the layer below's ReLU mask as they store its d loss / d y, straight
      // into its dz (l.dx is not formed).
      DenseBackward(l.w, layer_input(i), *g, &l.dw, &l.db, nullptr);
      TransposeTimes(l.w, *g, &layers_[i - 1].dz, &layers_[i - 1].z);
      g = &layers_[i - 1].dz;
      masked = true;
      continue;
    }
    DenseBackward(l.w, layer_input(i), *g, &l.dw, &l.db, i > 0 || input_grad ? &l.dx : nullptr);
    g = &l.dx;
    masked = false;
  }
}

void Mlp::ZeroGrad() {
  for (DenseLayer& l : layers_) {
    l.dw.setZero();
    l.db.setZero();
  }
}

void Mlp::Infer(const float* x, float* y, InferWorkspace* ws) const {
  const float* in = x;
  const int n = num_layers();
  const int width = MaxWidth();
  float* bufs[2] = {AlignedScratch(&ws->a, width), AlignedScratch(&ws->b, width)};
  for (int i = 0; i < n; ++i) {
    const DenseLayer& l = layers_[i];
    // Activations ping-pong between the two aligned buffers (AlignedScratch); y gets the last.
    Eigen::Map<Eigen::VectorXf> o(bufs[i % 2], l.out_dim());
    o = l.b;
    o.noalias() += l.w * Eigen::Map<const Eigen::VectorXf>(in, l.in_dim());
    if (l.act == Activation::kRelu) o = o.cwiseMax(0.f);
    if (l.act == Activation::kTanh) o = o.array().tanh().matrix();
    in = o.data();
  }
  std::memcpy(y, in, sizeof(float) * output_dim());
}

InferWorkspace Mlp::MakeWorkspace() const {
  const int width = MaxWidth();
  return {std::vector<float>(width + kAlignSlack), std::vector<float>(width + kAlignSlack)};
}

int Mlp::MaxWidth() const { return *std::max_element(sizes_.begin(), sizes_.end()); }

bool Mlp::SameArchitecture(const Mlp& other) const {
  return sizes_ == other.sizes_ && hidden_ == other.hidden_ && output_ == other.output_;
}

std::string Mlp::Describe() const { return DescribeArch(sizes_, hidden_, output_); }

void Mlp::CheckSame(const Mlp& other, const char* what) const {
  if (!SameArchitecture(other)) {
    throw std::invalid_argument(std::string(what) + ": architectures differ (" + Describe() +
                                " vs " + other.Describe() + ")");
  }
}

int64_t Mlp::NumParams() const { return CountParams(sizes_); }

ParamBlock Mlp::param_block(int i) {
  DenseLayer& l = layers_[i / 2];
  if (i % 2 == 0) return {l.w.data(), l.dw.data(), l.w.size()};
  return {l.b.data(), l.db.data(), l.b.size()};
}

std::vector<float> Mlp::GetParams() const {
  std::vector<float> p;
  p.reserve(NumParams());
  for (const DenseLayer& l : layers_) {
    p.insert(p.end(), l.w.data(), l.w.data() + l.w.size());
    p.insert(p.end(), l.b.data(), l.b.data() + l.b.size());
  }
  return p;
}

void Mlp::SetParams(const std::vector<float>& params) {
  if (static_cast<int64_t>(params.size()) != NumParams()) {
    throw std::invalid_argument("Mlp::SetParams: " + std::to_string(params.size()) +
                                " values for " + std::to_string(NumParams()) + " parameters");
  }
  const float* p = params.data();
  for (DenseLayer& l : layers_) {
    std::copy(p, p + l.w.size(), l.w.data());
    p += l.w.size();
    std::copy(p, p + l.b.size(), l.b.data());
    p += l.b.size();
  }
}

std::vector<float> Mlp::GetGrads() const {
  std::vector<float> g;
  g.reserve(NumParams());
  for (const DenseLayer& l : layers_) {
    g.insert(g.end(), l.dw.data(), l.dw.data() + l.dw.size());
    g.insert(g.end(), l.db.data(), l.db.data() + l.db.size());
  }
  return g;
}

void Mlp::CopyFrom(const Mlp& source) {
  CheckSame(source, "Mlp::CopyFrom");
  for (int i = 0; i < num_layers(); ++i) {
    layers_[i].w = source.layers_[i].w;
    layers_[i].b = source.layers_[i].b;
  }
}

void Mlp::PolyakUpdate(const Mlp& source, float tau) {
  CheckSame(source, "Mlp::PolyakUpdate");
  for (int i = 0; i < num_layers(); ++i) {
    DenseLayer& l = layers_[i];
    l.w = (1.f - tau) * l.w + tau * source.layers_[i].w;
    l.b = (1.f - tau) * l.b + tau * source.layers_[i].b;
  }
}

void Mlp::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.PutMagic(kMagic);
  w.Put(kVersion);
  w.Put(static_cast<uint32_t>(sizes_.size()));
  for (int s : sizes_) w.Put(static_cast<uint32_t>(s));
  w.Put(static_cast<uint32_t>(hidden_));
  w.Put(static_cast<uint32_t>(output_));
  w.Put(static_cast<uint64_t>(NumParams()));
  for (const DenseLayer& l : layers_) {
    w.PutArray(l.w.data(), l.w.size());
    w.PutArray(l.b.data(), l.b.size());
  }
  w.Check("MLP " + Describe());
}

void Mlp::Save(const std::string& path) const {
  std::ostringstream out(std::ios::binary);
  SaveTo(out);
  WriteFileAtomic(path, out.str());
}

Mlp Mlp::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r = MlpReader(in, source);
  const Header h = ReadHeader(r);
  Mlp net(h.sizes, h.hidden, h.output);
  net.SetParams(ReadParams(r, h));
  return net;
}

Mlp Mlp::Load(const std::string& path) {
  std::ifstream in = OpenForLoad(path);
  Mlp net = LoadFrom(in, path);
  CheckAtEnd(in, path);
  return net;
}

void Mlp::LoadWeightsFrom(std::istream& in, const std::string& source) {
  BinaryReader r = MlpReader(in, source);
  const Header h = ReadHeader(r);
  if (h.sizes != sizes_ || h.hidden != hidden_ || h.output != output_) {
    r.Fail("shape mismatch: the file holds " + DescribeArch(h.sizes, h.hidden, h.output) +
                          ", this network is " + Describe());
  }
  SetParams(ReadParams(r, h));
}

void Mlp::LoadWeights(const std::string& path) {
  std::ifstream in = OpenForLoad(path);
  // Read into a copy first so that a bad file leaves this network as it was.
  Mlp loaded(sizes_, hidden_, output_);
  loaded.LoadWeightsFrom(in, path);
  CheckAtEnd(in, path);
  CopyFrom(loaded);
}

}  // namespace critiq
