#include "qp/detail/avx2_kernels.hpp"

#include "nmpc/core/cpu_features.hpp"
#include "nmpc/core/dense_lu.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>

#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
#define NMPC_AVX2_KERNELS 1
#include <immintrin.h>
#else
#define NMPC_AVX2_KERNELS 0
#endif

namespace nmpc::detail::avx2 {

#if NMPC_AVX2_KERNELS

namespace {

const bool kSupported = cpu_has_avx2_fma();
std::atomic<bool> g_enabled{kSupported};

#define NMPC_AVX2 __attribute__((target("avx2,fma")))
#define NMPC_AVX2_INLINE __attribute__((target("avx2,fma"), always_inline)) inline
// The loops over a block's registers must unroll completely (GCC at -O2 does not by itself), or
// the accumulators live in memory.
#if defined(__clang__)
#define NMPC_REGS _Pragma("unroll")
#define NMPC_LU_ROWS _Pragma("unroll")
#else
#define NMPC_REGS _Pragma("GCC unroll 8")
#define NMPC_LU_ROWS _Pragma("GCC unroll 12")  // lu_solve_small's rows, up to 12
#endif

// The lanes of rows r0 .. r0 + 3 that are below m and at least lo.
NMPC_AVX2_INLINE __m256i row_mask(Index r0, Index m, Index lo) {
  const __m256i idx = _mm256_add_epi64(_mm256_set1_epi64x(r0), _mm256_set_epi64x(3, 2, 1, 0));
  const __m256i below_m = _mm256_cmpgt_epi64(_mm256_set1_epi64x(m), idx);
  const __m256i from_lo = _mm256_cmpgt_epi64(idx, _mm256_set1_epi64x(lo - 1));
  return _mm256_and_si256(below_m, from_lo);
}

// acc = A(rows, 0:k) B(0:k, cols) for MV x 4 rows and NR columns: MV * NR accumulators in
// registers, A's column entries loaded as vectors, B's entries broadcast. Masked: A's rows past
// the matrix are not read (amask).
template <int MV, int NR, bool Masked>
NMPC_AVX2_INLINE void block(Index k, const double* A, Index lda, const double* B, Index rs, Index cs,
                            const __m256i* amask, __m256d (&acc)[MV][NR]) {
  NMPC_REGS
  for (int v = 0; v < MV; ++v) {
    NMPC_REGS
    for (int c = 0; c < NR; ++c) acc[v][c] = _mm256_setzero_pd();
  }
  for (Index l = 0; l < k; ++l) {
    const double* a = A + l * lda;
    const double* b = B + l * rs;
    __m256d av[MV];
    NMPC_REGS
    for (int v = 0; v < MV; ++v) {
      av[v] = Masked ? _mm256_maskload_pd(a + 4 * v, amask[v]) : _mm256_loadu_pd(a + 4 * v);
    }
    NMPC_REGS
    for (int c = 0; c < NR; ++c) {
      const __m256d bc = _mm256_broadcast_sd(b + c * cs);
      NMPC_REGS
      for (int v = 0; v < MV; ++v) acc[v][c] = _mm256_fmadd_pd(av[v], bc, acc[v][c]);
    }
  }
}

// C(rows i0.., cols j0..) += alpha acc (= alpha acc without `accumulate`), only rows below m
// (and with `lower` at least the column).
template <int MV, int NR>
NMPC_AVX2_INLINE void add_block(const __m256d (&acc)[MV][NR], double alpha, double* C, Index ldc,
                                Index i0, Index j0, Index m, bool lower, bool masked, bool accumulate) {
  const __m256d al = _mm256_set1_pd(alpha);
  NMPC_REGS
  for (int c = 0; c < NR; ++c) {
    NMPC_REGS
    for (int v = 0; v < MV; ++v) {
      const Index r0 = i0 + 4 * v;
      double* p = C + r0 + (j0 + c) * ldc;
      if (masked) {
        const __m256i mk = row_mask(r0, m, lower ? j0 + c : 0);
        const __m256d old = accumulate ? _mm256_maskload_pd(p, mk) : _mm256_setzero_pd();
        _mm256_maskstore_pd(p, mk, _mm256_fmadd_pd(al, acc[v][c], old));
      } else {
        const __m256d old = accumulate ? _mm256_loadu_pd(p) : _mm256_setzero_pd();
        _mm256_storeu_pd(p, _mm256_fmadd_pd(al, acc[v][c], old));
      }
    }
  }
}

// Columns j0 .. j0 + NR - 1 of C += alpha A B, row block by row block (8 rows, the last one
// masked); with `lower` from row j0 on.
template <int NR>
NMPC_AVX2 void column_block(Index m, Index k, double alpha, const double* A, Index lda,
                            const double* B, Index rs, Index cs, double* C, Index ldc, Index j0,
                            bool lower, bool accumulate) {
  const double* b = B + j0 * cs;
  for (Index i0 = lower ? j0 : 0; i0 < m; i0 += 8) {
    const Index rows = m - i0;
    const bool diagonal = lower && i0 < j0 + NR;  // the block holds entries above the diagonal
    const double* a = A + i0;
    if (rows >= 8) {
      __m256d acc[2][NR];
      block<2, NR, false>(k, a, lda, b, rs, cs, nullptr, acc);
      add_block<2, NR>(acc, alpha, C, ldc, i0, j0, m, lower, diagonal, accumulate);
    } else if (rows > 4) {
      const __m256i mk[2] = {_mm256_set1_epi64x(-1), row_mask(i0 + 4, m, 0)};
      __m256d acc[2][NR];
      block<2, NR, true>(k, a, lda, b, rs, cs, mk, acc);
      add_block<2, NR>(acc, alpha, C, ldc, i0, j0, m, lower, true, accumulate);
    } else {
      const __m256i mk[1] = {row_mask(i0, m, 0)};
      __m256d acc[1][NR];
      block<1, NR, true>(k, a, lda, b, rs, cs, mk, acc);
      add_block<1, NR>(acc, alpha, C, ldc, i0, j0, m, lower, true, accumulate);
    }
  }
}

// Sum of the four lanes of each of a, b, c, d: [sum a, sum b, sum c, sum d].
NMPC_AVX2_INLINE __m256d hsum4(__m256d a, __m256d b, __m256d c, __m256d d) {
  const __m256d ab = _mm256_hadd_pd(a, b);  // [a0+a1, b0+b1, a2+a3, b2+b3]
  const __m256d cd = _mm256_hadd_pd(c, d);
  return _mm256_add_pd(_mm256_permute2f128_pd(ab, cd, 0x20), _mm256_permute2f128_pd(ab, cd, 0x31));
}

NMPC_AVX2_INLINE double hsum1(__m256d a) {
  const __m128d s = _mm_add_pd(_mm256_castpd256_pd128(a), _mm256_extractf128_pd(a, 1));
  return _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)));
}

