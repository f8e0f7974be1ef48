// The GRU cell over a sequence: one input projection for all steps, then the recurrence step by
// step; Backward runs the steps in reverse and forms the input-side gradients in one product.
#include "nn/gru.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {
namespace {

constexpr char kGruMagic[8] = {'C', 'R', 'Q', 'G', 'R', 'U', '\0', '\1'};
constexpr uint32_t kGruVersion = 1;
constexpr uint32_t kMaxGruWidth = 1u << 16;  // only a corrupt header asks for more

}  // namespace

Gru::Gru(int input_dim, int hidden_dim) : input_(input_dim), hidden_(hidden_dim) {
  if (input_dim < 1 || hidden_dim < 1) {
    throw std::invalid_argument("Gru: sizes must be >= 1, got " + std::to_string(input_dim) + " and " +
                                std::to_string(hidden_dim));
  }
  w_ih_ = dw_ih_ = Eigen::MatrixXf::Zero(3 * hidden_, input_);
  w_hh_ = dw_hh_ = Eigen::MatrixXf::Zero(3 * hidden_, hidden_);
  b_ih_ = db_ih_ = b_hh_ = db_hh_ = Eigen::VectorXf::Zero(3 * hidden_);
}

Gru::Gru(int input_dim, int hidden_dim, Rng& rng) : Gru(input_dim, hidden_dim) { Init(rng); }

void Gru::Init(Rng& rng) {
  const double bound = 1.0 / std::sqrt(static_cast<double>(hidden_));
  for (int i = 0; i < num_param_blocks(); ++i) {
    const ParamBlock b = param_block(i);
    for (int64_t k = 0; k < b.size; ++k) b.param[k] = static_cast<float>(rng.Uniform(-bound, bound));
  }
  ZeroGrad();
}

const Eigen::MatrixXf& Gru::Forward(const Eigen::MatrixXf& x, const Eigen::MatrixXf& h0, int steps) {
  if (x.rows() != input_ || steps < 1 || x.cols() % steps != 0 || h0.rows() != hidden_ ||
      h0.cols() != x.cols() / steps) {
    throw std::invalid_argument("Gru::Forward: " + Describe() + " got x (" + std::to_string(x.rows()) + ", " +
                                std::to_string(x.cols()) + ") over " + std::to_string(steps) + " steps and h0 (" +
                                std::to_string(h0.rows()) + ", " + std::to_string(h0.cols()) + ")");
  }
  const int H = hidden_;
  steps_ = steps;
  batch_ = static_cast<int>(h0.cols());
  x_ = x;
  h0_ = h0;
  // The input side of every step at once: W_ih x + b_ih (3H, T B), into gates_.
  gates_.noalias() = w_ih_ * x;
  gates_.colwise() += b_ih_;
  h_.resize(H, x.cols());
  hn_.resize(H, x.cols());
  gh_.resize(3 * H, batch_);
  Eigen::MatrixXf& gh = gh_;
  for (int t = 0; t < steps_; ++t) {
    const int c0 = t * batch_;
    const auto prev = t == 0 ? h0_.leftCols(batch_) : h_.middleCols(c0 - batch_, batch_);
    gh.noalias() = w_hh_ * prev;
    gh.colwise() += b_hh_;
    auto g = gates_.middleCols(c0, batch_);
    // Vectorised: r and z, then n, then h (Eigen's SIMD logistic and tanh).
    g.topRows(2 * H) = (g.topRows(2 * H) + gh.topRows(2 * H)).array().logistic().matrix();
    hn_.middleCols(c0, batch_) = gh.bottomRows(H);
    g.bottomRows(H) = (g.bottomRows(H).array() + g.topRows(H).array() * gh.bottomRows(H).array()).tanh().matrix();
    const auto z = g.middleRows(H, H).array();
    const auto n = g.bottomRows(H).array();
    h_.middleCols(c0, batch_) = ((1.f - z) * n + z * prev.array()).matrix();
  }
  return h_;
}

