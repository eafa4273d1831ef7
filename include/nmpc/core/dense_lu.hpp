// DenseLu: LU with partial pivoting of a small square matrix at run-time size, in place, with
// no allocation after resize(): P K = L U (row pivots by largest magnitude, as
// Eigen::PartialPivLU). For the SQP's per-interval eliminations (collocation's J_cc, 6 x 6 for
// VdP, 9 x 9 for the CSTR, with a few right-hand sides), where Eigen's blocked LU and its level-3
// triangular solver cost several times their arithmetic. Up to 12 x 12 the kernels run at a
// compile-time size, unrolled (session 15: collocation closed loops with our SQP, VdP 25.84 ->
// 24.22 M instructions, CSTR 236.1 -> 218.5 M, the same bits). A zero pivot is kept (the solves
// then give non-finite values, which the caller's finiteness checks see), as Eigen does.
#pragma once

#include "nmpc/core/types.hpp"

#include <cmath>
#include <utility>
#include <vector>

#if defined(__GNUC__) && !defined(__clang__)
#define NMPC_LU_UNROLL _Pragma("GCC unroll 12")
#else
#define NMPC_LU_UNROLL
#endif

namespace nmpc {

namespace detail {
/// b <- K^{-1} b for nrhs columns of b (leading dimension ldb), from DenseLu's factors, blocked
/// with the AVX2 kernels (src/qp/detail/avx2_kernels.cpp). False, with b untouched, where those
/// are not available.
bool lu_solve_blocked(Index n, const double* lu, const Index* perm, double* b, Index ldb, Index nrhs);
/// The same for n <= kLuSolveSmallMax, four right-hand sides at a time in AVX2 vectors (the
/// small systems' several right-hand sides). False, with b untouched, where AVX2 is not available.
inline constexpr Index kLuSolveSmallMax = 32;
bool lu_solve_small(Index n, const double* lu, const Index* perm, double* b, Index ldb, Index nrhs);
/// DenseLu's factorization of the n x n a (in place, the same pivoting rule), blocked with the
/// AVX2 kernels. False, with a untouched, where those are not available.
bool lu_factor_blocked(Index n, double* a, Index* perm);
}  // namespace detail

class DenseLu {
 public:
  void resize(Index n) {
    n_ = n;
    lu_.setZero(n, n);
    perm_.assign(static_cast<std::size_t>(n), 0);
  }
  Index size() const { return n_; }

  /// Factors k (n x n, n = size()).
  template <class M>
  void compute(const M& k) {
    if constexpr (requires { k.data(); k.outerStride(); } && !M::IsRowMajor && M::InnerStrideAtCompileTime == 1) {
      // Column by column: Eigen's assignment from a block of run-time strides costs about ten
      // instructions per entry at these sizes.
      const double* src = k.data();
      const Index ld = k.outerStride();
      double* dst = lu_.data();
      for (Index j = 0; j < n_; ++j)
        for (Index i = 0; i < n_; ++i) dst[i + j * n_] = src[i + j * ld];
    } else {
      lu_ = k;
    }
    if (n_ >= kBlockedSolve && detail::lu_factor_blocked(n_, lu_.data(), perm_.data())) return;
    dispatch([&](auto n) { factor(n, lu_.data(), perm_.data()); });
  }

  /// b <- K^{-1} b for b with size() rows (any number of columns, column-major storage).
  template <class M>
  void solve_in_place(M& b) const {
    if (n_ == 0) return;
    // Large systems with several right-hand sides (collocation's J_cc past nc = 32): blocked.
    if (n_ >= kBlockedSolve && b.cols() >= 2 &&
        detail::lu_solve_blocked(n_, lu_.data(), perm_.data(), &b.coeffRef(0, 0), b.outerStride(), b.cols())) {
      return;
    }
    // Small systems with several right-hand sides (collocation's J_cc below that): four at a time.
    if (n_ < kBlockedSolve && b.cols() >= 2 &&
        detail::lu_solve_small(n_, lu_.data(), perm_.data(), &b.coeffRef(0, 0), b.outerStride(), b.cols())) {
      return;
    }
    dispatch([&](auto n) {
      for (Index r = 0; r < b.cols(); ++r) solve(n, lu_.data(), perm_.data(), &b.coeffRef(0, r));
    });
  }