// x[i] -= a[i] * s for i in [from, m) (the rows of one column; the last vector masked).
NMPC_AVX2_INLINE void axpy_rows(Index from, Index m, double s, const double* a, double* x) {
  const __m256d sv = _mm256_set1_pd(s);
  Index i = from;
  for (; i + 4 <= m; i += 4) {
    _mm256_storeu_pd(x + i, _mm256_fnmadd_pd(_mm256_loadu_pd(a + i), sv, _mm256_loadu_pd(x + i)));
  }
  if (i < m) {
    const __m256i mk = row_mask(i, m, 0);
    _mm256_maskstore_pd(x + i, mk, _mm256_fnmadd_pd(_mm256_maskload_pd(a + i, mk), sv,
                                                    _mm256_maskload_pd(x + i, mk)));
  }
}

}  // namespace

bool available() { return g_enabled.load(std::memory_order_relaxed); }
bool set_enabled(bool on) {
  g_enabled.store(on && kSupported, std::memory_order_relaxed);
  return available();
}

namespace {
NMPC_AVX2 void gemm_any(Index m, Index n, Index k, double sign, const double* A, Index lda,
                        const double* B, Index rs, Index cs, double* C, Index ldc, bool lower,
                        bool accumulate) {
  Index j0 = 0;
  for (; j0 + 4 <= n; j0 += 4) column_block<4>(m, k, sign, A, lda, B, rs, cs, C, ldc, j0, lower, accumulate);
  switch (n - j0) {
    case 3: column_block<3>(m, k, sign, A, lda, B, rs, cs, C, ldc, j0, lower, accumulate); break;
    case 2: column_block<2>(m, k, sign, A, lda, B, rs, cs, C, ldc, j0, lower, accumulate); break;
    case 1: column_block<1>(m, k, sign, A, lda, B, rs, cs, C, ldc, j0, lower, accumulate); break;
    default: break;
  }
}
}  // namespace