const Eigen::MatrixXf& Gru::Backward(const Eigen::MatrixXf& dh) {
  if (steps_ == 0) throw std::logic_error("Gru::Backward before Forward");
  if (dh.rows() != hidden_ || dh.cols() != h_.cols()) {
    throw std::invalid_argument("Gru::Backward: dh (" + std::to_string(dh.rows()) + ", " +
                                std::to_string(dh.cols()) + ") for outputs (" + std::to_string(h_.rows()) + ", " +
                                std::to_string(h_.cols()) + ")");
  }
  const int H = hidden_;
  dgi_.resize(3 * H, h_.cols());
  dgh_.resize(3 * H, h_.cols());
  dnext_ = Eigen::MatrixXf::Zero(H, batch_);  // d loss / d h_t through the steps after t
  for (int t = steps_ - 1; t >= 0; --t) {
    const int c0 = t * batch_;
    const auto prev = t == 0 ? h0_.leftCols(batch_) : h_.middleCols(c0 - batch_, batch_);
    const auto g = gates_.middleCols(c0, batch_).array();
    const auto r = g.topRows(H), z = g.middleRows(H, H), n = g.bottomRows(H);
    const auto hn = hn_.middleCols(c0, batch_).array();
    auto di = dgi_.middleCols(c0, batch_).array();
    auto carry = dnext_.array();
    // d: d loss / d h_t, from the step's output and the steps after it.
    carry += dh.middleCols(c0, batch_).array();
    di.bottomRows(H) = carry * (1.f - z) * (1.f - n.square());         // n's pre-activation
    di.middleRows(H, H) = carry * (prev.array() - n) * z * (1.f - z);  // z's
    di.topRows(H) = di.bottomRows(H) * hn * r * (1.f - r);             // r's
    auto dgh = dgh_.middleCols(c0, batch_);
    dgh.topRows(2 * H) = dgi_.middleCols(c0, batch_).topRows(2 * H);
    dgh.bottomRows(H) = (di.bottomRows(H) * r).matrix();
    carry *= z;  // h_prev's direct path; W_hh's is added below
    dnext_.noalias() += w_hh_.transpose() * dgh;
  }
  dh0_ = dnext_;
  // The recurrent weights' gradients over every step at once: dgh (3H, T B) times the steps'
  // previous states (h0, then h_0 .. h_{T-2}).
  hprev_.resize(hidden_, h_.cols());
  hprev_.leftCols(batch_) = h0_;
  hprev_.rightCols(h_.cols() - batch_) = h_.leftCols(h_.cols() - batch_);
  dw_hh_.noalias() += dgh_ * hprev_.transpose();
  db_hh_ += dgh_.rowwise().sum();
  dw_ih_.noalias() += dgi_ * x_.transpose();
  db_ih_ += dgi_.rowwise().sum();
  dx_.noalias() = w_ih_.transpose() * dgi_;
  return dx_;
}

void Gru::ZeroGrad() {
  dw_ih_.setZero();
  dw_hh_.setZero();
  db_ih_.setZero();
  db_hh_.setZero();
}

void Gru::Infer(const float* x, float* h, std::vector<float>* ws) const {
  const int H = hidden_;
  // Every destination at an address fixed by the shapes (AlignedScratch): the state too.
  float* base = AlignedScratch(ws, 7 * static_cast<size_t>(H));
  Eigen::Map<Eigen::VectorXf> gi(base, 3 * H), gh(base + 3 * H, 3 * H), hv(base + 6 * H, H);
  const Eigen::Map<const Eigen::VectorXf> xv(x, input_);
  std::memcpy(hv.data(), h, sizeof(float) * H);
  gi.noalias() = w_ih_ * xv;
  gi += b_ih_;
  gh.noalias() = w_hh_ * hv;
  gh += b_hh_;
  gi.head(2 * H) = (gi.head(2 * H) + gh.head(2 * H)).array().logistic().matrix();
  gi.tail(H) = (gi.tail(H).array() + gi.head(H).array() * gh.tail(H).array()).tanh().matrix();
  const auto z = gi.segment(H, H).array();
  hv = ((1.f - z) * gi.tail(H).array() + z * hv.array()).matrix();
  std::memcpy(h, hv.data(), sizeof(float) * H);
}

std::string Gru::Describe() const { return "gru " + std::to_string(input_) + "-" + std::to_string(hidden_); }

int64_t Gru::NumParams() const {
  return static_cast<int64_t>(3) * hidden_ * (input_ + hidden_ + 2);
}

ParamBlock Gru::param_block(int i) {
  switch (i) {
    case 0: return {w_ih_.data(), dw_ih_.data(), w_ih_.size()};
    case 1: return {w_hh_.data(), dw_hh_.data(), w_hh_.size()};
    case 2: return {b_ih_.data(), db_ih_.data(), b_ih_.size()};
    case 3: return {b_hh_.data(), db_hh_.data(), b_hh_.size()};
    default: throw std::out_of_range("Gru::param_block " + std::to_string(i) + " of 4");
  }
}

