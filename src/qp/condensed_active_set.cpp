// CondensedIpm's dense active-set solve: the dual method of Goldfarb and Idnani (Math. Prog. 27,
// 1983) on the condensed QP
//     minimize 1/2 U'HU + g'U  subject to  each finite side of  lb_i <= a_i'U <= ub_i,
// H positive definite. It starts at the unconstrained minimum -H^{-1} g and adds the most
// violated side, one at a time, keeping the iterate optimal for the sides in its active set A
// (dual feasible: every multiplier >= 0), dropping a side whose multiplier would turn negative.
// Each change costs O(n^2) (Givens rotations on J = L^{-T} Q and on R, the triangular factor of
// J's first |A| columns against A's normals) plus O(n ni) for the sides' values; no Newton
// matrix is formed or factored per iteration. At the paper's sizes a closed-loop QP has a few
// active sides, where the interior point takes 6-10 Newton steps with a dense factor each.
//
// The warm start before it (solve_guessed_active_set, RiccatiIpmOptions::active_set_warm_rounds)
// takes a guessed active set whole: one reduced Cholesky per round instead of one change at a time.
//
// Notation: a side s < ni is row s's lower side (normal a_s, a_s'U >= lb_s); s >= ni is row
// s - ni's upper side (normal -a, -a'U >= -ub). Its value is v_s = normal'U - bound (>= 0 when
// satisfied); lam_[s] is its multiplier in the interior point's layout, so stationarity reads
// H U + g - sum_{s in A} lam_s normal_s = 0, the interior point's H U + g + A'(lam_u - lam_l) = 0.

#include "nmpc/qp/condensed_ipm.hpp"

#include "qp/detail/dense_cholesky.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace nmpc {

namespace {

// y += alpha x (n entries).
inline void axpy_column(Index n, double alpha, const double* x, double* y) {
  for (Index i = 0; i < n; ++i) y[i] += alpha * x[i];
}

// Rotation of two columns x, y (n entries): x <- c x + s y, y <- -s x + c y.
inline void rotate(Index n, double c, double s, double* x, double* y) {
  for (Index i = 0; i < n; ++i) {
    const double xi = x[i], yi = y[i];
    x[i] = c * xi + s * yi;
    y[i] = -s * xi + c * yi;
  }
}

}  // namespace

// (factor_active_set is in condensed_ipm.cpp, beside the Cholesky kernel it shares.)

