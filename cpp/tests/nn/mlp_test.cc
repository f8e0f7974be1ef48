// Tests of the MLP: finite-difference gradients of every layer and loss, accumulation, optimisers,
// seeding, the weight format and its errors, allocation-free hot paths, and a small fit.
#include "nn/mlp.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "nn/dense_kernels.h"
#include "nn/optim.h"
#include "rng.h"

// Counts malloc calls, so that "no allocation in the hot path" is checked rather than hoped for.
// Eigen allocates through malloc; glibc lets a program interpose it and exports the real one.
// Not under a sanitizer, which replaces malloc itself (GCC defines __SANITIZE_ADDRESS__, clang
// has __has_feature).
#if defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CRITIQ_SANITIZED 1
#endif
#endif
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__) && !defined(CRITIQ_SANITIZED)
#define CRITIQ_COUNT_MALLOCS 1
namespace {
std::atomic<int64_t> g_mallocs{0};
}
extern "C" void* __libc_malloc(size_t size);
extern "C" void* malloc(size_t size) {
  g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
#endif

namespace critiq {
namespace {

using Eigen::MatrixXf;
using Eigen::VectorXd;
using Eigen::VectorXf;

MatrixXf RandomMatrix(int rows, int cols, Rng& rng, double lo = -1.0, double hi = 1.0) {
  MatrixXf m(rows, cols);
  for (int64_t k = 0; k < m.size(); ++k) m.data()[k] = static_cast<float>(rng.Uniform(lo, hi));
  return m;
}

// sum(r .* y) in double: a scalar whose gradient with respect to y is r.
double Dot(const MatrixXf& r, const MatrixXf& y) {
  return (r.cast<double>().array() * y.cast<double>().array()).sum();
}

// Central differences of f with respect to the n floats at p (eps 1e-3, restored afterwards).
VectorXd NumericGrad(const std::function<double()>& f, float* p, int64_t n, float eps = 1e-3f) {
  VectorXd g(n);
  for (int64_t k = 0; k < n; ++k) {
    const float v = p[k];
    const float hi = v + eps, lo = v - eps;
    p[k] = hi;
    const double f_hi = f();
    p[k] = lo;
    const double f_lo = f();
    p[k] = v;
    g[k] = (f_hi - f_lo) / (static_cast<double>(hi) - lo);
  }
  return g;
}

VectorXd AsVector(const float* p, int64_t n) {
  return Eigen::Map<const VectorXf>(p, n).cast<double>();
}

// ||analytic - numeric|| / max(||analytic||, ||numeric||).
double RelError(const VectorXd& analytic, const VectorXd& numeric) {
  const double scale = std::max({analytic.norm(), numeric.norm(), 1e-12});
  return (analytic - numeric).norm() / scale;
}

constexpr double kMaxRelError = 1e-2;

TEST(DenseTest, GradientsMatchFiniteDifferences) {
  Rng rng(1);
  MatrixXf w = RandomMatrix(4, 3, rng), x = RandomMatrix(3, 5, rng), r = RandomMatrix(4, 5, rng);
  VectorXf b = RandomMatrix(4, 1, rng);
  const auto f = [&]() {
    MatrixXf y;
    DenseForward(w, b, x, &y);
    return Dot(r, y);
  };
  MatrixXf dw = MatrixXf::Zero(4, 3), dx;
  VectorXf db = VectorXf::Zero(4);
  DenseBackward(w, x, r, &dw, &db, &dx);
  EXPECT_LT(RelError(AsVector(dw.data(), dw.size()), NumericGrad(f, w.data(), w.size())), kMaxRelError);
  EXPECT_LT(RelError(AsVector(db.data(), db.size()), NumericGrad(f, b.data(), b.size())), kMaxRelError);
  EXPECT_LT(RelError(AsVector(dx.data(), dx.size()), NumericGrad(f, x.data(), x.size())), kMaxRelError);
}

// Activation gradients at points away from relu's kink, so that central differences are valid.
void CheckActivationGradient(Activation act) {
  Rng rng(2);
  MatrixXf z = RandomMatrix(6, 7, rng, -2.0, 2.0), r = RandomMatrix(6, 7, rng);
  for (int64_t k = 0; k < z.size(); ++k) {
    if (std::abs(z.data()[k]) < 0.05f) z.data()[k] = 0.05f;
  }
  const auto f = [&]() {
    MatrixXf y;
    ActivationForward(act, z, &y);
    return Dot(r, y);
  };
  MatrixXf y, dz;
  ActivationForward(act, z, &y);
  ActivationBackward(act, z, y, r, &dz);
  EXPECT_LT(RelError(AsVector(dz.data(), dz.size()), NumericGrad(f, z.data(), z.size())), kMaxRelError)
      << ActivationName(act);
}

TEST(ActivationTest, ReluGradientMatchesFiniteDifferences) { CheckActivationGradient(Activation::kRelu); }
TEST(ActivationTest, TanhGradientMatchesFiniteDifferences) { CheckActivationGradient(Activation::kTanh); }

TEST(ActivationTest, Values) {
  MatrixXf z(1, 3), y;
  z << -1.f, 0.f, 2.f;
  ActivationForward(Activation::kRelu, z, &y);
  EXPECT_EQ(y(0, 0), 0.f);
  EXPECT_EQ(y(0, 2), 2.f);
  ActivationForward(Activation::kTanh, z, &y);
  EXPECT_NEAR(y(0, 2), std::tanh(2.f), 1e-6f);

  // Seven elements: the vectorised part and the scalar tail of relu's backward both mask.
  MatrixXf z7(1, 7), y7, dz, ones = MatrixXf::Ones(1, 7), expected(1, 7);
  z7 << -1.f, 2.f, -3.f, 4.f, -5.f, 0.f, -7.f;
  expected << 0.f, 1.f, 0.f, 1.f, 0.f, 0.f, 0.f;
  ActivationForward(Activation::kRelu, z7, &y7);
  ActivationBackward(Activation::kRelu, z7, y7, ones, &dz);
  EXPECT_EQ(dz, expected);
}

// The full network's input and parameter gradients, for both hidden activations.
void CheckMlpGradients(Activation hidden, Activation output) {
  Rng rng(3);
  Mlp net({4, 16, 16, 3}, hidden, output, rng);
  MatrixXf x = RandomMatrix(4, 6, rng), r = RandomMatrix(3, 6, rng);
  const auto f = [&]() { return Dot(r, net.Forward(x)); };
  net.Forward(x);
  const MatrixXf dx = net.Backward(r);
  EXPECT_LT(RelError(AsVector(dx.data(), dx.size()), NumericGrad(f, x.data(), x.size())), kMaxRelError);
  std::vector<float> params = net.GetParams();
  const std::vector<float> grads = net.GetGrads();
  const auto f_params = [&]() {
    net.SetParams(params);
    return Dot(r, net.Forward(x));
  };
  const VectorXd numeric = NumericGrad(f_params, params.data(), params.size());
  EXPECT_LT(RelError(AsVector(grads.data(), grads.size()), numeric), kMaxRelError);
}

TEST(MlpTest, TanhNetworkGradientsMatchFiniteDifferences) {
  CheckMlpGradients(Activation::kTanh, Activation::kTanh);
}
TEST(MlpTest, ReluNetworkGradientsMatchFiniteDifferences) {
  CheckMlpGradients(Activation::kRelu, Activation::kNone);
}

TEST(LossTest, MseValueAndGradient) {
  MatrixXf pred(2, 2), target = MatrixXf::Zero(2, 2), d;
  pred << 1.f, 2.f, 3.f, 4.f;
  EXPECT_FLOAT_EQ(MseLoss(pred, target, &d), 7.5f);  // (1 + 4 + 9 + 16) / 4
  EXPECT_FLOAT_EQ(d(1, 1), 2.f * 4.f / 4.f);

  Rng rng(4);
  MatrixXf p = RandomMatrix(3, 5, rng), t = RandomMatrix(3, 5, rng);
  MatrixXf scratch;
  const auto f = [&]() { return static_cast<double>(MseLoss(p, t, &scratch)); };
  MseLoss(p, t, &d);
  EXPECT_LT(RelError(AsVector(d.data(), d.size()), NumericGrad(f, p.data(), p.size())), kMaxRelError);
}

TEST(LossTest, WelschValueAndGradient) {
  MatrixXf pred(2, 2), target = MatrixXf::Zero(2, 2), d;
  pred << 1.f, 0.f, 0.f, 2.f;  // columns (1, 0) and (0, 2): |r|^2 = 1 and 4
  const float s = 2.f;
  EXPECT_FLOAT_EQ(WelschLoss(pred, target, s, &d), s * s * (2.f - std::exp(-0.25f) - std::exp(-1.f)) / 4.f);
  EXPECT_FLOAT_EQ(d(1, 1), 2.f * 2.f * std::exp(-1.f) / 4.f);

  Rng rng(6);
  MatrixXf p = RandomMatrix(3, 5, rng), t = RandomMatrix(3, 5, rng);
  MatrixXf scratch;
  const auto f = [&]() { return static_cast<double>(WelschLoss(p, t, 0.7f, &scratch)); };
  WelschLoss(p, t, 0.7f, &d);
  EXPECT_LT(RelError(AsVector(d.data(), d.size()), NumericGrad(f, p.data(), p.size())), kMaxRelError);
  // A large scale is the mean squared error.
  MatrixXf dm;
  EXPECT_NEAR(WelschLoss(p, t, 1e3f, &d), MseLoss(p, t, &dm), 1e-5);
  EXPECT_LT((d - dm).cwiseAbs().maxCoeff(), 1e-4);
}

// One input, conflicting labels (60% at +1, 40% at -1 in both coordinates): descent on the mean
// squared error settles at their mean, on Welsch's loss at a label (the nearer mode).
TEST(LossTest, WelschFitsOneOfConflictingLabelsWhereMseFitsTheirMean) {
  MatrixXf target(2, 10);
  for (int j = 0; j < 10; ++j) target.col(j).setConstant(j < 6 ? 1.f : -1.f);
  for (const bool welsch : {false, true}) {
    MatrixXf pred = MatrixXf::Constant(2, 10, 0.1f), d;
    for (int step = 0; step < 5000; ++step) {
      if (welsch) {
        WelschLoss(pred, target, 0.5f, &d);
      } else {
        MseLoss(pred, target, &d);
      }
      pred.colwise() -= 0.5f * d.rowwise().sum();  // one shared prediction
    }
    EXPECT_NEAR(pred(0, 0), welsch ? 1.f : 0.2f, 1e-3) << (welsch ? "welsch" : "mse");
  }
}

TEST(LossTest, BceWithLogitsValueAndGradient) {
  Rng rng(5);
  MatrixXf x = RandomMatrix(1, 9, rng, -3.0, 3.0), t = RandomMatrix(1, 9, rng, 0.0, 1.0), d;
  t(0, 0) = 0.f;
  t(0, 1) = 1.f;
  double naive = 0.0;
  for (int i = 0; i < 9; ++i) {
    const double s = 1.0 / (1.0 + std::exp(-static_cast<double>(x(0, i))));
    naive -= t(0, i) * std::log(s) + (1.0 - t(0, i)) * std::log(1.0 - s);
  }
  EXPECT_NEAR(BceWithLogitsLoss(x, t, &d), naive / 9.0, 1e-5);
  MatrixXf scratch;
  const auto f = [&]() { return static_cast<double>(BceWithLogitsLoss(x, t, &scratch)); };
  BceWithLogitsLoss(x, t, &d);
  EXPECT_LT(RelError(AsVector(d.data(), d.size()), NumericGrad(f, x.data(), x.size())), kMaxRelError);
}

TEST(LossTest, BceWithLogitsIsStableForLargeLogits) {
  MatrixXf x(1, 4), t(1, 4), d;
  x << 100.f, 100.f, -100.f, -100.f;
  t << 1.f, 0.f, 1.f, 0.f;
  const float loss = BceWithLogitsLoss(x, t, &d);
  EXPECT_NEAR(loss, (0.f + 100.f + 100.f + 0.f) / 4.f, 1e-4f);
  EXPECT_TRUE(d.allFinite());
  EXPECT_NEAR(d(0, 1), 1.f / 4.f, 1e-6f);
  EXPECT_NEAR(d(0, 2), -1.f / 4.f, 1e-6f);
}

TEST(MlpTest, GradientsAccumulateUntilZeroed) {
  Rng rng(6);
  Mlp net({5, 8, 2}, Activation::kTanh, Activation::kNone, rng);
  const MatrixXf x = RandomMatrix(5, 4, rng), dy = RandomMatrix(2, 4, rng);
  net.Forward(x);
  const MatrixXf dx1 = net.Backward(dy);
  const std::vector<float> g1 = net.GetGrads();
  const MatrixXf dx2 = net.Backward(dy);
  const std::vector<float> g2 = net.GetGrads();
  EXPECT_TRUE(dx1 == dx2);
  for (size_t k = 0; k < g1.size(); ++k) EXPECT_NEAR(g2[k], 2.f * g1[k], 1e-6f * (1.f + std::abs(g1[k])));

  net.ZeroGrad();
  for (float g : net.GetGrads()) ASSERT_EQ(g, 0.f);
  net.Backward(dy);
  EXPECT_EQ(net.GetGrads(), g1);
}

// Forward and the weight gradients agree with the plain products for thin and wide outputs, and
// BackwardParams gives exactly Backward's parameter gradients without the input gradient.
TEST(MlpTest, ThinOutputsAndBackwardParamsMatchThePlainProducts) {
  for (int out : {1, 2, 3}) {
    Rng rng(11 + out);
    Mlp net({6, 16, out}, Activation::kRelu, Activation::kNone, rng);
    const MatrixXf x = RandomMatrix(6, 40, rng), dy = RandomMatrix(out, 40, rng);
    const DenseLayer& last = net.layer(1);
    const MatrixXf y = net.Forward(x);
    const MatrixXf h = net.layer(0).y;
    const MatrixXf expect = (last.w * h).colwise() + last.b;
    EXPECT_LT((y - expect).cwiseAbs().maxCoeff(), 1e-5f) << out;
    net.ZeroGrad();
    net.Backward(dy);
    const std::vector<float> g = net.GetGrads();
    const MatrixXf dw_expect = dy * h.transpose();
    EXPECT_LT((net.layer(1).dw - dw_expect).cwiseAbs().maxCoeff(), 1e-5f) << out;
    net.ZeroGrad();
    net.BackwardParams(dy);
    EXPECT_EQ(net.GetGrads(), g) << out;
  }
}

// The AVX-512 kernels (dense_kernels.h) against plain loops in double, on shapes that cut every
// tile edge (rows 1-130 across the 16-row vectors and 64-row blocks, columns across the 6-column
// tiles), every init and epilogue, both layouts of B, and a C with spare rows that must stay as
// they were. On builds without AVX-512 Multiply is the plain loops themselves.
TEST(DenseKernelsTest, MatchThePlainLoopsOnEveryShape) {
  Rng rng(41);
  int cases = 0;
  for (int m : {1, 5, 16, 17, 31, 33, 48, 64, 65, 100, 130}) {
    for (int n : {1, 5, 6, 7, 13}) {
      for (int k : {0, 1, 3, 64, 70}) {
        for (int mode = 0; mode < 4; ++mode) {  // bias + relu_out, accumulate, zero, relu_mask
          const bool transposed_b = (m + n + k + mode) % 2 == 1;
          const int ldc = m + 3;
          const MatrixXf a = RandomMatrix(m, k, rng);
          const MatrixXf b = transposed_b ? RandomMatrix(n, k, rng) : RandomMatrix(k, n, rng);
          const MatrixXf bias = RandomMatrix(m, 1, rng);
          const MatrixXf mask = RandomMatrix(ldc, n, rng);
          MatrixXf c = RandomMatrix(ldc, n, rng), relu = RandomMatrix(ldc, n, rng);
          const MatrixXf c0 = c, relu0 = relu;
          dense::Product p;
          p.m = m, p.n = n, p.k = k;
          p.a = a.data(), p.lda = m;
          p.b = b.data();
          p.b_row = transposed_b ? n : 1;
          p.b_col = transposed_b ? 1 : k;
          p.c = c.data(), p.ldc = ldc;
          if (mode == 0) p.bias = bias.data(), p.relu_out = relu.data();
          if (mode == 1) p.accumulate = true;
          if (mode == 3) p.relu_mask = mask.data();
          dense::Multiply(p);
          const Eigen::MatrixXd bk = transposed_b ? Eigen::MatrixXd(b.cast<double>().transpose()) : Eigen::MatrixXd(b.cast<double>());
          Eigen::MatrixXd expect = a.cast<double>() * bk;
          if (mode == 0) expect.colwise() += bias.col(0).cast<double>();
          if (mode == 1) expect += c0.topRows(m).cast<double>();
          if (mode == 3) expect = (mask.topRows(m).array() > 0.f).cast<double>() * expect.array();
          const double tol = 1e-5 * (k + 2);
          ASSERT_LT((c.topRows(m).cast<double>() - expect).cwiseAbs().maxCoeff(), tol)
              << m << "x" << n << "x" << k << " mode " << mode;
          EXPECT_EQ(c.bottomRows(3), c0.bottomRows(3)) << m << "x" << n << "x" << k;
          if (mode == 0) {
            EXPECT_EQ(relu.topRows(m), c.topRows(m).cwiseMax(0.f)) << m << "x" << n << "x" << k;
            EXPECT_EQ(relu.bottomRows(3), relu0.bottomRows(3));
          } else {
            EXPECT_EQ(relu, relu0);
          }
          ++cases;
        }
      }
    }
  }
  EXPECT_EQ(cases, 11 * 5 * 5 * 4);
}

// Whichever products the build uses (the kernels, with ReLU's mask fused into the layer above's
// input gradient, or Eigen's), the network's forward pass and gradients are the plain products'.
TEST(MlpTest, ForwardAndGradientsMatchThePlainProductsAtOddWidths) {
  Rng rng(43);
  Mlp net({5, 70, 33, 2}, Activation::kRelu, Activation::kNone, rng);
  const MatrixXf x = RandomMatrix(5, 13, rng), dy = RandomMatrix(2, 13, rng);
  const MatrixXf& y = net.Forward(x);
  const DenseLayer &l0 = net.layer(0), &l1 = net.layer(1), &l2 = net.layer(2);
  const MatrixXf z0 = (l0.w * x).colwise() + l0.b, h0 = z0.cwiseMax(0.f);
  const MatrixXf z1 = (l1.w * h0).colwise() + l1.b, h1 = z1.cwiseMax(0.f);
  const MatrixXf out = (l2.w * h1).colwise() + l2.b;
  EXPECT_LT((y - out).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_LT((l0.y - h0).cwiseAbs().maxCoeff(), 1e-5f);
  net.ZeroGrad();
  const MatrixXf dx = net.Backward(dy);
  const MatrixXf d1 = ((l2.w.transpose() * dy).array() * (z1.array() > 0.f).cast<float>()).matrix();
  const MatrixXf d0 = ((l1.w.transpose() * d1).array() * (z0.array() > 0.f).cast<float>()).matrix();
  EXPECT_LT((l2.dw - dy * h1.transpose()).cwiseAbs().maxCoeff(), 1e-4f);
  EXPECT_LT((l1.dw - d1 * h0.transpose()).cwiseAbs().maxCoeff(), 1e-4f);
  EXPECT_LT((l0.dw - d0 * x.transpose()).cwiseAbs().maxCoeff(), 1e-4f);
  EXPECT_LT((l1.db - d1.rowwise().sum()).cwiseAbs().maxCoeff(), 1e-4f);
  EXPECT_LT((dx - l0.w.transpose() * d0).cwiseAbs().maxCoeff(), 1e-4f);
}

TEST(MlpTest, ShapeErrorsThrow) {
  Mlp net({3, 4, 2}, Activation::kRelu, Activation::kNone);
  EXPECT_THROW(net.Forward(MatrixXf::Zero(4, 2)), std::invalid_argument);
  net.Forward(MatrixXf::Zero(3, 2));
  EXPECT_THROW(net.Backward(MatrixXf::Zero(2, 3)), std::invalid_argument);
  EXPECT_THROW(Mlp({3}, Activation::kRelu, Activation::kNone), std::invalid_argument);
  EXPECT_THROW(ParseActivation("gelu"), std::invalid_argument);
}

TEST(MlpTest, ParamsFlattenInBlockOrder) {
  Rng rng(7);
  Mlp net({3, 5, 2}, Activation::kRelu, Activation::kTanh, rng);
  EXPECT_EQ(net.NumParams(), 5 * 3 + 5 + 2 * 5 + 2);
  const std::vector<float> p = net.GetParams();
  ASSERT_EQ(static_cast<int64_t>(p.size()), net.NumParams());
  int64_t offset = 0;
  for (int i = 0; i < net.num_param_blocks(); ++i) {
    const ParamBlock blk = net.param_block(i);
    for (int64_t k = 0; k < blk.size; ++k) ASSERT_EQ(blk.param[k], p[offset + k]);
    offset += blk.size;
  }
  EXPECT_EQ(offset, net.NumParams());
  std::vector<float> q(p.size());
  for (size_t k = 0; k < q.size(); ++k) q[k] = static_cast<float>(k);
  net.SetParams(q);
  EXPECT_EQ(net.GetParams(), q);
  EXPECT_EQ(net.layer(0).w(1, 0), 1.f);  // column-major storage
}

TEST(MlpTest, SameSeedSameWeightsDifferentSeedDifferent) {
  Rng r1(42), r2(42), r3(43);
  const Mlp a({8, 16, 4}, Activation::kRelu, Activation::kTanh, r1);
  const Mlp b({8, 16, 4}, Activation::kRelu, Activation::kTanh, r2);
  const Mlp c({8, 16, 4}, Activation::kRelu, Activation::kTanh, r3);
  EXPECT_EQ(a.GetParams(), b.GetParams());
  EXPECT_NE(a.GetParams(), c.GetParams());
  // PyTorch's bound 1/sqrt(fan_in), reached nearly by some weight of each layer.
  for (int i = 0; i < a.num_layers(); ++i) {
    const float bound = 1.f / std::sqrt(static_cast<float>(a.layer(i).in_dim()));
    EXPECT_LE(a.layer(i).w.cwiseAbs().maxCoeff(), bound);
    EXPECT_GT(a.layer(i).w.cwiseAbs().maxCoeff(), 0.8f * bound);
    EXPECT_LE(a.layer(i).b.cwiseAbs().maxCoeff(), bound);
  }
}

TEST(MlpTest, CopyFromAndPolyakUpdate) {
  Rng rng(8);
  Mlp target({3, 4, 2}, Activation::kRelu, Activation::kNone, rng);
  const Mlp source({3, 4, 2}, Activation::kRelu, Activation::kNone, rng);
  const std::vector<float> t0 = target.GetParams(), s = source.GetParams();
  target.PolyakUpdate(source, 0.25f);
  const std::vector<float> t1 = target.GetParams();
  for (size_t k = 0; k < t0.size(); ++k) EXPECT_NEAR(t1[k], 0.75f * t0[k] + 0.25f * s[k], 1e-6f);
  target.PolyakUpdate(source, 1.f);
  EXPECT_EQ(target.GetParams(), s);
  target.SetParams(t0);
  target.CopyFrom(source);
  EXPECT_EQ(target.GetParams(), s);
  Mlp other({3, 5, 2}, Activation::kRelu, Activation::kNone);
  EXPECT_THROW(other.CopyFrom(source), std::invalid_argument);
  EXPECT_THROW(other.PolyakUpdate(source, 0.5f), std::invalid_argument);
}

TEST(MlpTest, InferMatchesForwardFromManyThreads) {
  Rng rng(9);
  Mlp net({32, 64, 64, 8}, Activation::kRelu, Activation::kTanh, rng);
  const MatrixXf x = RandomMatrix(32, 16, rng);
  const MatrixXf y = net.Forward(x);
  const Mlp& shared = net;
  std::vector<std::thread> threads;
  std::atomic<int> mismatches{0};
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&]() {
      InferWorkspace ws = shared.MakeWorkspace();
      float out[8];
      for (int rep = 0; rep < 200; ++rep) {
        for (int j = 0; j < x.cols(); ++j) {
          shared.Infer(x.col(j).data(), out, &ws);
          for (int k = 0; k < 8; ++k) {
            if (std::abs(out[k] - y(k, j)) > 1e-5f) mismatches.fetch_add(1);
          }
        }
      }
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(mismatches.load(), 0);
  // A workspace too small (here empty) grows to MakeWorkspace()'s size and gives the same bits.
  InferWorkspace small, made = shared.MakeWorkspace();
  float out[8], out_made[8];
  shared.Infer(x.col(0).data(), out, &small);
  shared.Infer(x.col(0).data(), out_made, &made);
  EXPECT_EQ(0, std::memcmp(out, out_made, sizeof out));
  EXPECT_EQ(small.a.size(), made.a.size());
}

// Addresses of every cache and gradient buffer: unchanged iff nothing was reallocated.
std::vector<const float*> BufferAddresses(const Mlp& net) {
  std::vector<const float*> a;
  for (int i = 0; i < net.num_layers(); ++i) {
    const DenseLayer& l = net.layer(i);
    for (const float* p : {l.w.data(), l.b.data(), l.dw.data(), l.db.data(), l.z.data(),
                           l.y.data(), l.dz.data(), l.dx.data(), net.layer_input(i).data()}) {
      a.push_back(p);
    }
  }
  return a;
}

// Training steps and Infer calls after a warm-up. Returns the number of mallocs they made
// (-1 where mallocs are not counted) and checks that no buffer of the network moved.
int64_t MallocsInHotPath(const std::vector<int>& sizes, int batch) {
  Rng rng(10);
  Mlp net(sizes, Activation::kRelu, Activation::kTanh, rng);
  Adam adam(net);
  Sgd sgd(net, {0.01f, 0.9f});
  const MatrixXf x = RandomMatrix(sizes.front(), batch, rng);
  const MatrixXf target = RandomMatrix(sizes.back(), batch, rng);
  MatrixXf dy;
  InferWorkspace ws = net.MakeWorkspace();
  std::vector<float> out(sizes.back());
  const auto step = [&]() {
    net.ZeroGrad();
    MseLoss(net.Forward(x), target, &dy);
    net.Backward(dy);
    adam.Step(net);
    sgd.Step(net);
  };
  step();
  const std::vector<const float*> addresses = BufferAddresses(net);
#ifdef CRITIQ_COUNT_MALLOCS
  const int64_t before = g_mallocs.load();
#endif
  for (int i = 0; i < 3; ++i) step();
  for (int i = 0; i < 3; ++i) net.Infer(x.data(), out.data(), &ws);
#ifdef CRITIQ_COUNT_MALLOCS
  const int64_t mallocs = g_mallocs.load() - before;
#else
  const int64_t mallocs = -1;
#endif
  EXPECT_EQ(BufferAddresses(net), addresses) << net.Describe();
  return mallocs;
}

TEST(MlpTest, HotPathsDoNotAllocate) {
  const int64_t mallocs = MallocsInHotPath({8, 32, 32, 4}, 64);
  if (mallocs >= 0) {
    EXPECT_EQ(mallocs, 0);
  }
  // At 256-wide layers and batch 256 Eigen's GEMM packs 256 KB blocks: the build raises its
  // stack limit (EIGEN_STACK_ALLOCATION_LIMIT, CMakeLists.txt) so that they too stay off the heap.
  const int64_t wide = MallocsInHotPath({32, 256, 256, 8}, 256);
  if (wide >= 0) {
    EXPECT_EQ(wide, 0);
  }
}

TEST(MlpTest, InferDoesNotAllocate) {
  Rng rng(16);
  const Mlp net({32, 256, 256, 8}, Activation::kRelu, Activation::kTanh, rng);
  InferWorkspace ws = net.MakeWorkspace();
  const MatrixXf x = RandomMatrix(32, 1, rng);
  float out[8];
  net.Infer(x.data(), out, &ws);
#ifdef CRITIQ_COUNT_MALLOCS
  const int64_t before = g_mallocs.load();
  for (int i = 0; i < 10; ++i) net.Infer(x.data(), out, &ws);
  EXPECT_EQ(g_mallocs.load() - before, 0);
#endif
}

TEST(OptimTest, AdamMatchesHandComputedSteps) {
  // y = w x + b with w = (0.5, -0.25), b = 0.1, x = (1, 2), target 0: y = 0.1, MSE 0.01,
  // dL/dy = 0.2, so dL/dw = (0.2, 0.4) and dL/db = 0.2.
  Mlp net({2, 1}, Activation::kRelu, Activation::kNone);
  net.SetParams({0.5f, -0.25f, 0.1f});
  MatrixXf x(2, 1), target = MatrixXf::Zero(1, 1), dy;
  x << 1.f, 2.f;
  Adam adam(net, {0.01f, 0.9f, 0.999f, 1e-8f});
  EXPECT_FLOAT_EQ(MseLoss(net.Forward(x), target, &dy), 0.01f);
  net.Backward(dy);
  EXPECT_EQ(net.GetGrads(), (std::vector<float>{0.2f, 0.4f, 0.2f}));
  // Step 1: m_hat = g and sqrt(v_hat) = |g|, so each parameter moves by lr against sign(g).
  adam.Step(net);
  std::vector<float> p = net.GetParams();
  EXPECT_NEAR(p[0], 0.49f, 1e-7f);
  EXPECT_NEAR(p[1], -0.26f, 1e-7f);
  EXPECT_NEAR(p[2], 0.09f, 1e-7f);
  EXPECT_EQ(adam.step_count(), 1);

  // Step 2 with the gradient (0.1, -0.3, 0.05), against the bias-corrected formula in double.
  const double g1[3] = {0.2, 0.4, 0.2}, g2[3] = {0.1, -0.3, 0.05};
  net.ZeroGrad();
  for (int i = 0; i < net.num_param_blocks(); ++i) {
    const ParamBlock blk = net.param_block(i);
    for (int64_t k = 0; k < blk.size; ++k) blk.grad[k] = static_cast<float>(g2[i == 0 ? k : 2]);
  }
  adam.Step(net);
  const std::vector<float> q = net.GetParams();
  for (int k = 0; k < 3; ++k) {
    const double m = 0.9 * (0.1 * g1[k]) + 0.1 * g2[k];
    const double v = 0.999 * (0.001 * g1[k] * g1[k]) + 0.001 * g2[k] * g2[k];
    const double m_hat = m / (1 - 0.9 * 0.9), v_hat = v / (1 - 0.999 * 0.999);
    EXPECT_NEAR(q[k], p[k] - 0.01 * m_hat / (std::sqrt(v_hat) + 1e-8), 1e-6) << k;
  }
}

TEST(OptimTest, SgdMomentumMatchesHandComputedSteps) {
  Mlp net({1, 1}, Activation::kRelu, Activation::kNone);
  net.SetParams({1.f, 0.f});
  Sgd sgd(net, {0.1f, 0.9f});
  net.param_block(0).grad[0] = 2.f;
  sgd.Step(net);  // buf = 2, w = 1 - 0.2
  EXPECT_NEAR(net.GetParams()[0], 0.8f, 1e-7f);
  sgd.Step(net);  // buf = 0.9 * 2 + 2 = 3.8, w = 0.8 - 0.38
  EXPECT_NEAR(net.GetParams()[0], 0.42f, 1e-6f);
}

TEST(OptimTest, AdamStateRoundTripContinuesBitExact) {
  Rng rng(11);
  Mlp net({3, 8, 2}, Activation::kTanh, Activation::kNone, rng);
  Adam adam(net, {1e-2f});
  const MatrixXf x = RandomMatrix(3, 10, rng), target = RandomMatrix(2, 10, rng);
  MatrixXf dy;
  const auto train = [&](Mlp& m, Adam& opt, int steps) {
    for (int i = 0; i < steps; ++i) {
      m.ZeroGrad();
      MseLoss(m.Forward(x), target, &dy);
      m.Backward(dy);
      opt.Step(m);
    }
  };
  train(net, adam, 5);
  std::stringstream checkpoint;
  net.SaveTo(checkpoint);
  adam.SaveTo(checkpoint);
  train(net, adam, 5);

  Mlp resumed = Mlp::LoadFrom(checkpoint, "checkpoint");
  Adam resumed_adam(resumed, {1e-2f});
  resumed_adam.LoadFrom(checkpoint, "checkpoint");
  EXPECT_EQ(resumed_adam.step_count(), 5);
  train(resumed, resumed_adam, 5);
  EXPECT_EQ(resumed.GetParams(), net.GetParams());
  EXPECT_EQ(resumed_adam.m(), adam.m());

  // A state for another network, a foreign stream and a truncated one are refused.
  std::stringstream state;
  adam.SaveTo(state);
  const std::string bytes = state.str();
  Mlp other({3, 9, 2}, Activation::kTanh, Activation::kNone);
  Adam other_adam(other);
  std::istringstream s1(bytes), s2("not an optimiser state"), s3(bytes.substr(0, bytes.size() - 4));
  EXPECT_THROW(other_adam.LoadFrom(s1, "a"), std::runtime_error);
  EXPECT_THROW(resumed_adam.LoadFrom(s2, "b"), std::runtime_error);
  EXPECT_THROW(resumed_adam.LoadFrom(s3, "c"), std::runtime_error);
  EXPECT_EQ(resumed_adam.step_count(), 10);  // untouched by the failed loads
}

TEST(OptimTest, AdamFitsSine) {
  // y = sin(x) on 256 points of [-pi, pi], full batch, 1-32-32-1 tanh.
  Rng rng(12);
  Mlp net({1, 32, 32, 1}, Activation::kTanh, Activation::kNone, rng);
  Adam adam(net, {1e-2f});
  MatrixXf x(1, 256), y(1, 256), dy;
  for (int i = 0; i < 256; ++i) {
    x(0, i) = static_cast<float>(-M_PI + 2.0 * M_PI * i / 255.0);
    y(0, i) = std::sin(x(0, i));
  }
  const float initial = MseLoss(net.Forward(x), y, &dy);
  float loss = initial;
  for (int step = 0; step < 1000; ++step) {
    net.ZeroGrad();
    loss = MseLoss(net.Forward(x), y, &dy);
    net.Backward(dy);
    adam.Step(net);
  }
  loss = MseLoss(net.Forward(x), y, &dy);
  // About 0.63 -> 1e-6 here: a drop of 1000 leaves a wide margin yet fails for a broken step.
  EXPECT_LT(loss, initial / 1000.f) << "initial " << initial << " final " << loss;
  EXPECT_LT(loss, 1e-4f);
}

// Weight files in a fresh directory per test.
class MlpFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::path(::testing::TempDir()) /
           ("mlp_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  static std::string ReadBytes(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  }
  static void WriteBytes(const std::string& path, const std::string& bytes) {
    std::ofstream(path, std::ios::binary) << bytes;
  }
  // The one-line message of the runtime_error that load() throws; fails the test if none.
  static std::string LoadError(const std::function<void()>& load) {
    try {
      load();
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    ADD_FAILURE() << "load did not throw";
    return "";
  }
  static void ExpectError(const std::string& message, const std::string& path, const std::string& problem) {
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(problem), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  }

  std::filesystem::path dir_;
};

TEST_F(MlpFileTest, SaveLoadRoundTripIsBitExact) {
  Rng rng(13);
  Mlp net({32, 64, 64, 8}, Activation::kRelu, Activation::kTanh, rng);
  const MatrixXf x = RandomMatrix(32, 7, rng);
  const MatrixXf y = net.Forward(x);
  net.Save(Path("net.bin"));
  Mlp loaded = Mlp::Load(Path("net.bin"));
  EXPECT_TRUE(loaded.SameArchitecture(net));
  EXPECT_EQ(loaded.Describe(), "32-64-64-8 relu/tanh");
  const MatrixXf y2 = loaded.Forward(x);
  EXPECT_EQ(std::memcmp(y.data(), y2.data(), y.size() * sizeof(float)), 0);

  Mlp into({32, 64, 64, 8}, Activation::kRelu, Activation::kTanh);
  into.LoadWeights(Path("net.bin"));
  EXPECT_EQ(into.GetParams(), net.GetParams());
  EXPECT_EQ(ReadBytes(Path("net.bin")).substr(0, 8), std::string("CRQMLP\0\1", 8));
}

TEST_F(MlpFileTest, NetworksEmbedInOneStream) {
  Rng rng(14);
  const Mlp a({3, 4, 2}, Activation::kTanh, Activation::kNone, rng);
  const Mlp b({2, 5, 1}, Activation::kRelu, Activation::kTanh, rng);
  std::stringstream s;
  a.SaveTo(s);
  b.SaveTo(s);
  s << "rest";
  const Mlp a2 = Mlp::LoadFrom(s);
  Mlp b2({2, 5, 1}, Activation::kRelu, Activation::kTanh);
  b2.LoadWeightsFrom(s);
  std::string rest;
  s >> rest;
  EXPECT_EQ(a2.GetParams(), a.GetParams());
  EXPECT_EQ(b2.GetParams(), b.GetParams());
  EXPECT_EQ(rest, "rest");
}

TEST_F(MlpFileTest, BadFilesAreRefusedWithTheirName) {
  Rng rng(15);
  Mlp net({4, 8, 2}, Activation::kRelu, Activation::kNone, rng);
  net.Save(Path("good.bin"));
  const std::string good = ReadBytes(Path("good.bin"));

  const std::string missing = Path("missing.bin");
  ExpectError(LoadError([&] { Mlp::Load(missing); }), missing, "no such file");

  WriteBytes(Path("magic.bin"), "PK\3\4 this is a zip file, not weights");
  ExpectError(LoadError([&] { Mlp::Load(Path("magic.bin")); }), Path("magic.bin"), "bad magic");

  std::string v2 = good;
  v2[8] = 2;  // the uint32 version after the magic
  WriteBytes(Path("version.bin"), v2);
  ExpectError(LoadError([&] { Mlp::Load(Path("version.bin")); }), Path("version.bin"),
              "unsupported format version 2");

  WriteBytes(Path("short_header.bin"), good.substr(0, 14));
  ExpectError(LoadError([&] { Mlp::Load(Path("short_header.bin")); }), Path("short_header.bin"), "truncated");
  WriteBytes(Path("short_magic.bin"), good.substr(0, 5));
  ExpectError(LoadError([&] { Mlp::Load(Path("short_magic.bin")); }), Path("short_magic.bin"), "truncated");
  WriteBytes(Path("short_data.bin"), good.substr(0, good.size() - 10));
  ExpectError(LoadError([&] { Mlp::Load(Path("short_data.bin")); }), Path("short_data.bin"), "truncated");

  WriteBytes(Path("trailing.bin"), good + "x");
  ExpectError(LoadError([&] { Mlp::Load(Path("trailing.bin")); }), Path("trailing.bin"), "trailing bytes");

  Mlp wider({4, 9, 2}, Activation::kRelu, Activation::kNone);
  ExpectError(LoadError([&] { wider.LoadWeights(Path("good.bin")); }), Path("good.bin"),
              "shape mismatch: the file holds 4-8-2 relu/none, this network is 4-9-2 relu/none");
  Mlp tanh_net({4, 8, 2}, Activation::kTanh, Activation::kNone);
  ExpectError(LoadError([&] { tanh_net.LoadWeights(Path("good.bin")); }), Path("good.bin"), "shape mismatch");
  for (float p : wider.GetParams()) ASSERT_EQ(p, 0.f);  // a refused load changes nothing
}

}  // namespace
}  // namespace critiq
