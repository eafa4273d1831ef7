// Small dense kernels on column-major storage (pointer + leading dimension) for RiccatiIpm.
//
// At the sizes of MPC stage blocks (2..10 rows) Eigen's dynamic-size products dispatch into its
// blocked GEMV/GEMM kernels, whose setup costs more than the arithmetic. These plain loops inline
// into the caller; they allocate nothing and do not check sizes (the caller's dims are trusted).
// Column-major throughout: A(i, j) = A[i + j * lda].
//
// RiccatiIpm calls them with compile-time sizes for the small stage sizes (its size-specialized
// kernels): the loops then have constant trip counts, and NMPC_UNROLL lets GCC unroll them
// completely at -O2 (which, without the pragma, only unrolls when the code does not grow).
#pragma once

#include "nmpc/core/types.hpp"
#include "qp/detail/avx2_kernels.hpp"

#include <cmath>
#include <limits>

#if defined(__GNUC__) && !defined(__clang__)
#define NMPC_UNROLL _Pragma("GCC unroll 8")
#else
#define NMPC_UNROLL
#endif

namespace nmpc::detail::small {

/// From this many entries of A on, gemv_n / gemv_t hand the product to a vectorized GEMV: the
/// AVX2 kernel where the CPU has it, else Eigen's (the plain loops below are scalar at -O2; at
/// stage sizes of 2..6 they are faster).
constexpr Index kEigenGemv = 128;

// The vectorized paths, out of line so that the small kernels stay small enough to inline.
[[gnu::noinline]] inline void gemv_n_eigen(Index m, Index n, double alpha, const double* A,
                                           Index lda, const double* x, double* y) {
  if (avx2::available()) {
    avx2::gemv_n(m, n, alpha, A, lda, x, y);
    return;
  }
  const Eigen::Map<const Matrix, 0, Eigen::OuterStride<>> a(A, m, n, Eigen::OuterStride<>(lda));
  Eigen::Map<Vector>(y, m).noalias() += alpha * (a * Eigen::Map<const Vector>(x, n));
}
[[gnu::noinline]] inline void gemv_t_eigen(Index m, Index n, double alpha, const double* A,
                                           Index lda, const double* x, double* y) {
  if (avx2::available()) {
    avx2::gemv_t(m, n, alpha, A, lda, x, y);
    return;
  }
  const Eigen::Map<const Matrix, 0, Eigen::OuterStride<>> a(A, m, n, Eigen::OuterStride<>(lda));
  Eigen::Map<Vector>(y, n).noalias() += alpha * (a.transpose() * Eigen::Map<const Vector>(x, m));
}

/// y += alpha A x, A m x n. Row by row, each y_i + alpha (sum_j a_ij x_j) accumulated in a
/// register: at these sizes a column sweep (axpy) would chain every update through memory.
[[gnu::always_inline]] inline void gemv_n(Index m, Index n, double alpha, const double* A,
                                           Index lda, const double* x, double* y) {
  if (m * n >= kEigenGemv) {
    gemv_n_eigen(m, n, alpha, A, lda, x, y);
    return;
  }
  NMPC_UNROLL
  for (Index i = 0; i < m; ++i) {
    double s = 0.0;
    NMPC_UNROLL
    for (Index j = 0; j < n; ++j) s += A[i + j * lda] * x[j];
    y[i] += alpha * s;
  }
}

/// y += alpha A' x, A m x n (y has n entries).
[[gnu::always_inline]] inline void gemv_t(Index m, Index n, double alpha, const double* A,
                                           Index lda, const double* x, double* y) {
  if (m * n >= kEigenGemv) {
    gemv_t_eigen(m, n, alpha, A, lda, x, y);
    return;
  }
  NMPC_UNROLL
  for (Index j = 0; j < n; ++j) {
    const double* a = A + j * lda;
    double s = 0.0;
    NMPC_UNROLL
    for (Index i = 0; i < m; ++i) s += a[i] * x[i];
    y[j] += alpha * s;
  }
}

/// C += A B, A m x k, B k x n, C m x n.
inline void gemm_nn(Index m, Index n, Index k, const double* A, Index lda, const double* B,
                    Index ldb, double* C, Index ldc) {
  NMPC_UNROLL
  for (Index j = 0; j < n; ++j) gemv_n(m, k, 1.0, A, lda, B + j * ldb, C + j * ldc);
}

/// C = A B, A M x K with compile-time sizes, B K x n, C M x n. Each column of C is accumulated in
/// registers as a sum of A's columns (contiguous: the compiler pairs them into vector
/// operations), where gemv_n's row sums read A with stride lda. The sum for each entry runs over
/// l = 0..K-1 as in gemm_nn, so C = A B here and gemm_nn on a zeroed C agree to the bit.
template <int M, int K>
[[gnu::always_inline]] inline void gemm_nn_set(Index n, const double* A, Index lda, const double* B,
                                               Index ldb, double* C, Index ldc) {
  static_assert(M > 0 && K > 0);
  for (Index j = 0; j < n; ++j) {
    const double* b = B + j * ldb;
    double c[M];
    NMPC_UNROLL
    for (int i = 0; i < M; ++i) c[i] = A[i] * b[0];
    NMPC_UNROLL
    for (int l = 1; l < K; ++l) {
      const double bl = b[l];
      const double* a = A + l * lda;
      NMPC_UNROLL
      for (int i = 0; i < M; ++i) c[i] += a[i] * bl;
    }
    double* out = C + j * ldc;
    NMPC_UNROLL
    for (int i = 0; i < M; ++i) out[i] = c[i];
  }
}

/// Lower triangle of C += A' B, A k x n, B k x n, C n x n (entries i >= j only).
inline void gemm_tn_lower(Index n, Index k, const double* A, Index lda, const double* B,
                          Index ldb, double* C, Index ldc) {
  NMPC_UNROLL
  for (Index j = 0; j < n; ++j) {
    const double* b = B + j * ldb;
    NMPC_UNROLL
    for (Index i = j; i < n; ++i) {
      const double* a = A + i * lda;
      double s = 0.0;
      NMPC_UNROLL
      for (Index l = 0; l < k; ++l) s += a[l] * b[l];
      C[i + j * ldc] += s;
    }
  }
}

/// Partial Cholesky of the symmetric n x n matrix whose lower triangle is in A: the first nc
/// columns become those of the lower factor L (so for [R S'; S Q] with nc = rows of R they hold
/// L and S L^{-T}), and the trailing lower triangle becomes the Schur complement
/// Q - S R^{-1} S'. nc = n is a full Cholesky. Returns false at the first pivot that is not
/// positive (like Eigen::LLT, a NaN pivot passes). Left-looking, in Eigen::LLT's operation order.
[[gnu::always_inline]] inline bool potrf_lower(Index n, Index nc, double* A, Index lda) {
  NMPC_UNROLL
  for (Index k = 0; k < nc; ++k) {
    double* ak = A + k * lda;
    double x = 0.0;
    NMPC_UNROLL
    for (Index l = 0; l < k; ++l) x += A[k + l * lda] * A[k + l * lda];
    x = ak[k] - x;
    if (x <= 0.0) return false;
    x = std::sqrt(x);
    ak[k] = x;
    NMPC_UNROLL
    for (Index i = k + 1; i < n; ++i) {
      double s = 0.0;
      NMPC_UNROLL
      for (Index l = 0; l < k; ++l) s += A[i + l * lda] * A[k + l * lda];
      ak[i] = (ak[i] - s) / x;
    }
  }
  // Schur complement update of the trailing block by the computed columns.
  NMPC_UNROLL
  for (Index j = nc; j < n; ++j) {
    NMPC_UNROLL
    for (Index i = j; i < n; ++i) {
      double s = 0.0;
      NMPC_UNROLL
      for (Index l = 0; l < nc; ++l) s += A[i + l * lda] * A[j + l * lda];
      A[i + j * lda] -= s;
    }
  }
  return true;
}

/// potrf_lower at a run-time size: the AVX2 kernel from 8 rows on where the CPU has it.
[[gnu::always_inline]] inline bool potrf_lower_any(Index n, Index nc, double* A, Index lda) {
  if (n >= 8 && avx2::available()) return avx2::potrf_lower(n, nc, A, lda);
  return potrf_lower(n, nc, A, lda);
}

/// Copies the strict lower triangle of the n x n block A onto its upper triangle.
inline void mirror_lower(Index n, double* A, Index lda) {
  NMPC_UNROLL
  for (Index j = 0; j < n; ++j) {
    NMPC_UNROLL
    for (Index i = j + 1; i < n; ++i) A[j + i * lda] = A[i + j * lda];
  }
}

/// x = L^{-1} x, L n x n lower triangular.
inline void trsv_ln(Index n, const double* L, Index ldl, double* x) {
  NMPC_UNROLL
  for (Index j = 0; j < n; ++j) {
    const double* lj = L + j * ldl;
    const double xj = x[j] /= lj[j];
    NMPC_UNROLL
    for (Index i = j + 1; i < n; ++i) x[i] -= lj[i] * xj;
  }
}

/// x = L^{-T} x, L n x n lower triangular.
inline void trsv_lt(Index n, const double* L, Index ldl, double* x) {
  NMPC_UNROLL
  for (Index i = n - 1; i >= 0; --i) {
    const double* li = L + i * ldl;
    double s = x[i];
    NMPC_UNROLL
    for (Index l = i + 1; l < n; ++l) s -= li[l] * x[l];
    x[i] = s / li[i];
  }
}

/// max |x_i| (0 for n = 0); NaN if any x_i is NaN, so that non-finite iterates are seen.
inline double amax(Index n, const double* x) {
  double m = 0.0;
  bool nan = false;
  NMPC_UNROLL
  for (Index i = 0; i < n; ++i) {  // branch-free body: maxsd and a flag
    const double a = std::abs(x[i]);
    m = a > m ? a : m;
    nan |= a != a;
  }
  return nan ? std::numeric_limits<double>::quiet_NaN() : m;
}

}  // namespace nmpc::detail::small