// The warm start (RiccatiIpmOptions::active_set_warm_rounds). With the active box sides fixing
// their inputs (set B, values u_B at the bounds) and the active general rows W held at their
// bounds, the QP on the free inputs F is
//     minimize 1/2 u_F' H_FF u_F - r' u_F   subject to  A_WF u_F = b,
// r = -(g_F + H_FB u_B), b = bounds_W - A_WB u_B. With H_FF = L L', M = L^{-1} A_WF' and
// y = L^{-1} r: (M'M) nu = b - M'y, u_F = L^{-T} (y + M nu). A lower side's multiplier is nu,
// an upper side's -nu; a fixed input's is its row of H u + g - A_W' nu (signed alike).
bool CondensedIpm::solve_guessed_active_set(const OcpQpSolution& guess, int& solves) {
  const Index n = n_, ni = ni_, ns = 2 * ni_;
  solves = 0;
  load_guess_multipliers(guess);
  double largest = 0.0;
  for (Index s = 0; s < ns; ++s)
    if (mask_[s] > 0.0 && std::isfinite(lam_[s])) largest = std::max(largest, lam_[s]);
  const double cut = 1e-6 * largest;
  std::fill(as_in_.begin(), as_in_.end(), 0);
  for (Index i = 0; i < ni; ++i) {
    const double l = mask_[i] > 0.0 && std::isfinite(lam_[i]) ? lam_[i] : 0.0;
    const double h = mask_[ni + i] > 0.0 && std::isfinite(lam_[ni + i]) ? lam_[ni + i] : 0.0;
    if (std::max(l, h) > cut && std::max(l, h) > 0.0) as_in_[l >= h ? i : ni + i] = 1;
  }
  const double* H = hess_.data();
  const double* GT = g_rows_t_.data();
  double* L = factor_.data();   // H_FF's factor (leading dimension nF); the interior point
  double* dinv = dinv_.data();  // assembles its own matrix there
  double* M = as_j_.data();     // nF x q; the cold solve starts from as_j0_ again
  double* S = as_r_.data();     // q x q
  double* y = as_dv_.data();
  double* nu = as_mult_.data();
  double* rhs = as_z_.data();
  Index* pos = as_active_.data();  // the active general rows' sides (q of them)
  const double neg_tol = 0.5 * options_.tol_stationarity * cost_scale_;
  const double viol_tol = 0.5 * options_.tol_inequality;
  const int rounds = options_.active_set_warm_rounds;
  Index fewest_wrong = std::numeric_limits<Index>::max();
  int stalled_rounds = 0;
  for (int round = 0; round < rounds; ++round) {
    // F first in as_free_, then the fixed inputs; u_ holds the fixed values.
    std::fill(rhs, rhs + n, 0.0);  // marks the fixed inputs: 1
    for (Index i = 0; i < nb_; ++i) {
      for (const Index s : {i, ni + i}) {
        if (!as_in_[s]) continue;
        const Index v = idx_u_[i];
        if (rhs[v] != 0.0) return false;  // two rows fix one input: left to the cold solve
        rhs[v] = 1.0;
        u_[v] = d_[s];
      }
    }
    Index nf = 0;
    for (Index v = 0; v < n; ++v)
      if (rhs[v] == 0.0) as_free_[nf++] = v;
    {
      Index w = nf;
      for (Index v = 0; v < n; ++v)
        if (rhs[v] != 0.0) as_free_[w++] = v;
    }
    Index q = 0;
    for (Index s = 0; s < ns; ++s) {
      const Index row = s < ni ? s : s - ni;
      if (!as_in_[s] || row < nb_) continue;
      if (q == nf) return false;  // more active rows than free inputs: dependent
      pos[q++] = s;
    }
    ++solves;
    // H_FF packed, r = -(g_F + H_FB u_B).
    double hmax = 0.0;
    for (Index b = 0; b < nf; ++b) {
      const double* hc = H + as_free_[b] * n;
      double* lc = L + b * nf;
      for (Index a = b; a < nf; ++a) lc[a] = hc[as_free_[a]];
      hmax = std::max(hmax, std::abs(lc[b]));
      double r = -grad_[as_free_[b]];
      for (Index c = nf; c < n; ++c) r -= hc[as_free_[c]] * u_[as_free_[c]];
      y[b] = r;
    }
    if (!detail::dense::cholesky(nf, L, dinv)) return false;
    for (Index j = 0; j < nf; ++j)
      if (!(L[j * (nf + 1)] * L[j * (nf + 1)] > 1e-14 * hmax)) return false;
    detail::dense::solve_lower(nf, L, dinv, y);
    if (q > 0) {
      for (Index j = 0; j < q; ++j) {
        const Index s = pos[j], row = (s < ni ? s : s - ni) - nb_;
        const double* a = GT + row * n;
        double* m = M + j * nf;
        double fixed_part = 0.0;
        for (Index c = 0; c < nf; ++c) m[c] = a[as_free_[c]];
        for (Index c = nf; c < n; ++c) fixed_part += a[as_free_[c]] * u_[as_free_[c]];
        detail::dense::solve_lower(nf, L, dinv, m);
        nu[j] = d_[s] - fixed_part - detail::dense::dot(nf, m, y);
      }
      for (Index j = 0; j < q; ++j)
        for (Index i = j; i < q; ++i) S[i + j * q] = detail::dense::dot(nf, M + i * nf, M + j * nf);
      double* sdinv = rhs;  // q entries; the fixed-input marks are read no more
      if (!detail::dense::cholesky(q, S, sdinv)) return false;
      detail::dense::solve_lower(q, S, sdinv, nu);
      detail::dense::solve_lower_t(q, S, sdinv, nu);
      for (Index j = 0; j < q; ++j) detail::dense::axpy(nf, nu[j], M + j * nf, y);
    }
    detail::dense::solve_lower_t(nf, L, dinv, y);
    for (Index b = 0; b < nf; ++b) u_[as_free_[b]] = y[b];
    // Multipliers: every side 0 but the active ones.
    std::fill(lam_.data(), lam_.data() + ns, 0.0);
    for (Index j = 0; j < q; ++j) lam_[pos[j]] = pos[j] < ni ? nu[j] : -nu[j];
    for (Index i = 0; i < nb_; ++i) {
      for (const Index s : {i, ni + i}) {
        if (!as_in_[s]) continue;
        const Index v = idx_u_[i];
        double rho = grad_[v] + detail::dense::dot(n, H + v * n, u_.data());
        for (Index j = 0; j < q; ++j) {
          const Index row = (pos[j] < ni ? pos[j] : pos[j] - ni) - nb_;
          rho -= GT[row * n + v] * nu[j];
        }
        lam_[s] = s < ni ? rho : -rho;
      }
    }
    // The sides in the wrong state: active with a negative multiplier, or inactive and violated.
    // All of them change state for the next round (block principal pivoting) while that reduces
    // their number; after two rounds that did not, only the last of them (Murty's rule, which
    // cannot cycle on a box-constrained strictly convex QP).
    row_values(u_.data(), gz_.data());
    Index wrong = 0, last_wrong = -1;
    for (Index s = 0; s < ns; ++s) {
      bool bad = false;
      if (as_in_[s]) {
        bad = lam_[s] < -neg_tol || lam_[s] != lam_[s];
        if (!bad) lam_[s] = std::max(lam_[s], 0.0);
      } else if (mask_[s] > 0.0) {
        const double v = s < ni ? gz_[s] - d_[s] : d_[s] - gz_[s - ni];
        bad = v < -viol_tol || v != v;
      }
      if (bad) {
        ++wrong;
        last_wrong = s;
      }
    }
    const bool changed = wrong > 0;
    if (wrong < fewest_wrong) {
      fewest_wrong = wrong;
      stalled_rounds = 0;
    } else {
      ++stalled_rounds;
    }
    if (changed && stalled_rounds >= 2) {
      as_in_[last_wrong] ^= 1;
    } else if (changed) {
      for (Index s = 0; s < ns; ++s) {
        if (as_in_[s]) {
          if (lam_[s] < -neg_tol || lam_[s] != lam_[s]) as_in_[s] = 0;
        } else if (mask_[s] > 0.0) {
          const double v = s < ni ? gz_[s] - d_[s] : d_[s] - gz_[s - ni];
          if (v < -viol_tol || v != v) as_in_[s] = 1;
        }
      }
    }
    if (!changed) {
      for (Index s = 0; s < ns; ++s) {
        const double v = mask_[s] == 0.0 ? 1.0 : s < ni ? gz_[s] - d_[s] : d_[s] - gz_[s - ni];
        t_[s] = std::max(v, 0.0);
      }
      return true;
    }
  }
  return false;
}