void gemm(Index m, Index n, Index k, double sign, const double* A, Index lda, const double* B,
          Index rs, Index cs, double* C, Index ldc, bool lower) {
  gemm_any(m, n, k, sign, A, lda, B, rs, cs, C, ldc, lower, true);
}

void gemm_set(Index m, Index n, Index k, const double* A, Index lda, const double* B, Index rs,
              Index cs, double* C, Index ldc) {
  gemm_any(m, n, k, 1.0, A, lda, B, rs, cs, C, ldc, false, false);
}

// C = A B for M = 4..6 rows and depth K: A's K columns held in registers for the whole call
// (rows 0-3 in one vector, rows 4.. in a second), then per column of C one broadcast and one or
// two multiply-adds per depth, and plain stores (no masked store: slow on some cores).
template <int M, int K>
NMPC_AVX2 void gemm_small_set_impl(Index n, const double* A, Index lda, const double* B, Index ldb,
                                   double* C, Index ldc) {
  static_assert(M >= 4 && M <= 6 && K >= 1 && K <= 6);
  constexpr int R = M - 4;  // rows past the first four
  const __m256i tail = row_mask(4, M, 0);
  __m256d a0[K], a1[K];
  NMPC_REGS
  for (int l = 0; l < K; ++l) {
    a0[l] = _mm256_loadu_pd(A + l * lda);
    a1[l] = R > 0 ? _mm256_maskload_pd(A + 4 + l * lda, tail) : _mm256_setzero_pd();
  }
  for (Index j = 0; j < n; ++j) {
    const double* b = B + j * ldb;
    __m256d bl = _mm256_broadcast_sd(b);
    __m256d c0 = _mm256_mul_pd(a0[0], bl);
    __m256d c1 = _mm256_mul_pd(a1[0], bl);
    NMPC_REGS
    for (int l = 1; l < K; ++l) {
      bl = _mm256_broadcast_sd(b + l);
      c0 = _mm256_fmadd_pd(a0[l], bl, c0);
      if constexpr (R > 0) c1 = _mm256_fmadd_pd(a1[l], bl, c1);
    }
    double* c = C + j * ldc;
    _mm256_storeu_pd(c, c0);
    if constexpr (R == 1) _mm_store_sd(c + 4, _mm256_castpd256_pd128(c1));
    if constexpr (R == 2) _mm_storeu_pd(c + 4, _mm256_castpd256_pd128(c1));
  }
}

