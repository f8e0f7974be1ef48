// Tests of the GRU layer: finite-difference gradients through the steps (parameters, inputs and
// the initial state), the single-step Infer against Forward, seeding, parameter blocks under the
// optimisers, refused shapes, and a memory a feedforward network cannot have.
#include "nn/gru.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <thread>
#include <vector>

#include "nn/mlp.h"
#include "nn/optim.h"
#include "rng.h"

namespace critiq {
namespace {

using Eigen::MatrixXf;
using Eigen::VectorXd;

MatrixXf RandomMatrix(int rows, int cols, Rng& rng, double lo = -1.0, double hi = 1.0) {
  MatrixXf m(rows, cols);
  for (int64_t k = 0; k < m.size(); ++k) m.data()[k] = static_cast<float>(rng.Uniform(lo, hi));
  return m;
}

double Dot(const MatrixXf& r, const MatrixXf& y) { return (r.cast<double>().array() * y.cast<double>().array()).sum(); }

// Central differences of f with respect to the n floats at p.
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

double RelError(const VectorXd& analytic, const VectorXd& numeric) {
  const double scale = std::max({analytic.norm(), numeric.norm(), 1e-12});
  return (analytic - numeric).norm() / scale;
}

VectorXd AsVector(const float* p, int64_t n) { return Eigen::Map<const Eigen::VectorXf>(p, n).cast<double>(); }

// A loss on every step's output, and one on the last step's alone (the gradient enters only
// there and must flow back through every step).
TEST(GruTest, GradientsMatchFiniteDifferencesThroughTheSteps) {
  for (const bool last_only : {false, true}) {
    Rng rng(7);
    const int in = 3, hidden = 5, steps = 6, batch = 4;
    Gru gru(in, hidden, rng);
    MatrixXf x = RandomMatrix(in, steps * batch, rng, -2, 2), h0 = RandomMatrix(hidden, batch, rng);
    MatrixXf r = RandomMatrix(hidden, steps * batch, rng);
    if (last_only) r.leftCols((steps - 1) * batch).setZero();
    const auto f = [&] { return Dot(r, gru.Forward(x, h0, steps)); };
    gru.ZeroGrad();
    gru.Forward(x, h0, steps);
    const MatrixXf dx = gru.Backward(r);
    const MatrixXf dh0 = gru.dh0();
    EXPECT_LT(RelError(AsVector(dx.data(), dx.size()), NumericGrad(f, x.data(), x.size())), 1e-2) << last_only;
    EXPECT_LT(RelError(AsVector(dh0.data(), dh0.size()), NumericGrad(f, h0.data(), h0.size())), 1e-2) << last_only;
    EXPECT_GT(dh0.norm(), 1e-4) << "the last step's gradient reaches the initial state";
    const std::vector<float> grads = gru.GetGrads();
    std::vector<float> params = gru.GetParams();
    const auto f_params = [&] {
      gru.SetParams(params);
      return Dot(r, gru.Forward(x, h0, steps));
    };
    const VectorXd numeric = NumericGrad(f_params, params.data(), params.size());
    EXPECT_LT(RelError(AsVector(grads.data(), grads.size()), numeric), 1e-2) << last_only;
  }
}

// Gradients add up over Backward calls until ZeroGrad, as the Mlp's do.
TEST(GruTest, GradientsAccumulateUntilZeroed) {
  Rng rng(8);
  Gru gru(2, 4, rng);
  const MatrixXf x = RandomMatrix(2, 3 * 2, rng), h0 = MatrixXf::Zero(4, 2), r = RandomMatrix(4, 6, rng);
  gru.ZeroGrad();
  gru.Forward(x, h0, 3);
  gru.Backward(r);
  const std::vector<float> once = gru.GetGrads();
  gru.Forward(x, h0, 3);
  gru.Backward(r);
  const std::vector<float> twice = gru.GetGrads();
  for (size_t k = 0; k < once.size(); ++k) EXPECT_FLOAT_EQ(twice[k], 2 * once[k]);
  gru.ZeroGrad();
  for (float g : gru.GetGrads()) EXPECT_EQ(g, 0.f);
}

// Infer, one sample a step from many threads at once, follows Forward's outputs (a matrix-vector
// product where Forward multiplies the batch: the same up to rounding).
TEST(GruTest, InferStepByStepMatchesForward) {
  Rng rng(9);
  const int in = 4, hidden = 16, steps = 10, batch = 3;
  Gru gru(in, hidden, rng);
  const MatrixXf x = RandomMatrix(in, steps * batch, rng), h0 = RandomMatrix(hidden, batch, rng);
  const MatrixXf h = gru.Forward(x, h0, steps);
  std::vector<std::thread> threads;
  std::vector<double> worst(batch, 0.0);
  for (int j = 0; j < batch; ++j) {
    threads.emplace_back([&, j] {
      std::vector<float> ws = gru.MakeWorkspace();
      Eigen::VectorXf state = h0.col(j);
      for (int t = 0; t < steps; ++t) {
        const Eigen::VectorXf xt = x.col(t * batch + j);
        gru.Infer(xt.data(), state.data(), &ws);
        worst[j] = std::max(worst[j], static_cast<double>((state - h.col(t * batch + j)).cwiseAbs().maxCoeff()));
      }
    });
  }
  for (auto& t : threads) t.join();
  for (int j = 0; j < batch; ++j) EXPECT_LT(worst[j], 1e-5) << "sample " << j;
}

// torch.nn.GRU's init bound 1/sqrt(hidden); the same seed gives the same weights.
TEST(GruTest, InitIsSeededAndBounded) {
  Rng a(3), b(3), c(4);
  const Gru g1(5, 25, a), g2(5, 25, b), g3(5, 25, c);
  EXPECT_EQ(g1.GetParams(), g2.GetParams());
  EXPECT_NE(g1.GetParams(), g3.GetParams());
  float most = 0.f;
  for (float p : g1.GetParams()) most = std::max(most, std::abs(p));
  EXPECT_LE(most, 0.2f);
  EXPECT_GT(most, 0.19f);
  EXPECT_EQ(g1.NumParams(), 3 * 25 * (5 + 25 + 2));
  EXPECT_EQ(static_cast<int64_t>(g1.GetParams().size()), g1.NumParams());
  EXPECT_EQ(g1.Describe(), "gru 5-25");
}

TEST(GruTest, ShapeErrorsThrow) {
  Gru gru(3, 4);
  EXPECT_THROW(gru.Forward(MatrixXf::Zero(2, 6), MatrixXf::Zero(4, 2), 3), std::invalid_argument);  // rows
  EXPECT_THROW(gru.Forward(MatrixXf::Zero(3, 7), MatrixXf::Zero(4, 2), 3), std::invalid_argument);  // not T x B
  EXPECT_THROW(gru.Forward(MatrixXf::Zero(3, 6), MatrixXf::Zero(4, 3), 3), std::invalid_argument);  // h0's batch
  EXPECT_THROW(gru.Backward(MatrixXf::Zero(4, 6)), std::logic_error);  // before Forward
  gru.Forward(MatrixXf::Zero(3, 6), MatrixXf::Zero(4, 2), 3);
  EXPECT_THROW(gru.Backward(MatrixXf::Zero(4, 5)), std::invalid_argument);
  EXPECT_THROW(gru.SetParams(std::vector<float>(3)), std::invalid_argument);
  EXPECT_THROW(Gru(0, 4), std::invalid_argument);
}

// Remembering: the target at the last of 10 steps is the sign of the first step's input, every
// other input noise. A GRU with a linear readout, trained by Adam on the last step's MSE, learns
// it; the best a memoryless predictor (of the last input) can do is the target's variance, 1,
// and an MLP of the last input trained alike stays there. Here, after 600 steps: the GRU's MSE
// 3e-6 / 5e-6 / 8e-6 (seeds 0-2), the MLP's 1.02 / 1.09 / 0.98.
TEST(GruTest, AdamTeachesItToRememberTheFirstInput) {
  for (uint64_t seed = 0; seed < 3; ++seed) {
    Rng rng(seed);
    const int steps = 10, batch = 32, hidden = 16;
    Gru gru(1, hidden, rng);
    Mlp head({hidden, 1}, Activation::kNone, Activation::kNone, rng);
    Adam opt_gru(gru, {1e-2f}), opt_head(head, {1e-2f});
    const MatrixXf h0 = MatrixXf::Zero(hidden, batch);
    auto batch_of = [&](MatrixXf* x, MatrixXf* target) {
      *x = RandomMatrix(1, steps * batch, rng);
      target->resize(1, batch);
      for (int j = 0; j < batch; ++j) {
        (*x)(0, j) = rng.Uniform(0, 1) < 0.5 ? -1.f : 1.f;
        (*target)(0, j) = (*x)(0, j);
      }
    };
    double mse = 0;
    for (int it = 0; it < 600; ++it) {
      MatrixXf x, target, dpred;
      batch_of(&x, &target);
      const MatrixXf& h = gru.Forward(x, h0, steps);
      const MatrixXf last = h.rightCols(batch);
      mse = MseLoss(head.Forward(last), target, &dpred);
      gru.ZeroGrad();
      head.ZeroGrad();
      MatrixXf dh = MatrixXf::Zero(hidden, steps * batch);
      dh.rightCols(batch) = head.Backward(dpred);
      gru.Backward(dh);
      opt_gru.Step(gru);
      opt_head.Step(head);
    }
    // The control: an MLP of the last step's input alone, trained the same way.
    Mlp memoryless({1, hidden, 1}, Activation::kTanh, Activation::kNone, rng);
    Adam opt_memoryless(memoryless, {1e-2f});
    double control = 0;
    for (int it = 0; it < 600; ++it) {
      MatrixXf x, target, dpred;
      batch_of(&x, &target);
      control = MseLoss(memoryless.Forward(x.rightCols(batch)), target, &dpred);
      memoryless.ZeroGrad();
      memoryless.Backward(dpred);
      opt_memoryless.Step(memoryless);
    }
    std::printf("seed %llu: last batch's MSE %.2g (the memoryless MLP's %.2f)\n",
                static_cast<unsigned long long>(seed), mse, control);
    EXPECT_LT(mse, 0.1) << "seed " << seed;
    EXPECT_GT(control, 0.5) << "seed " << seed;
  }
}

}  // namespace
}  // namespace critiq