// The dense normal of side s of a general row in as_normal_ (box rows never need one).
void CondensedIpm::side_normal(Index s) {
  const Index n = n_, ni = ni_;
  const Index row = s < ni ? s : s - ni;
  const double sign = s < ni ? 1.0 : -1.0;
  const double* g = g_rows_t_.data() + (row - nb_) * n;
  double* a = as_normal_.data();
  for (Index i = 0; i < n; ++i) a[i] = sign * g[i];
}

// Adds side s with the step vector dv = J' normal_s of the current J: rotations zero
// dv[q+1 ..], J's columns follow them, and dv[0 .. q] becomes R's new column.
void CondensedIpm::add_side(Index s, double multiplier) {
  const Index n = n_, q = as_count_;
  double* J = as_j_.data();
  double* dv = as_dv_.data();
  for (Index j = n - 1; j > q; --j) {
    const double a = dv[j - 1], b = dv[j];
    if (b == 0.0) continue;
    const double h = std::sqrt(a * a + b * b);
    const double c = a / h, sn = b / h;
    dv[j - 1] = h;
    dv[j] = 0.0;
    rotate(n, c, sn, J + (j - 1) * n, J + j * n);
  }
  double* rq = as_r_.data() + q * n;
  std::copy(dv, dv + q + 1, rq);
  as_active_[q] = s;
  as_mult_[q] = multiplier;
  as_in_[s] = 1;
  as_count_ = q + 1;
}