NMPC_AVX2 void inverse_lower_rows(Index n, const double* L, const double* dinv, double* J) {
  // Row i of X = L^{-1} from the finished rows m < i: X(i, c) = -dinv_i sum_m L(i, m) X(m, c),
  // X(m, c) = 0 for c > m; the rows m four at a time, each pass over row i's first m + 4
  // entries by vectors (m + 4 is a multiple of 4: no partial vector).
  std::fill(J, J + n * n, 0.0);
  for (Index i = 0; i < n; ++i) {
    double* y = J + i * n;
    Index m = 0;
    for (; m + 4 <= i; m += 4) {
      const __m256d l0 = _mm256_set1_pd(L[i + m * n]), l1 = _mm256_set1_pd(L[i + (m + 1) * n]);
      const __m256d l2 = _mm256_set1_pd(L[i + (m + 2) * n]), l3 = _mm256_set1_pd(L[i + (m + 3) * n]);
      const double* j0 = J + m * n;
      const double* j1 = j0 + n;
      const double* j2 = j1 + n;
      const double* j3 = j2 + n;
      const Index len = m + 4;
      Index c = 0;
      for (; c + 4 <= len; c += 4) {
        __m256d acc = _mm256_loadu_pd(y + c);
        acc = _mm256_fmadd_pd(l0, _mm256_loadu_pd(j0 + c), acc);
        acc = _mm256_fmadd_pd(l1, _mm256_loadu_pd(j1 + c), acc);
        acc = _mm256_fmadd_pd(l2, _mm256_loadu_pd(j2 + c), acc);
        acc = _mm256_fmadd_pd(l3, _mm256_loadu_pd(j3 + c), acc);
        _mm256_storeu_pd(y + c, acc);
      }
    }
    for (; m < i; ++m) {
      const double l = L[i + m * n];
      const double* x = J + m * n;
      for (Index c = 0; c <= m; ++c) y[c] += l * x[c];
    }
    const double d = dinv[i];
    for (Index c = 0; c < i; ++c) y[c] *= -d;
    y[i] = d;
  }
}

template <int M, int K>
void gemm_small_set(Index n, const double* A, Index lda, const double* B, Index ldb, double* C, Index ldc) {
  gemm_small_set_impl<M, K>(n, A, lda, B, ldb, C, ldc);
}
NMPC_AVX2 void gemv_n(Index m, Index n, double alpha, const double* A, Index lda, const double* x,
                      double* y) {
  // One column of the general product: y (m x 1) += alpha A x, x read with stride 1.
  column_block<1>(m, n, alpha, A, lda, x, 1, 0, y, m, 0, false, true);
}

NMPC_AVX2 bool all_finite(Index n, const double* x) {
  __m256d s0 = _mm256_setzero_pd(), s1 = s0;
  Index i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256d a = _mm256_loadu_pd(x + i), b = _mm256_loadu_pd(x + i + 4);
    s0 = _mm256_add_pd(s0, _mm256_sub_pd(a, a));
    s1 = _mm256_add_pd(s1, _mm256_sub_pd(b, b));
  }
  double tail = 0.0;
  for (; i < n; ++i) tail += x[i] - x[i];
  const __m256d zero = _mm256_setzero_pd();
  return _mm256_movemask_pd(_mm256_cmp_pd(_mm256_add_pd(s0, s1), zero, _CMP_EQ_OQ)) == 0xF && tail == 0.0;
}

