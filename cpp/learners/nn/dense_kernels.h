// The dense layers' matrix products as register-blocked AVX-512 kernels, without Eigen's packing
// and with the bias, ReLU and ReLU's backward mask applied where the product is stored.
//
// Mlp (mlp.cc) routes its products here only in AVX-512 builds (x86-64-v4, where kFastDense is
// true). Elsewhere it keeps Eigen's products, whose arithmetic made the committed results: an
// x86-64-v3 build repeats them byte for byte. The kernels sum in a different order than Eigen,
// so a v4 build's numbers differ from a v3 build's; each is reproducible on its own.
#pragma once

#include <cstdint>

namespace critiq::dense {

#if defined(__AVX512F__)
inline constexpr bool kFastDense = true;
#else
inline constexpr bool kFastDense = false;
#endif

// C (m x n, column-major, column stride ldc) = init + A B, where A (m x k) is column-major with
// column stride lda and B's element (kk, j) is b[kk * b_row + j * b_col] (so B or B^T, either
// layout). init is the bias (m values, one per row) if given, else C itself if accumulate,
// else zero. If relu_out is given, max(C, 0) is written there too (same layout as C); if
// relu_mask is given, an element of C is stored as 0 where relu_mask (same layout) is <= 0.
struct Product {
  int m = 0, n = 0, k = 0;
  const float* a = nullptr;
  int64_t lda = 0;
  const float* b = nullptr;
  int64_t b_row = 0, b_col = 0;
  float* c = nullptr;
  int64_t ldc = 0;
  const float* bias = nullptr;
  bool accumulate = false;
  float* relu_out = nullptr;
  const float* relu_mask = nullptr;
};

// Any shape (m, n, k >= 0). AVX-512 kernels where the build has them, else plain loops (k in
// order from init; Mlp does not call it on those builds).
void Multiply(const Product& p);

}  // namespace critiq::dense