// Drops the active side at position l: R loses its column, rotations restore its triangle
// (and turn J's columns alike).
void CondensedIpm::drop_side(Index l) {
  const Index n = n_, q = as_count_;
  double* R = as_r_.data();
  double* J = as_j_.data();
  as_in_[as_active_[l]] = 0;
  for (Index j = l; j + 1 < q; ++j) {
    std::copy(R + (j + 1) * n, R + (j + 1) * n + j + 2, R + j * n);
    as_active_[j] = as_active_[j + 1];
    as_mult_[j] = as_mult_[j + 1];
  }
  for (Index j = l; j + 1 < q; ++j) {
    // Column j has a subdiagonal entry R[j+1, j] now: rotate rows j and j + 1.
    const double a = R[j + j * n], b = R[j + 1 + j * n];
    if (b != 0.0) {
      const double h = std::sqrt(a * a + b * b);
      const double c = a / h, sn = b / h;
      R[j + j * n] = h;
      R[j + 1 + j * n] = 0.0;
      for (Index k = j + 1; k + 1 < q; ++k) {
        const double x = R[j + k * n], y = R[j + 1 + k * n];
        R[j + k * n] = c * x + sn * y;
        R[j + 1 + k * n] = -sn * x + c * y;
      }
      rotate(n, c, sn, J + j * n, J + (j + 1) * n);
    }
  }
  as_count_ = q - 1;
}