NMPC_AVX2 void gemv_t(Index m, Index n, double alpha, const double* A, Index lda, const double* x,
                      double* y) {
  const Index mfull = m / 4 * 4;
  const __m256i tail = row_mask(mfull, m, 0);
  const __m256d al = _mm256_set1_pd(alpha);
  Index j = 0;
  for (; j + 4 <= n; j += 4) {
    const double* a0 = A + j * lda;
    const double* a1 = a0 + lda;
    const double* a2 = a1 + lda;
    const double* a3 = a2 + lda;
    __m256d s0 = _mm256_setzero_pd(), s1 = s0, s2 = s0, s3 = s0;
    for (Index i = 0; i < mfull; i += 4) {
      const __m256d xv = _mm256_loadu_pd(x + i);
      s0 = _mm256_fmadd_pd(_mm256_loadu_pd(a0 + i), xv, s0);
      s1 = _mm256_fmadd_pd(_mm256_loadu_pd(a1 + i), xv, s1);
      s2 = _mm256_fmadd_pd(_mm256_loadu_pd(a2 + i), xv, s2);
      s3 = _mm256_fmadd_pd(_mm256_loadu_pd(a3 + i), xv, s3);
    }
    if (mfull < m) {
      const __m256d xv = _mm256_maskload_pd(x + mfull, tail);
      s0 = _mm256_fmadd_pd(_mm256_maskload_pd(a0 + mfull, tail), xv, s0);
      s1 = _mm256_fmadd_pd(_mm256_maskload_pd(a1 + mfull, tail), xv, s1);
      s2 = _mm256_fmadd_pd(_mm256_maskload_pd(a2 + mfull, tail), xv, s2);
      s3 = _mm256_fmadd_pd(_mm256_maskload_pd(a3 + mfull, tail), xv, s3);
    }
    _mm256_storeu_pd(y + j, _mm256_fmadd_pd(al, hsum4(s0, s1, s2, s3), _mm256_loadu_pd(y + j)));
  }
  for (; j < n; ++j) {
    const double* a = A + j * lda;
    __m256d s = _mm256_setzero_pd();
    for (Index i = 0; i < mfull; i += 4) s = _mm256_fmadd_pd(_mm256_loadu_pd(a + i), _mm256_loadu_pd(x + i), s);
    if (mfull < m) {
      s = _mm256_fmadd_pd(_mm256_maskload_pd(a + mfull, tail), _mm256_maskload_pd(x + mfull, tail), s);
    }
    y[j] += alpha * hsum1(s);
  }
}

NMPC_AVX2 bool potrf_lower(Index n, Index nc, double* A, Index lda) {
  // Blocked, right-looking: each panel of up to kPanel columns is factored among its own
  // columns, then updates everything right of it (the later panels' columns and the trailing
  // Schur block alike) in one product, A22 -= L21 L21'.
  constexpr Index kPanel = 8;
  for (Index j0 = 0; j0 < nc; j0 += kPanel) {
    const Index j1 = std::min(nc, j0 + kPanel);
    for (Index k = j0; k < j1; ++k) {
      double* ak = A + k * lda;
      double x = ak[k];
      if (x <= 0.0) return false;
      x = std::sqrt(x);
      ak[k] = x;
      const __m256d xv = _mm256_set1_pd(x);
      Index i = k + 1;
      for (; i + 4 <= n; i += 4) _mm256_storeu_pd(ak + i, _mm256_div_pd(_mm256_loadu_pd(ak + i), xv));
      if (i < n) {
        const __m256i mk = row_mask(i, n, 0);
        _mm256_maskstore_pd(ak + i, mk, _mm256_div_pd(_mm256_maskload_pd(ak + i, mk), xv));
      }
      for (Index j = k + 1; j < j1; ++j) axpy_rows(j, n, ak[j], ak, A + j * lda);
    }
    if (j1 < n) {
      const double* L21 = A + j1 + j0 * lda;
      gemm_any(n - j1, n - j1, j1 - j0, -1.0, L21, lda, L21, lda, 1, A + j1 + j1 * lda, lda, true, true);
    }
  }
  return true;
}

}  // namespace nmpc::detail::avx2

