// Dense kernels with AVX2 and FMA for the stage blocks past the small sizes (nx of 8 and more:
// the chain of masses' 21 x 28 products), chosen at run time.
//
// The library is built for the baseline x86-64 instruction set (SSE2), which is what Eigen's
// packets then use too: no fused multiply-add and two doubles per register. These kernels are
// compiled for AVX2 + FMA function by function (a target attribute, not a build flag, so no
// Eigen code and no ABI changes with the host) and called only when the CPU has both
// (`available()`); everywhere else the callers keep their portable path. Their sums are rounded
// differently from the portable path's (fused multiply-adds, another order), so a result can
// differ from it in the last bits; both are tested against the same plain loops.
//
// Column-major throughout: A(i, j) = A[i + j * lda]. Nothing is allocated, no size is checked.
#pragma once

#include "nmpc/core/types.hpp"

namespace nmpc::detail::avx2 {

/// True when these kernels are compiled in (x86-64 with GCC or Clang) and the CPU has AVX2 and
/// FMA, and the environment does not set NMPC_DISABLE_AVX2 (to a value other than 0): with it
/// set, every caller takes its portable path (results reproducible on any x86-64 host).
bool available();

/// Turns the kernels off (or on again, where available() could be true): for tests that compare
/// both paths in one process. Returns available(). Not synchronized with running solves.
bool set_enabled(bool on);

/// C += sign * A B, C m x n, A m x k, and B(l, j) = B[l * rs + j * cs] (column-major B: rs = 1,
/// cs = ldb; B = X': rs = ldx, cs = 1). sign is +1 or -1. With `lower`, only the entries of C
/// with i >= j are read and written (a symmetric update of C's lower triangle; m = n).
void gemm(Index m, Index n, Index k, double sign, const double* A, Index lda, const double* B,
          Index rs, Index cs, double* C, Index ldc, bool lower);

/// C = A B (as gemm with sign +1, C not read).
void gemm_set(Index m, Index n, Index k, const double* A, Index lda, const double* B, Index rs,
              Index cs, double* C, Index ldc);

/// C = A B at the stage sizes of full condensing: A M x K (M, K in 4..6; instantiated for those
/// only), B K x n column-major, C not read. A stays in registers across the n columns.
template <int M, int K>
void gemm_small_set(Index n, const double* A, Index lda, const double* B, Index ldb, double* C, Index ldc);

/// J = L^{-T} for L lower triangular n x n (leading dimension n) with dinv_i = 1 / L(i, i): row i
/// of L^{-1} in J's column i (contiguous), J's strict lower triangle zero.
void inverse_lower_rows(Index n, const double* L, const double* dinv, double* J);

/// Partial Cholesky of the symmetric n x n matrix whose lower triangle is in A (as
/// small::potrf_lower): the first nc columns become those of L, the trailing lower triangle the
/// Schur complement. False at the first pivot that is not positive (a NaN pivot passes).
bool potrf_lower(Index n, Index nc, double* A, Index lda);

/// y += alpha A x (A m x n) and y += alpha A' x (y has n entries).
void gemv_n(Index m, Index n, double alpha, const double* A, Index lda, const double* x, double* y);
void gemv_t(Index m, Index n, double alpha, const double* A, Index lda, const double* x, double* y);

/// Whether x[0..n) holds no infinity and no NaN (the sum of x_i - x_i is 0 exactly then).
bool all_finite(Index n, const double* x);

}  // namespace nmpc::detail::avx2

namespace nmpc::detail {

/// all_finite in the AVX2 kernel where the CPU has it, else the same sum in plain loops: Eigen's
/// allFinite() costs about 8 instructions per entry, and the SQP checks every derivative block.
inline bool all_finite(const double* x, Index n) {
  if (n >= 8 && avx2::available()) return avx2::all_finite(n, x);
  double s0 = 0.0, s1 = 0.0;
  Index i = 0;
  for (; i + 2 <= n; i += 2) {
    s0 += x[i] - x[i];
    s1 += x[i + 1] - x[i + 1];
  }
  if (i < n) s0 += x[i] - x[i];
  return s0 + s1 == 0.0;
}

}  // namespace nmpc::detail
