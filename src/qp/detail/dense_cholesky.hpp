// Dense kernels of CondensedIpm (condensed_ipm.cpp) and its active-set solves
// (condensed_active_set.cpp): column-major, leading dimension = the matrix size n.
#pragma once

#include "nmpc/core/types.hpp"
#include "qp/detail/avx2_kernels.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc::detail::dense {

// y += a x (n entries).
inline void axpy(Index n, double a, const double* x, double* y) {
  for (Index i = 0; i < n; ++i) y[i] += a * x[i];
}

// x'y (n entries), four independent chains.
inline double dot(Index n, const double* x, const double* y) {
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  Index i = 0;
  for (; i + 4 <= n; i += 4) {
    s0 += x[i] * y[i];
    s1 += x[i + 1] * y[i + 1];
    s2 += x[i + 2] * y[i + 2];
    s3 += x[i + 3] * y[i + 3];
  }
  for (; i < n; ++i) s0 += x[i] * y[i];
  return (s0 + s1) + (s2 + s3);
}

// In-place Cholesky A = L L' of the lower triangle (column-major, leading dimension n), left-
// looking, four columns at a time: each finished column updates all four in one pass (a quarter
// of the loads and loop overhead of a column-by-column sweep, four independent chains), then the
// four are finished among themselves. dinv gets 1 / L_jj, so that the triangular solves multiply
// instead of divide. False at the first pivot that is not positive (a NaN pivot passes, as in
// sd::potrf_lower; the NaN check of the residuals sees it later).
inline bool cholesky(Index n, double* A, double* dinv) {
  // From this size on, the AVX2 kernel (blocked, fused multiply-adds) where the CPU has it.
  constexpr Index kAvx2Cholesky = 16;
  if (n >= kAvx2Cholesky && avx2::available()) {
    if (!avx2::potrf_lower(n, n, A, n)) return false;
    for (Index j = 0; j < n; ++j) dinv[j] = 1.0 / A[j + j * n];
    return true;
  }
  auto pivot = [&](Index j) {
    double* aj = A + j * n;
    if (aj[j] <= 0.0) return false;
    const double p = std::sqrt(aj[j]);
    const double inv = 1.0 / p;
    aj[j] = p;
    dinv[j] = inv;
    for (Index i = j + 1; i < n; ++i) aj[i] *= inv;
    return true;
  };
  // Columns j .. j + w - 1 from the finished columns before j, then among themselves.
  auto panel = [&](Index j, Index w) {
    double* a0 = A + j * n;
    for (Index l = 0; l < j; ++l) {
      const double* al = A + l * n;
      if (w == 4) {
        const double c0 = al[j], c1 = al[j + 1], c2 = al[j + 2], c3 = al[j + 3];
        double* a1 = a0 + n;
        double* a2 = a1 + n;
        double* a3 = a2 + n;
        a0[j] -= c0 * al[j];
        a0[j + 1] -= c0 * al[j + 1];
        a1[j + 1] -= c1 * al[j + 1];
        a0[j + 2] -= c0 * al[j + 2];
        a1[j + 2] -= c1 * al[j + 2];
        a2[j + 2] -= c2 * al[j + 2];
        for (Index i = j + 3; i < n; ++i) {
          const double x = al[i];
          a0[i] -= c0 * x;
          a1[i] -= c1 * x;
          a2[i] -= c2 * x;
          a3[i] -= c3 * x;
        }
      } else {
        for (Index q = 0; q < w; ++q) axpy(n - j - q, -al[j + q], al + j + q, a0 + q * n + j + q);
      }
    }
    for (Index q = 0; q < w; ++q) {
      double* aq = a0 + q * n;
      for (Index r = 0; r < q; ++r) {
        const double* ar = a0 + r * n;
        axpy(n - j - q, -ar[j + q], ar + j + q, aq + j + q);
      }
      if (!pivot(j + q)) return false;
    }
    return true;
  };
  Index j = 0;
  for (; j + 4 <= n; j += 4)
    if (!panel(j, 4)) return false;
  return j < n ? panel(j, n - j) : true;
}

// x = L^{-1} x (axpy form) and x = L^{-T} x (dot form on the columns of L), two columns / rows
// at a time.
inline void solve_lower(Index n, const double* L, const double* dinv, double* x) {
  Index j = 0;
  for (; j + 1 < n; j += 2) {
    const double* l0 = L + j * n;
    const double* l1 = l0 + n;
    const double x0 = x[j] * dinv[j];
    const double x1 = (x[j + 1] - l0[j + 1] * x0) * dinv[j + 1];
    x[j] = x0;
    x[j + 1] = x1;
    for (Index i = j + 2; i < n; ++i) x[i] -= l0[i] * x0 + l1[i] * x1;
  }
  if (j < n) x[j] *= dinv[j];
}
inline void solve_lower_t(Index n, const double* L, const double* dinv, double* x) {
  Index i = n - 1;
  for (; i >= 1; i -= 2) {
    const double* l1 = L + i * n;        // column i
    const double* l0 = L + (i - 1) * n;  // column i - 1
    double s1 = x[i], s0 = x[i - 1];
    for (Index r = i + 1; r < n; ++r) {
      s1 -= l1[r] * x[r];
      s0 -= l0[r] * x[r];
    }
    const double xi = s1 * dinv[i];
    x[i] = xi;
    x[i - 1] = (s0 - l0[i] * xi) * dinv[i - 1];
  }
  if (i == 0) {
    double s = x[0];
    for (Index r = 1; r < n; ++r) s -= L[r] * x[r];
    x[0] = s * dinv[0];
  }
}

// y = H x for the full symmetric n x n H (column-major): axpys over its columns, two at a time.
inline void symv(Index n, const double* H, const double* x, double* y) {
  std::fill(y, y + n, 0.0);
  Index j = 0;
  for (; j + 1 < n; j += 2) {
    const double* h0 = H + j * n;
    const double* h1 = h0 + n;
    const double x0 = x[j], x1 = x[j + 1];
    for (Index i = 0; i < n; ++i) y[i] += h0[i] * x0 + h1[i] * x1;
  }
  if (j < n) axpy(n, x[j], H + j * n, y);
}

}  // namespace nmpc::detail::dense