std::vector<float> Gru::GetParams() const {
  std::vector<float> p;
  p.reserve(NumParams());
  for (const auto* m : {&w_ih_, &w_hh_}) p.insert(p.end(), m->data(), m->data() + m->size());
  for (const auto* v : {&b_ih_, &b_hh_}) p.insert(p.end(), v->data(), v->data() + v->size());
  return p;
}

void Gru::SetParams(const std::vector<float>& params) {
  if (static_cast<int64_t>(params.size()) != NumParams()) {
    throw std::invalid_argument("Gru::SetParams: " + std::to_string(params.size()) + " values for " +
                                std::to_string(NumParams()) + " parameters");
  }
  const float* p = params.data();
  for (int i = 0; i < num_param_blocks(); ++i) {
    const ParamBlock b = param_block(i);
    std::copy(p, p + b.size, b.param);
    p += b.size;
  }
}

std::vector<float> Gru::GetGrads() const {
  std::vector<float> g;
  g.reserve(NumParams());
  for (const auto* m : {&dw_ih_, &dw_hh_}) g.insert(g.end(), m->data(), m->data() + m->size());
  for (const auto* v : {&db_ih_, &db_hh_}) g.insert(g.end(), v->data(), v->data() + v->size());
  return g;
}

void Gru::CopyFrom(const Gru& source) {
  if (source.input_ != input_ || source.hidden_ != hidden_) {
    throw std::invalid_argument("Gru::CopyFrom: " + source.Describe() + " into " + Describe());
  }
  w_ih_ = source.w_ih_;
  w_hh_ = source.w_hh_;
  b_ih_ = source.b_ih_;
  b_hh_ = source.b_hh_;
}

namespace {
// x - x is 0 for a finite x and NaN otherwise, and a sum with a NaN in it is NaN: a vectorised
// test (Eigen's allFinite() is not), the same answer.
template <typename M>
bool Finite(const M& m) {
  return (m.array() - m.array()).sum() == 0.f;
}
}  // namespace

bool Gru::ParamsFinite() const { return Finite(w_ih_) && Finite(w_hh_) && Finite(b_ih_) && Finite(b_hh_); }

bool Gru::GradsFinite() const { return Finite(dw_ih_) && Finite(dw_hh_) && Finite(db_ih_) && Finite(db_hh_); }

void Gru::SaveTo(std::ostream& out) const {
  BinaryWriter w(out);
  w.PutMagic(kGruMagic);
  w.Put(kGruVersion);
  w.Put(static_cast<uint32_t>(input_));
  w.Put(static_cast<uint32_t>(hidden_));
  w.Put(static_cast<uint64_t>(NumParams()));
  const std::vector<float> p = GetParams();
  w.PutArray(p.data(), p.size());
  w.Check(Describe());
}

Gru Gru::LoadFrom(std::istream& in, const std::string& source) {
  BinaryReader r(in, "cannot load GRU from '" + source + "': ");
  r.set_truncated_message("truncated");
  r.ExpectMagic(kGruMagic, "not a critiq GRU");
  r.ExpectVersion(kGruVersion, kGruVersion);
  const auto input = r.Get<uint32_t>(), hidden = r.Get<uint32_t>();
  if (input < 1 || hidden < 1 || input > kMaxGruWidth || hidden > kMaxGruWidth) {
    r.Fail("corrupt header: sizes " + std::to_string(input) + " and " + std::to_string(hidden));
  }
  Gru g(static_cast<int>(input), static_cast<int>(hidden));
  const auto count = r.Get<uint64_t>();
  if (count != static_cast<uint64_t>(g.NumParams())) {
    r.Fail("corrupt header: " + std::to_string(count) + " parameters, but the sizes need " +
           std::to_string(g.NumParams()));
  }
  if (count > r.Remaining() / sizeof(float)) {
    r.Fail("truncated: the header promises " + std::to_string(count) + " parameters");
  }
  std::vector<float> p(count);
  r.GetArray(p.data(), p.size());
  for (float v : p) {
    if (!std::isfinite(v)) r.Fail("non-finite parameter (a diverged network?)");
  }
  g.SetParams(p);
  return g;
}

}  // namespace critiq
