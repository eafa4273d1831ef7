// DenseLu: LU with partial pivoting of a small square matrix at run-time size, in place, with
// no allocation after resize(): P K = L U (row pivots by largest magnitude, as
// Eigen::PartialPivLU). For the SQP's per-interval eliminations (8 x 8 to 12 x 12 with a few
// right-hand sides), where Eigen's blocked LU and its level-3 triangular solver cost several
// times their arithmetic. A zero pivot is kept (the solves then give non-finite values, which
// the caller's finiteness checks see), as Eigen does.
#pragma once

#include "nmpc/core/types.hpp"

#include <cmath>
#include <utility>
#include <vector>

namespace nmpc {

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
    const Index n = n_;
    lu_ = k;
    double* a = lu_.data();
    for (Index c = 0; c < n; ++c) {
      double* col = a + c * n;
      Index p = c;
      for (Index i = c + 1; i < n; ++i)
        if (std::abs(col[i]) > std::abs(col[p])) p = i;
      perm_[static_cast<std::size_t>(c)] = p;
      if (p != c)
        for (Index j = 0; j < n; ++j) std::swap(a[c + j * n], a[p + j * n]);
      const double d = col[c];
      if (d != 0.0) {
        const double inv = 1.0 / d;
        for (Index i = c + 1; i < n; ++i) col[i] *= inv;
      }
      for (Index j = c + 1; j < n; ++j) {  // the trailing columns: axpys down contiguous columns
        double* cj = a + j * n;
        const double f = cj[c];
        if (f == 0.0) continue;
        for (Index i = c + 1; i < n; ++i) cj[i] -= f * col[i];
      }
    }
  }

  /// b <- K^{-1} b for b with size() rows (any number of columns, column-major storage).
  template <class M>
  void solve_in_place(M& b) const {
    const Index n = n_;
    const double* a = lu_.data();
    for (Index r = 0; r < b.cols(); ++r) {
      double* x = &b.coeffRef(0, r);
      for (Index c = 0; c < n; ++c) {
        const Index p = perm_[static_cast<std::size_t>(c)];
        if (p != c) std::swap(x[c], x[p]);
      }
      for (Index c = 0; c < n; ++c) {  // L (unit lower)
        const double xc = x[c];
        const double* col = a + c * n;
        for (Index i = c + 1; i < n; ++i) x[i] -= col[i] * xc;
      }
      for (Index c = n - 1; c >= 0; --c) {  // U
        const double* col = a + c * n;
        const double xc = x[c] / col[c];
        x[c] = xc;
        for (Index i = 0; i < c; ++i) x[i] -= col[i] * xc;
      }
    }
  }

  /// x <- K^{-T} x: U' y = x, L' z = y, x = P' z.
  template <class V>
  void solve_transposed_in_place(V& x) const {
    const Index n = n_;
    const double* a = lu_.data();
    for (Index c = 0; c < n; ++c) {
      const double* col = a + c * n;
      double s = x[c];
      for (Index i = 0; i < c; ++i) s -= col[i] * x[i];
      x[c] = s / col[c];
    }
    for (Index c = n - 1; c >= 0; --c) {
      const double* col = a + c * n;
      double s = x[c];
      for (Index i = c + 1; i < n; ++i) s -= col[i] * x[i];
      x[c] = s;
    }
    for (Index c = n - 1; c >= 0; --c) {
      const Index p = perm_[static_cast<std::size_t>(c)];
      if (p != c) std::swap(x[c], x[p]);
    }
  }

 private:
  Index n_ = 0;
  Matrix lu_;
  std::vector<Index> perm_;
};

}  // namespace nmpc