CondensedIpm::ActiveSetOutcome CondensedIpm::solve_active_set(int& changes, std::chrono::steady_clock::time_point start) {
  const Index n = n_, ni = ni_, ns = 2 * ni_;
  changes = 0;
  if (as_factor_ == ActiveSetFactor::Stale) (void)factor_active_set();
  if (as_factor_ != ActiveSetFactor::Ready) return ActiveSetOutcome::NotConvex;
  // J starts as L^{-T} at every solve; the rotations of add_side / drop_side make it dense.
  std::copy(as_j0_.data(), as_j0_.data() + n * n, as_j_.data());
  const double* J = as_j_.data();
  double* dv = as_dv_.data();
  double* z = as_z_.data();
  double* r = as_rdual_.data();
  const double* a = as_normal_.data();
  // The unconstrained minimum U = -J J' g.
  for (Index j = 0; j < n; ++j) {
    double s = 0.0;
    for (Index i = 0; i <= j; ++i) s += J[i + j * n] * grad_[i];
    dv[j] = s;
  }
  std::fill(u_.data(), u_.data() + n, 0.0);
  for (Index j = 0; j < n; ++j) axpy_column(n, -dv[j], J + j * n, u_.data());
  as_count_ = 0;
  std::fill(as_in_.begin(), as_in_.end(), 0);
  const double tol = 0.5 * options_.tol_inequality;
  const int cap = 2 * static_cast<int>(n + ns) + 10;
  const bool timed = std::isfinite(options_.max_time_s);
  auto out_of_time = [&]() {
    return timed && std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > options_.max_time_s;
  };
  // The multipliers and slacks of the current iterate, in the interior point's layout.
  auto export_iterate = [&]() {
    std::fill(lam_.data(), lam_.data() + ns, 0.0);
    for (Index j = 0; j < as_count_; ++j) lam_[as_active_[j]] = std::max(0.0, as_mult_[j]);
    for (Index s = 0; s < ns; ++s) {
      const double v = mask_[s] == 0.0 ? 1.0 : s < ni ? gz_[s] - d_[s] : d_[s] - gz_[s - ni];
      t_[s] = std::max(v, 0.0);
    }
  };
  for (;;) {
    row_values(u_.data(), gz_.data());
    if (out_of_time()) {
      export_iterate();
      return ActiveSetOutcome::TimeLimit;
    }
    // The most violated side by its value over the row's norm (box rows: 1).
    Index p = -1;
    double worst = 0.0;
    for (Index s = 0; s < ns; ++s) {
      if (mask_[s] == 0.0 || as_in_[s]) continue;
      const double v = s < ni ? gz_[s] - d_[s] : d_[s] - gz_[s - ni];
      if (!(v < -tol)) {
        if (v != v) return ActiveSetOutcome::Failed;
        continue;
      }
      const Index row = s < ni ? s : s - ni;
      const double scaled = row < nb_ ? v : v * as_row_scale_[row - nb_];
      if (scaled < worst) {
        worst = scaled;
        p = s;
      }
    }
    if (p < 0) break;
    const Index row_p = p < ni ? p : p - ni;
    const double sign_p = p < ni ? 1.0 : -1.0;
    // A box row's normal is +-e_i: J' a is a row of J, a'U an entry of U.
    const Index box_p = row_p < nb_ ? idx_u_[row_p] : -1;
    if (box_p < 0) side_normal(p);
    double mult_p = 0.0;
    for (;;) {
      if (++changes > cap) return ActiveSetOutcome::Failed;
      const Index q = as_count_;
      // dv = J' a; z = J[:, q:] dv[q:] (the primal direction); r = R^{-1} dv[:q] (minus the
      // active multipliers' direction).
      double dv_norm2 = 0.0;
      if (box_p >= 0) {
        for (Index j = 0; j < n; ++j) {
          const double s = sign_p * J[box_p + j * n];
          dv[j] = s;
          dv_norm2 += s * s;
        }
      } else {
        for (Index j = 0; j < n; ++j) {
          double s = 0.0;
          for (Index i = 0; i < n; ++i) s += J[i + j * n] * a[i];
          dv[j] = s;
          dv_norm2 += s * s;
        }
      }
      std::fill(z, z + n, 0.0);
      double z_norm2 = 0.0;
      for (Index j = q; j < n; ++j) {
        axpy_column(n, dv[j], J + j * n, z);
        z_norm2 += dv[j] * dv[j];  // = z' a: J's columns are H-conjugate
      }
      const double* R = as_r_.data();
      for (Index i = q - 1; i >= 0; --i) {
        double s = dv[i];
        for (Index k = i + 1; k < q; ++k) s -= R[i + k * n] * r[k];
        r[i] = s / R[i + i * n];
      }
      // Partial (dual) step: the largest that keeps the active multipliers >= 0.
      double t1 = std::numeric_limits<double>::infinity();
      Index l = -1;
      for (Index j = 0; j < q; ++j) {
        if (r[j] > 0.0 && as_mult_[j] / r[j] < t1) {
          t1 = as_mult_[j] / r[j];
          l = j;
        }
      }
      // Full step: onto side p. A normal (numerically) in the span of the active normals has no
      // primal direction.
      double t2 = std::numeric_limits<double>::infinity();
      if (z_norm2 > 1e-12 * dv_norm2) {
        double value = 0.0;  // a_row' U
        if (box_p >= 0) {
          value = u_[box_p];
        } else {
          for (Index i = 0; i < n; ++i) value += a[i] * u_[i];
          value *= sign_p;
        }
        const double v = p < ni ? value - d_[p] : d_[p] - value;
        t2 = -v / z_norm2;
      }
      const double t = std::min(t1, t2);
      if (!std::isfinite(t)) return ActiveSetOutcome::Infeasible;
      for (Index j = 0; j < q; ++j) as_mult_[j] -= t * r[j];
      mult_p += t;
      if (std::isfinite(t2)) {
        for (Index i = 0; i < n; ++i) u_[i] += t * z[i];
      }
      if (t2 <= t1) {
        add_side(p, mult_p);
        break;
      }
      drop_side(l);
    }
  }
  export_iterate();
  return ActiveSetOutcome::Solved;
}

}  // namespace nmpc
