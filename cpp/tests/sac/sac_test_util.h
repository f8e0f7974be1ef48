// What the SAC tests share (sac_test.cc, recurrent_sac_test.cc): a small agent's settings and
// the gradient check, directional finite differences of a loss.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "rng.h"
#include "sac/sac.h"

namespace critiq::testutil {

// 16 x 16 networks, alpha 0.3, gamma 0.99.
inline SacConfig SmallConfig() {
  SacConfig c;
  c.hidden = {16, 16};
  c.init_alpha = 0.3f;
  c.gamma = 0.99f;
  return c;
}

// Directional finite differences of a loss along random parameter directions (ReLU kinks make
// single coordinates noisy; a direction averages over them).
// `net`: an Mlp or a Gru (GetParams, SetParams, GetGrads). abs_tol: the absolute part of the
// tolerance (beside 3% of the gradient and the losses' rounding).
template <typename Net, typename Loss>
void CheckGradient(Net& net, Loss loss, const char* what, double abs_tol = 1e-4) {
  const std::vector<float> p0 = net.GetParams();
  loss();
  const std::vector<float> g = net.GetGrads();
  Rng dir_rng(7);
  // A step of h can cross a ReLU kink, where the central difference is wrong by a jump; which
  // directions cross one depends on the compiler's rounding. One miss of four is allowed.
  int misses = 0;
  for (int trial = 0; trial < 4; ++trial) {
    std::vector<float> d(p0.size());
    double norm = 0.0;
    for (float& v : d) {
      v = static_cast<float>(dir_rng.Normal());
      norm += v * v;
    }
    double analytic = 0.0;
    for (size_t i = 0; i < d.size(); ++i) {
      d[i] /= static_cast<float>(std::sqrt(norm));
      analytic += static_cast<double>(d[i]) * g[i];
    }
    const float h = 1e-3f;
    std::vector<float> p = p0;
    for (size_t i = 0; i < p.size(); ++i) p[i] = p0[i] + h * d[i];
    net.SetParams(p);
    const double up = loss();
    for (size_t i = 0; i < p.size(); ++i) p[i] = p0[i] - h * d[i];
    net.SetParams(p);
    const double down = loss();
    net.SetParams(p0);
    const double numeric = (up - down) / (2.0 * h);
    // The losses are float sums: their rounding (which differs between compilers and CPUs)
    // moves the central difference by about float epsilon x |loss| / h.
    const double rounding = 1e-7 * (std::abs(up) + std::abs(down)) / h;
    if (std::abs(numeric - analytic) > 0.03 * std::abs(analytic) + abs_tol + rounding) {
      ++misses;
      std::printf("%s direction %d: numeric %g, analytic %g\n", what, trial, numeric, analytic);
    }
    if (std::getenv("SAC_TEST_VERBOSE")) std::printf("%s %g %g\n", what, numeric, analytic);
  }
  EXPECT_LE(misses, 1) << what;
}

}  // namespace critiq::testutil