  /// x <- K^{-T} x: U' y = x, L' z = y, x = P' z.
  template <class V>
  void solve_transposed_in_place(V& x) const {
    if (n_ == 0) return;
    dispatch([&](auto n) { solve_transposed(n, lu_.data(), perm_.data(), &x[0]); });
  }

 private:
  // The kernels take the size as a compile-time constant (Fixed<N>) up to kFixedMax, where their
  // loops have constant trip counts and unroll, or at run time (an Index) above: one text of
  // each, the same operations in the same order, so both give the same bits.
  template <int N>
  struct Fixed {
    constexpr operator Index() const { return N; }  // NOLINT: used as the size
  };
  static constexpr int kFixedMax = 12;
  static constexpr Index kBlockedSolve = 32;  // from this size on, the blocked factor and solve

  template <int N = 1, class F>
  void dispatch(F&& f) const {
    if constexpr (N > kFixedMax) {
      f(n_);
    } else {
      if (n_ == N) {
        f(Fixed<N>{});
        return;
      }
      dispatch<N + 1>(std::forward<F>(f));
    }
  }

  template <class S>
  static void factor(S size, double* a, Index* perm) {
    const Index n = size;
    NMPC_LU_UNROLL
    for (Index c = 0; c < n; ++c) {
      double* col = a + c * n;
      Index p = c;
      NMPC_LU_UNROLL
      for (Index i = c + 1; i < n; ++i)
        if (std::abs(col[i]) > std::abs(col[p])) p = i;
      perm[c] = p;
      if (p != c) {
        NMPC_LU_UNROLL
        for (Index j = 0; j < n; ++j) std::swap(a[c + j * n], a[p + j * n]);
      }
      const double d = col[c];
      if (d != 0.0) {
        const double inv = 1.0 / d;
        NMPC_LU_UNROLL
        for (Index i = c + 1; i < n; ++i) col[i] *= inv;
      }
      NMPC_LU_UNROLL
      for (Index j = c + 1; j < n; ++j) {  // the trailing columns: axpys down contiguous columns
        double* cj = a + j * n;
        const double f = cj[c];
        if (f == 0.0) continue;
        NMPC_LU_UNROLL
        for (Index i = c + 1; i < n; ++i) cj[i] -= f * col[i];
      }
    }
  }

  template <class S>
  static void solve(S size, const double* a, const Index* perm, double* x) {
    const Index n = size;
    NMPC_LU_UNROLL
    for (Index c = 0; c < n; ++c) {
      const Index p = perm[c];
      if (p != c) std::swap(x[c], x[p]);
    }
    NMPC_LU_UNROLL
    for (Index c = 0; c < n; ++c) {  // L (unit lower)
      const double xc = x[c];
      const double* col = a + c * n;
      NMPC_LU_UNROLL
      for (Index i = c + 1; i < n; ++i) x[i] -= col[i] * xc;
    }
    NMPC_LU_UNROLL
    for (Index c = n - 1; c >= 0; --c) {  // U
      const double* col = a + c * n;
      const double xc = x[c] / col[c];
      x[c] = xc;
      NMPC_LU_UNROLL
      for (Index i = 0; i < c; ++i) x[i] -= col[i] * xc;
    }
  }

  template <class S>
  static void solve_transposed(S size, const double* a, const Index* perm, double* x) {
    const Index n = size;
    NMPC_LU_UNROLL
    for (Index c = 0; c < n; ++c) {
      const double* col = a + c * n;
      double s = x[c];
      NMPC_LU_UNROLL
      for (Index i = 0; i < c; ++i) s -= col[i] * x[i];
      x[c] = s / col[c];
    }
    NMPC_LU_UNROLL
    for (Index c = n - 1; c >= 0; --c) {
      const double* col = a + c * n;
      double s = x[c];
      NMPC_LU_UNROLL
      for (Index i = c + 1; i < n; ++i) s -= col[i] * x[i];
      x[c] = s;
    }
    NMPC_LU_UNROLL
    for (Index c = n - 1; c >= 0; --c) {
      const Index p = perm[c];
      if (p != c) std::swap(x[c], x[p]);
    }
  }

  Index n_ = 0;
  Matrix lu_;
  std::vector<Index> perm_;
};

}  // namespace nmpc

#undef NMPC_LU_UNROLL
