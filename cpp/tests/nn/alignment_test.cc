// Where a buffer lies must not change a number: Eigen computes an unaligned destination's first
// and last elements in scalar code, whose rounding can differ by an ulp from the vectorised
// body's (its logistic below -9 does, for about a third of the arguments). So the single-sample
// paths (Mlp::Infer, Gru::Infer) must give the same bits whatever the addresses of the caller's
// buffers and workspace modulo the vector width, and the optimisers' state must lie aligned (a
// run's heap layout moves with its folder's path and with a resume: a recurrent ReTRy run once
// parted on it). Each case runs the addresses against the first one, bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>
#include <vector>

#include "nn/gru.h"
#include "nn/mlp.h"
#include "nn/optim.h"
#include "rng.h"

namespace critiq {
namespace {

constexpr int kOffsets = 8;  // floats: every position in a 32-byte vector
constexpr int kSamples = 2000;

// A value of magnitude 10^-7 .. 3 (log-uniform), either sign: small states and arguments as
// well as large ones.
float Spread(Rng& rng) {
  const double mag = std::pow(10.0, rng.Uniform(-7.0, 0.5));
  return static_cast<float>(rng.Uniform() < 0.5 ? -mag : mag);
}

// A buffer of n floats at `offset` floats past a 64-byte boundary.
class OffsetBuffer {
 public:
  OffsetBuffer(size_t n, int offset) : store_(n + 32), offset_(offset) {
    const auto base = reinterpret_cast<uintptr_t>(store_.data());
    const size_t skip = ((64 - base % 64) % 64) / sizeof(float);
    p_ = store_.data() + skip + offset_;
  }
  float* data() { return p_; }