namespace nmpc::detail {

// DenseLu's factorization (the same pivots by largest magnitude, rows swapped across the whole
// matrix), blocked: a panel of 8 columns right-looking among its own columns, then its rows of
// the columns to the right solved with the panel's unit lower triangle (U12) and the trailing
// block updated in one GEMM, A22 -= L21 U12.
NMPC_AVX2 bool lu_factor_blocked(Index n, double* a, Index* perm) {
  if (!avx2::available()) return false;
  constexpr Index kPanel = 8;
  for (Index j0 = 0; j0 < n; j0 += kPanel) {
    const Index j1 = std::min(n, j0 + kPanel);
    for (Index c = j0; c < j1; ++c) {
      double* col = a + c * n;
      Index p = c;
      for (Index i = c + 1; i < n; ++i)
        if (std::abs(col[i]) > std::abs(col[p])) p = i;
      perm[c] = p;
      if (p != c) {
        for (Index j = 0; j < n; ++j) std::swap(a[c + j * n], a[p + j * n]);
      }
      const double d = col[c];
      if (d != 0.0) {
        const double inv = 1.0 / d;
        for (Index i = c + 1; i < n; ++i) col[i] *= inv;
      }
      for (Index j = c + 1; j < j1; ++j) avx2::axpy_rows(c + 1, n, a[c + j * n], col, a + j * n);
    }
    if (j1 < n) {
      for (Index j = j1; j < n; ++j) {  // U12 = L11^{-1} A12, L11 unit lower (8 x 8)
        double* cj = a + j * n;
        for (Index c = j0; c < j1; ++c) {
          const double* col = a + c * n;
          for (Index i = c + 1; i < j1; ++i) cj[i] -= col[i] * cj[c];
        }
      }
      avx2::gemm_any(n - j1, n - j1, j1 - j0, -1.0, a + j1 + j0 * n, n, a + j0 + j1 * n, 1, n,
                     a + j1 + j1 * n, n, false, true);
    }
  }
  return true;
}

// DenseLu's solve for a few right-hand sides at the small sizes (collocation's J_cc: 6 x 6 for
// VdP, 9 x 9 for the CSTR, with nz + 1 columns): four right-hand sides side by side in one
// vector per row, so that every step of the substitutions is one fused multiply-add for all
// four (the plain loops do one column at a time, one element per instruction). The operations
// of DenseLu's plain solve, in its order. Size S: a compile-time constant up to 12 (the rows
// stay in registers and the loops unroll), else an Index.
template <class S>
NMPC_AVX2 inline void lu_solve_small_sized(S size, const double* lu, const Index* perm, double* b, Index ldb,
                                           Index nrhs) {
  const Index n = size;
  __m256d X[kLuSolveSmallMax];
  for (Index r0 = 0; r0 < nrhs; r0 += 4) {
    const Index w = std::min<Index>(4, nrhs - r0);
    double* c0 = b + r0 * ldb;
    const double* c1 = c0 + (w > 1 ? ldb : 0);  // past the last column: read again, not stored
    const double* c2 = c0 + (w > 2 ? 2 * ldb : 0);
    const double* c3 = c0 + (w > 3 ? 3 * ldb : 0);
    NMPC_LU_ROWS
    for (Index i = 0; i < n; ++i) X[i] = _mm256_setr_pd(c0[i], c1[i], c2[i], c3[i]);
    for (Index c = 0; c < n; ++c) {
      const Index p = perm[c];
      if (p != c) std::swap(X[c], X[p]);
    }
    NMPC_LU_ROWS
    for (Index c = 0; c < n; ++c) {  // L (unit lower)
      const double* col = lu + c * n;
      NMPC_LU_ROWS
      for (Index i = c + 1; i < n; ++i) X[i] = _mm256_fnmadd_pd(_mm256_broadcast_sd(col + i), X[c], X[i]);
    }
    NMPC_LU_ROWS
    for (Index c = n - 1; c >= 0; --c) {  // U
      const double* col = lu + c * n;
      X[c] = _mm256_div_pd(X[c], _mm256_broadcast_sd(col + c));
      NMPC_LU_ROWS
      for (Index i = 0; i < c; ++i) X[i] = _mm256_fnmadd_pd(_mm256_broadcast_sd(col + i), X[c], X[i]);
    }
    NMPC_LU_ROWS
    for (Index i = 0; i < n; ++i) {
      const __m128d lo = _mm256_castpd256_pd128(X[i]), hi = _mm256_extractf128_pd(X[i], 1);
      _mm_store_sd(c0 + i, lo);
      if (w > 1) _mm_storeh_pd(c0 + ldb + i, lo);
      if (w > 2) _mm_store_sd(c0 + 2 * ldb + i, hi);
      if (w > 3) _mm_storeh_pd(c0 + 3 * ldb + i, hi);
    }
  }
}

template <int N>
struct LuSize {
  constexpr operator Index() const { return N; }  // NOLINT: used as the size
};

template <int N = 1>
NMPC_AVX2 void lu_solve_small_dispatch(Index n, const double* lu, const Index* perm, double* b, Index ldb,
                                       Index nrhs) {
  if constexpr (N > 12) {
    lu_solve_small_sized(n, lu, perm, b, ldb, nrhs);
  } else {
    if (n == N) return lu_solve_small_sized(LuSize<N>{}, lu, perm, b, ldb, nrhs);
    lu_solve_small_dispatch<N + 1>(n, lu, perm, b, ldb, nrhs);
  }
}

NMPC_AVX2 bool lu_solve_small(Index n, const double* lu, const Index* perm, double* b, Index ldb, Index nrhs) {
  if (!avx2::available() || n > kLuSolveSmallMax) return false;
  if (n > 0) lu_solve_small_dispatch(n, lu, perm, b, ldb, nrhs);
  return true;
}

// DenseLu's solve for many right-hand sides (include/nmpc/core/dense_lu.hpp), blocked as the
// Cholesky above: each panel of 8 rows is solved among itself, then the rows below (L) or above
// (U) are updated in one GEMM with the panel's rows of B.
NMPC_AVX2 bool lu_solve_blocked(Index n, const double* lu, const Index* perm, double* b, Index ldb,
                                Index nrhs) {
  if (!avx2::available()) return false;
  constexpr Index kPanel = 8;
  for (Index c = 0; c < n; ++c) {
    const Index p = perm[c];
    if (p != c) {
      for (Index r = 0; r < nrhs; ++r) std::swap(b[c + r * ldb], b[p + r * ldb]);
    }
  }
  for (Index j0 = 0; j0 < n; j0 += kPanel) {  // L (unit lower), top down
    const Index j1 = std::min(n, j0 + kPanel);
    for (Index r = 0; r < nrhs; ++r) {
      double* x = b + r * ldb;
      for (Index c = j0; c < j1; ++c) {
        const double* col = lu + c * n;
        for (Index i = c + 1; i < j1; ++i) x[i] -= col[i] * x[c];
      }
    }
    if (j1 < n) avx2::gemm_any(n - j1, nrhs, j1 - j0, -1.0, lu + j1 + j0 * n, n, b + j0, 1, ldb, b + j1, ldb, false, true);
  }
  for (Index j1 = n; j1 > 0; j1 -= std::min(j1, kPanel)) {  // U, bottom up
    const Index j0 = j1 - std::min(j1, kPanel);
    for (Index r = 0; r < nrhs; ++r) {
      double* x = b + r * ldb;
      for (Index c = j1 - 1; c >= j0; --c) {
        const double* col = lu + c * n;
        x[c] /= col[c];
        for (Index i = j0; i < c; ++i) x[i] -= col[i] * x[c];
      }
    }
    if (j0 > 0) avx2::gemm_any(j0, nrhs, j1 - j0, -1.0, lu + j0 * n, n, b + j0, 1, ldb, b, ldb, false, true);
  }
  return true;
}

}  // namespace nmpc::detail

