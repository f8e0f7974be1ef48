// The layers' activations (forward and backward) and the losses of mlp.h.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "nn/mlp.h"

#if defined(__SSE2__)
#include <immintrin.h>
#endif

namespace critiq {
namespace {

void CheckShape(const Eigen::MatrixXf& a, const Eigen::MatrixXf& b, const char* what) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    throw std::invalid_argument(std::string(what) + ": shapes differ (" + std::to_string(a.rows()) +
                                "x" + std::to_string(a.cols()) + " vs " + std::to_string(b.rows()) +
                                "x" + std::to_string(b.cols()) + ")");
  }
}

}  // namespace

// dz = dy where z > 0, else 0. Eigen 3.4 does not vectorise select() and GCC -O2 leaves the
// plain loop scalar, which made this 10% of a training step: AVX-512 (16 lanes) or AVX (8)
// where the build has it, then SSE (in every x86-64 target), then scalar for the rest.
void ReluBackward(const Eigen::MatrixXf& z, const Eigen::MatrixXf& dy, Eigen::MatrixXf* dz) {
  dz->resize(z.rows(), z.cols());
  const int64_t n = z.size();
  const float* zp = z.data();
  const float* g = dy.data();
  float* d = dz->data();
  int64_t i = 0;
#if defined(__AVX512F__)
  const __m512 zero16 = _mm512_setzero_ps();
  for (; i + 16 <= n; i += 16) {
    const __mmask16 positive = _mm512_cmp_ps_mask(_mm512_loadu_ps(zp + i), zero16, _CMP_GT_OQ);
    _mm512_storeu_ps(d + i, _mm512_maskz_loadu_ps(positive, g + i));
  }
#endif
#if defined(__AVX__)
  const __m256 zero8 = _mm256_setzero_ps();
  for (; i + 8 <= n; i += 8) {
    const __m256 positive = _mm256_cmp_ps(_mm256_loadu_ps(zp + i), zero8, _CMP_GT_OQ);
    _mm256_storeu_ps(d + i, _mm256_and_ps(positive, _mm256_loadu_ps(g + i)));
  }
#endif
#if defined(__SSE2__)
  const __m128 zero = _mm_setzero_ps();
  for (; i + 4 <= n; i += 4) {
    const __m128 positive = _mm_cmpgt_ps(_mm_loadu_ps(zp + i), zero);
    _mm_storeu_ps(d + i, _mm_and_ps(positive, _mm_loadu_ps(g + i)));
  }
#endif
  for (; i < n; ++i) d[i] = zp[i] > 0.f ? g[i] : 0.f;
}

const char* ActivationName(Activation act) { return NameOf(act); }

Activation ParseActivation(const std::string& name) { return ParseEnum<Activation>(name, "activation"); }

void ActivationForward(Activation act, const Eigen::MatrixXf& z, Eigen::MatrixXf* y) {
  switch (act) {
    case Activation::kNone: *y = z; break;
    case Activation::kRelu: *y = z.cwiseMax(0.f); break;
    case Activation::kTanh: *y = z.array().tanh().matrix(); break;
  }
}

void ActivationBackward(Activation act, const Eigen::MatrixXf& z, const Eigen::MatrixXf& y,
                        const Eigen::MatrixXf& dy, Eigen::MatrixXf* dz) {
  CheckShape(z, dy, "ActivationBackward");
  switch (act) {
    case Activation::kNone: *dz = dy; break;
    case Activation::kRelu: ReluBackward(z, dy, dz); break;
    case Activation::kTanh: *dz = (dy.array() * (1.f - y.array().square())).matrix(); break;
  }
}

float MseLoss(const Eigen::MatrixXf& pred, const Eigen::MatrixXf& target, Eigen::MatrixXf* dpred) {
  CheckShape(pred, target, "MseLoss");
  const float n = static_cast<float>(pred.size());
  // The loss first, so that dpred may be pred itself.
  const float loss = (pred - target).squaredNorm() / n;
  *dpred = (2.f / n) * (pred - target);
  return loss;
}

float WelschLoss(const Eigen::MatrixXf& pred, const Eigen::MatrixXf& target, float scale,
                 Eigen::MatrixXf* dpred) {
  CheckShape(pred, target, "WelschLoss");
  const float n = static_cast<float>(pred.size());
  const float s2 = scale * scale;
  *dpred = pred - target;  // elementwise, so dpred may be pred itself
  double loss = 0.0;
  for (Eigen::Index j = 0; j < dpred->cols(); ++j) {
    const float x = -dpred->col(j).squaredNorm() / s2;
    const float w = std::exp(x);
    loss -= s2 * std::expm1(x);  // s2 (1 - w), without the cancellation at a large scale
    dpred->col(j) *= 2.f * w / n;
  }
  return static_cast<float>(loss / n);
}

float BceWithLogitsLoss(const Eigen::MatrixXf& logits, const Eigen::MatrixXf& target,
                        Eigen::MatrixXf* dlogits) {
  CheckShape(logits, target, "BceWithLogitsLoss");
  const int64_t n = logits.size();
  dlogits->resize(logits.rows(), logits.cols());
  const float* x = logits.data();
  const float* t = target.data();
  float* d = dlogits->data();
  double sum = 0.0;
  for (int64_t i = 0; i < n; ++i) {
    // e = exp(-|x|) never overflows; both the loss and the sigmoid are written in terms of it.
    const float e = std::exp(-std::abs(x[i]));
    sum += std::max(x[i], 0.f) - x[i] * t[i] + std::log1p(e);
    const float sigmoid = x[i] >= 0.f ? 1.f / (1.f + e) : e / (1.f + e);
    d[i] = (sigmoid - t[i]) / static_cast<float>(n);
  }
  return static_cast<float>(sum / n);
}

}  // namespace critiq