 private:
  std::vector<float> store_;
  int offset_;
  float* p_;
};

// Units whose update gate saturates: z's argument below -9, where Eigen's vectorised logistic
// and its scalar one part in the last bit for about a third of the arguments (measured here,
// Eigen 3.4, AVX2). With W = 0 and n's biases 0 each unit's next state is z h: z's bit shows.
// (The defect's case: a trained GRU's unit with z's argument -9.4.)
void SaturatingGates(Rng& rng, int in, int hidden, std::vector<float>* params) {
  const int H = hidden;
  std::fill(params->begin(), params->end(), 0.f);
  float* b_ih = params->data() + static_cast<size_t>(3) * H * (in + H);
  float* b_hh = b_ih + 3 * H;
  for (int j = 0; j < H; ++j) {
    b_ih[j] = static_cast<float>(rng.Uniform(-1.0, 1.0));        // r: anything
    b_ih[H + j] = static_cast<float>(rng.Uniform(-20.0, -9.0));  // z: saturated
    b_hh[H + j] = static_cast<float>(rng.Uniform(-0.5, 0.5));
  }
}

// A vector of n floats whose data() is `mod32` bytes past a 32-byte boundary (0 or 16: where
// glibc's malloc may put it), found by allocating until one lands there (the misses are kept in
// `keep` so the heap cannot hand their blocks back). An allocator that never puts it there
// (AddressSanitizer's aligns more) cannot show the defect: then the last one tried.
std::vector<float> VectorAt(size_t n, int mod32, std::vector<std::vector<float>>* keep) {
  for (int attempt = 0;; ++attempt) {
    std::vector<float> v(n + attempt % 4);
    v.resize(n);
    if (reinterpret_cast<uintptr_t>(v.data()) % 32 == static_cast<uintptr_t>(mod32) || attempt == 256) return v;
    keep->push_back(std::move(v));
  }
}

TEST(AlignmentTest, GruInferIsTheSameAtEveryAddress) {
  const int in = 16, hidden = 64;  // drawer's features, the memory students' 64 units
  Gru gru(in, hidden);
  std::vector<float> params(gru.NumParams());
  std::vector<std::vector<float>> ref;  // offset 0's states
  for (int o = 0; o < kOffsets; ++o) {
    OffsetBuffer x(in, o), h(hidden, o);
    // The workspace (a std::vector: wherever the heap has room) at 0 or 16 bytes mod 32.
    std::vector<std::vector<float>> keep;
    std::vector<float> ws = VectorAt(gru.MakeWorkspace().size(), 16 * (o % 2), &keep);
    Rng data(11);
    for (int s = 0; s < kSamples; ++s) {
      const bool saturating = s % 10 == 0;
      if (saturating) {
        SaturatingGates(data, in, hidden, &params);
      } else if (s % 10 == 1) {
        for (float& w : params) w = 0.3f * Spread(data);
      }
      if (s % 10 < 2) gru.SetParams(params);
      for (int k = 0; k < in; ++k) x.data()[k] = Spread(data);
      for (int k = 0; k < hidden; ++k) h.data()[k] = saturating ? static_cast<float>(data.Uniform(-1.0, 1.0)) : Spread(data);
      gru.Infer(x.data(), h.data(), &ws);
      std::vector<float> out(h.data(), h.data() + hidden);
      if (o == 0) {
        ref.push_back(out);
      } else {
        ASSERT_EQ(0, std::memcmp(out.data(), ref[s].data(), sizeof(float) * hidden))
            << "offset " << o << " floats, sample " << s << (saturating ? " (saturating gates)" : "");
      }
    }
  }
}

TEST(AlignmentTest, MlpInferIsTheSameAtEveryAddress) {
  Rng rng(8);
  for (Activation act : {Activation::kTanh, Activation::kRelu}) {
    Mlp net({21, 60, 60, 6}, act, Activation::kTanh);
    std::vector<float> params(net.NumParams());
    for (float& w : params) w = 0.3f * Spread(rng);
    net.SetParams(params);
    std::vector<std::vector<float>> ref;
    for (int o = 0; o < kOffsets; ++o) {
      OffsetBuffer x(21, o), y(6, o);
      std::vector<std::vector<float>> keep;
      InferWorkspace ws = net.MakeWorkspace();
      ws.a = VectorAt(ws.a.size(), 16 * (o % 2), &keep);
      ws.b = VectorAt(ws.b.size(), 16 * ((o / 2) % 2), &keep);
      Rng data(12);
      for (int s = 0; s < kSamples; ++s) {
        for (int k = 0; k < 21; ++k) x.data()[k] = Spread(data);
        net.Infer(x.data(), y.data(), &ws);
        std::vector<float> out(y.data(), y.data() + 6);
        if (o == 0) {
          ref.push_back(out);
        } else {
          ASSERT_EQ(0, std::memcmp(out.data(), ref[s].data(), sizeof(float) * 6))
              << "offset " << o << " floats, sample " << s;
        }
      }
    }
  }
}

// The optimisers' state (the moments, the momentum) is where Eigen finds it aligned, made or
// reloaded: its elementwise steps then take the same paths wherever the heap puts it.
TEST(AlignmentTest, OptimiserStateIsAligned) {
  Rng rng(9);
  Mlp net({13, 37, 5}, Activation::kTanh, Activation::kNone, rng);
  std::vector<std::vector<float>> keep;
  for (int k = 0; k < 16; ++k) {
    keep.emplace_back(k * 4 + 1);  // moves the heap's next blocks
    Adam adam(net, AdamConfig{});
    EXPECT_EQ(0u, reinterpret_cast<uintptr_t>(adam.m().data()) % 32);
    EXPECT_EQ(0u, reinterpret_cast<uintptr_t>(adam.v().data()) % 32);
    std::stringstream file;
    adam.SaveTo(file);
    adam.LoadFrom(file, "memory");
    EXPECT_EQ(0u, reinterpret_cast<uintptr_t>(adam.m().data()) % 32);
    EXPECT_EQ(0u, reinterpret_cast<uintptr_t>(adam.v().data()) % 32);
  }
}

}  // namespace
}  // namespace critiq
