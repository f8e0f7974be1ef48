// AVX-512 kernels of the dense layers' products (dense_kernels.h).
#include "nn/dense_kernels.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace critiq::dense {
namespace {

#if defined(__AVX512F__)

// One tile of C: MV vectors of 16 rows (the last one masked by `last`) by NC columns, all in
// registers (MV x NC accumulators; 4 x 6 leaves 3 of the 32 for A and B). k runs innermost, one
// fused multiply-add per accumulator and step, so A's column and B's row are read once a tile.
template <int MV, int NC>
inline void Tile(const Product& p, int i0, int j0, __mmask16 last) {
  __m512 acc[MV][NC];
  #pragma GCC unroll 8
  for (int c = 0; c < NC; ++c) {
    const float* cc = p.c + (j0 + c) * p.ldc + i0;
    #pragma GCC unroll 8
    for (int v = 0; v < MV; ++v) {
      const __mmask16 mk = v == MV - 1 ? last : __mmask16(0xFFFF);
      if (p.bias) {
        acc[v][c] = _mm512_maskz_loadu_ps(mk, p.bias + i0 + 16 * v);
      } else if (p.accumulate) {
        acc[v][c] = _mm512_maskz_loadu_ps(mk, cc + 16 * v);
      } else {
        acc[v][c] = _mm512_setzero_ps();
      }
    }
  }
  // With k = 0 nothing is read, and A or B may be empty (null): no offset from a null pointer.
  const float* a = p.k > 0 ? p.a + i0 : p.a;
  const float* b = p.k > 0 ? p.b + j0 * p.b_col : p.b;
  for (int kk = 0; kk < p.k; ++kk) {
    __m512 av[MV];
    #pragma GCC unroll 8
    for (int v = 0; v < MV; ++v) {
      av[v] = v == MV - 1 ? _mm512_maskz_loadu_ps(last, a + 16 * v) : _mm512_loadu_ps(a + 16 * v);
    }
    #pragma GCC unroll 8
    for (int c = 0; c < NC; ++c) {
      const __m512 bv = _mm512_set1_ps(b[c * p.b_col]);
      #pragma GCC unroll 8
      for (int v = 0; v < MV; ++v) acc[v][c] = _mm512_fmadd_ps(av[v], bv, acc[v][c]);
    }
    a += p.lda;
    b += p.b_row;
  }
  const __m512 zero = _mm512_setzero_ps();
  #pragma GCC unroll 8
  for (int c = 0; c < NC; ++c) {
    const int64_t col = (j0 + c) * p.ldc + i0;
    #pragma GCC unroll 8
    for (int v = 0; v < MV; ++v) {
      const __mmask16 mk = v == MV - 1 ? last : __mmask16(0xFFFF);
      __m512 r = acc[v][c];
      if (p.relu_mask) {
        const __mmask16 pos = _mm512_cmp_ps_mask(_mm512_maskz_loadu_ps(mk, p.relu_mask + col + 16 * v),
                                                 zero, _CMP_GT_OQ);
        r = _mm512_maskz_mov_ps(pos, r);
      }
      _mm512_mask_storeu_ps(p.c + col + 16 * v, mk, r);
      if (p.relu_out) _mm512_mask_storeu_ps(p.relu_out + col + 16 * v, mk, _mm512_max_ps(r, zero));
    }
  }
}

constexpr int kCols = 6;

template <int MV>
void RowBlock(const Product& p, int i0, __mmask16 last) {
  int j0 = 0;
  for (; j0 + kCols <= p.n; j0 += kCols) Tile<MV, kCols>(p, i0, j0, last);
  switch (p.n - j0) {
    case 1: Tile<MV, 1>(p, i0, j0, last); break;
    case 2: Tile<MV, 2>(p, i0, j0, last); break;
    case 3: Tile<MV, 3>(p, i0, j0, last); break;
    case 4: Tile<MV, 4>(p, i0, j0, last); break;
    case 5: Tile<MV, 5>(p, i0, j0, last); break;
    default: break;
  }
}

void MultiplyAvx512(const Product& p) {
  // Row blocks of 64 (4 vectors), then one of 1-3 vectors with the last masked.
  int i0 = 0;
  for (; i0 + 64 <= p.m; i0 += 64) RowBlock<4>(p, i0, 0xFFFF);
  const int rest = p.m - i0;
  if (rest == 0) return;
  const int vectors = (rest + 15) / 16;
  const __mmask16 last = rest % 16 == 0 ? __mmask16(0xFFFF) : __mmask16((1u << (rest % 16)) - 1);
  switch (vectors) {
    case 1: RowBlock<1>(p, i0, last); break;
    case 2: RowBlock<2>(p, i0, last); break;
    default: RowBlock<3>(p, i0, last); break;
  }
}

#endif

[[maybe_unused]] void MultiplyPlain(const Product& p) {
  for (int j = 0; j < p.n; ++j) {
    for (int i = 0; i < p.m; ++i) {
      float s = p.bias ? p.bias[i] : p.accumulate ? p.c[j * p.ldc + i] : 0.f;
      for (int kk = 0; kk < p.k; ++kk) s += p.a[kk * p.lda + i] * p.b[kk * p.b_row + j * p.b_col];
      const int64_t at = j * p.ldc + i;
      if (p.relu_mask && !(p.relu_mask[at] > 0.f)) s = 0.f;
      p.c[at] = s;
      if (p.relu_out) p.relu_out[at] = s > 0.f ? s : 0.f;
    }
  }
}

}  // namespace

void Multiply(const Product& p) {
  if (p.m <= 0 || p.n <= 0) return;
#if defined(__AVX512F__)
  MultiplyAvx512(p);
#else
  MultiplyPlain(p);
#endif
}

}  // namespace critiq::dense