namespace nmpc::detail::avx2 {

#else  // no AVX2 kernels on this target: available() is false and nothing calls the rest

bool available() { return false; }
bool set_enabled(bool) { return false; }

void gemm(Index m, Index n, Index k, double sign, const double* A, Index lda, const double* B,
          Index rs, Index cs, double* C, Index ldc, bool lower) {
  for (Index j = 0; j < n; ++j) {
    for (Index i = lower ? j : 0; i < m; ++i) {
      double s = 0.0;
      for (Index l = 0; l < k; ++l) s += A[i + l * lda] * B[l * rs + j * cs];
      C[i + j * ldc] += sign * s;
    }
  }
}

void gemm_set(Index m, Index n, Index k, const double* A, Index lda, const double* B, Index rs,
              Index cs, double* C, Index ldc) {
  for (Index j = 0; j < n; ++j)
    for (Index i = 0; i < m; ++i) C[i + j * ldc] = 0.0;
  gemm(m, n, k, 1.0, A, lda, B, rs, cs, C, ldc, false);
}

void inverse_lower_rows(Index n, const double* L, const double* dinv, double* J) {
  std::fill(J, J + n * n, 0.0);
  for (Index i = 0; i < n; ++i) {
    double* y = J + i * n;
    for (Index m = 0; m < i; ++m)
      for (Index c = 0; c <= m; ++c) y[c] += L[i + m * n] * J[c + m * n];
    for (Index c = 0; c < i; ++c) y[c] *= -dinv[i];
    y[i] = dinv[i];
  }
}

template <int M, int K>
void gemm_small_set(Index n, const double* A, Index lda, const double* B, Index ldb, double* C, Index ldc) {
  gemm_set(M, n, K, A, lda, B, 1, ldb, C, ldc);
}
bool potrf_lower(Index n, Index nc, double* A, Index lda) {
  for (Index k = 0; k < nc; ++k) {
    double* ak = A + k * lda;
    if (ak[k] <= 0.0) return false;
    ak[k] = std::sqrt(ak[k]);
    for (Index i = k + 1; i < n; ++i) ak[i] /= ak[k];
    for (Index j = k + 1; j < nc; ++j) {
      for (Index i = j; i < n; ++i) A[i + j * lda] -= ak[i] * ak[j];
    }
  }
  if (nc < n) gemm(n - nc, n - nc, nc, -1.0, A + nc, lda, A + nc, lda, 1, A + nc + nc * lda, lda, true);
  return true;
}

void gemv_n(Index m, Index n, double alpha, const double* A, Index lda, const double* x, double* y) {
  gemm(m, 1, n, alpha, A, lda, x, 1, 0, y, m, false);
}

bool all_finite(Index n, const double* x) {
  double s = 0.0;
  for (Index i = 0; i < n; ++i) s += x[i] - x[i];
  return s == 0.0;
}

void gemv_t(Index m, Index n, double alpha, const double* A, Index lda, const double* x, double* y) {
  for (Index j = 0; j < n; ++j) {
    double s = 0.0;
    for (Index i = 0; i < m; ++i) s += A[i + j * lda] * x[i];
    y[j] += alpha * s;
  }
}

#endif

// gemm_small_set's sizes (either branch's definition above).
#define NMPC_SMALL_SET(M) \
  template void gemm_small_set<M, 4>(Index, const double*, Index, const double*, Index, double*, Index); \
  template void gemm_small_set<M, 5>(Index, const double*, Index, const double*, Index, double*, Index); \
  template void gemm_small_set<M, 6>(Index, const double*, Index, const double*, Index, double*, Index);
NMPC_SMALL_SET(4)
NMPC_SMALL_SET(5)
NMPC_SMALL_SET(6)
#undef NMPC_SMALL_SET

}  // namespace nmpc::detail::avx2

#if !NMPC_AVX2_KERNELS
namespace nmpc::detail {
bool lu_solve_blocked(Index, const double*, const Index*, double*, Index, Index) { return false; }
bool lu_solve_small(Index, const double*, const Index*, double*, Index, Index) { return false; }
bool lu_factor_blocked(Index, double*, Index*) { return false; }
}  // namespace nmpc::detail
#endif
