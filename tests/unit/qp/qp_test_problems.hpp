// Test support for the OCP QP: seeded random QP families and an independent KKT checker.
//
// The generators build a feasible point (xf, uf) first (a rollout of random dynamics) and place
// the bounds around it, so every instance is feasible by construction; the linear cost pulls the
// unconstrained optimum far away, so that many bounds are active at the solution. The KKT checker
// recomputes stationarity, primal feasibility, dual feasibility and complementarity from the
// returned primal-dual point with its own loops, without any code of the solver.
//
// Shared by tests/unit/qp and tests/crosscheck (included as "unit/qp/qp_test_problems.hpp").
#pragma once

#include "nmpc/qp/ocp_qp.hpp"

#include <Eigen/QR>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

namespace nmpc::test {

struct RandomQpSpec {
  Index N = 10;
  Index nx_min = 2, nx_max = 2;  ///< nx[k] drawn in [nx_min, nx_max] per stage (equal: uniform)
  Index nu_min = 1, nu_max = 1;
  bool x0_fixed = true;
  double box_fraction = 0.7;     ///< probability that a component gets a box bound
  double one_sided = 0.2;        ///< probability that a present bound has one infinite side
  Index ng_max = 0;              ///< ng[k] drawn in [0, ng_max]
  double cost_pull = 5.0;        ///< scale of the linear cost (drives bounds active)
  double hess_min = 1e-1, hess_max = 1e1;  ///< eigenvalue range of each stage Hessian
  bool log_spread = false;       ///< eigenvalues log-uniform in [hess_min, hess_max]
  bool terminal_input = false;   ///< nu[N] > 0
};

inline double uniform(std::mt19937& rng, double a, double b) {
  return std::uniform_real_distribution<double>(a, b)(rng);
}
inline Index uniform_index(std::mt19937& rng, Index a, Index b) {
  return std::uniform_int_distribution<Index>(a, b)(rng);
}
inline Matrix random_matrix(std::mt19937& rng, Index rows, Index cols, double scale = 1.0) {
  Matrix m(rows, cols);
  for (Index j = 0; j < cols; ++j)
    for (Index i = 0; i < rows; ++i) m(i, j) = uniform(rng, -scale, scale);
  return m;
}
inline Vector random_vector(std::mt19937& rng, Index n, double scale = 1.0) {
  Vector v(n);
  for (Index i = 0; i < n; ++i) v[i] = uniform(rng, -scale, scale);
  return v;
}

/// A symmetric positive definite n x n matrix with eigenvalues in [lo, hi] (log-uniform when
/// log_spread), and both ends attained when n >= 2.
inline Matrix random_spd(std::mt19937& rng, Index n, double lo, double hi, bool log_spread) {
  if (n == 0) return Matrix(0, 0);
  Eigen::HouseholderQR<Matrix> qr(random_matrix(rng, n, n));
  const Matrix U = qr.householderQ();
  Vector ev(n);
  for (Index i = 0; i < n; ++i) {
    ev[i] = log_spread ? std::exp(uniform(rng, std::log(lo), std::log(hi))) : uniform(rng, lo, hi);
  }
  if (n >= 2) {
    ev[0] = lo;
    ev[n - 1] = hi;
  }
  Matrix H = U * ev.asDiagonal() * U.transpose();
  return 0.5 * (H + H.transpose());
}

/// Random dims from the spec (stage-varying when the ranges are not single values).
inline OcpQpDims random_dims(std::mt19937& rng, const RandomQpSpec& sp) {
  OcpQpDims d = OcpQpDims::uniform(sp.N, sp.nx_min, sp.nu_min, sp.x0_fixed);
  for (Index k = 0; k <= sp.N; ++k) {
    d.nx[k] = uniform_index(rng, sp.nx_min, sp.nx_max);
    d.nu[k] = (k < sp.N || sp.terminal_input) ? uniform_index(rng, sp.nu_min, sp.nu_max) : 0;
    d.ng[k] = uniform_index(rng, 0, sp.ng_max);
  }
  return d;
}

/// x_{k+1} = x_k + u_k, |u_k| <= 1 from x_0 = 0, unit costs, and x_N >= lower: infeasible for
/// lower > N, its bound active for lower just below N (the infeasibility tests of each solver).
inline OcpQp integrator_with_terminal_bound(Index N, double lower) {
  OcpQpDims d = OcpQpDims::uniform(N, 1, 1);
  d.nbu.assign(N + 1, 1);
  d.nbu[N] = 0;
  d.nbx[N] = 1;
  OcpQp qp(d);
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k](0, 0) = 1.0;
    if (k < N) {
      qp.A[k](0, 0) = 1.0;
      qp.B[k](0, 0) = 1.0;
      qp.R[k](0, 0) = 1.0;
      qp.lbu[k][0] = -1.0;
      qp.ubu[k][0] = 1.0;
    }
  }
  qp.x0 = Vector::Zero(1);
  qp.lbx[N][0] = lower;
  return qp;
}

/// A feasible QP: a point (xf, uf) satisfying the dynamics is built first, and every bound and
/// general constraint contains it (some with zero margin, so they are active or nearly so).
inline OcpQp random_feasible_qp(std::mt19937& rng, const RandomQpSpec& sp,
                                std::vector<Vector>* xf_out = nullptr,
                                std::vector<Vector>* uf_out = nullptr) {
  OcpQpDims d = random_dims(rng, sp);
  const Index N = d.N;
  // Choose box-bounded components first, since nbx/nbu are dims.
  std::vector<std::vector<Index>> bx(N + 1), bu(N + 1);
  for (Index k = 0; k <= N; ++k) {
    for (Index i = 0; i < d.nx[k]; ++i)
      if (uniform(rng, 0, 1) < sp.box_fraction) bx[k].push_back(i);
    for (Index i = 0; i < d.nu[k]; ++i)
      if (uniform(rng, 0, 1) < sp.box_fraction) bu[k].push_back(i);
    // A shuffled index order exercises idxb that is not 0..nb-1.
    std::shuffle(bx[k].begin(), bx[k].end(), rng);
    std::shuffle(bu[k].begin(), bu[k].end(), rng);
    d.nbx[k] = static_cast<Index>(bx[k].size());
    d.nbu[k] = static_cast<Index>(bu[k].size());
  }
  OcpQp qp(d);
  std::vector<Vector> xf(N + 1), uf(N + 1);
  xf[0] = random_vector(rng, d.nx[0], 2.0);
  for (Index k = 0; k <= N; ++k) {
    uf[k] = random_vector(rng, d.nu[k], 1.0);
    if (k < N) {
      // Operator norm in [0.5, 1.02]: contracting and slightly expanding stages both occur, and
      // the rollout stays of moderate size over N = 100.
      Matrix A = random_matrix(rng, d.nx[k + 1], d.nx[k], 1.0);
      if (A.size() > 0) {
        const double nrm = Eigen::JacobiSVD<Matrix>(A).singularValues()(0);
        if (nrm > 0) A *= uniform(rng, 0.5, 1.02) / nrm;
      }
      qp.A[k] = A;
      qp.B[k] = random_matrix(rng, d.nx[k + 1], d.nu[k], 1.0);
      qp.b[k] = random_vector(rng, d.nx[k + 1], 0.5);
      xf[k + 1] = qp.A[k] * xf[k] + qp.B[k] * uf[k] + qp.b[k];
    }
    const Index nz = d.nx[k] + d.nu[k];
    const Matrix H = random_spd(rng, nz, sp.hess_min, sp.hess_max, sp.log_spread);
    qp.Q[k] = H.topLeftCorner(d.nx[k], d.nx[k]);
    qp.R[k] = H.bottomRightCorner(d.nu[k], d.nu[k]);
    qp.S[k] = H.bottomLeftCorner(d.nu[k], d.nx[k]);
    qp.q[k] = random_vector(rng, d.nx[k], sp.cost_pull);
    qp.r[k] = random_vector(rng, d.nu[k], sp.cost_pull);
    auto bound_pair = [&](double value, double& lb, double& ub) {
      // Margins are positive, so (xf, uf) is a Slater point and the multipliers are bounded;
      // zero margins on many bounds of a few free variables can leave a feasible set of one point
      // without KKT multipliers. The cost pull makes bounds active at the optimum instead.
      lb = value - uniform(rng, 0.02, 1.5);
      ub = value + uniform(rng, 0.02, 1.5);
      const double side = uniform(rng, 0, 1);
      if (side < 0.5 * sp.one_sided) {
        lb = -kInf;
      } else if (side < sp.one_sided) {
        ub = kInf;
      }
    };
    qp.idxbx[k] = bx[k];
    for (Index i = 0; i < d.nbx[k]; ++i)
      bound_pair(xf[k][bx[k][i]], qp.lbx[k][i], qp.ubx[k][i]);
    qp.idxbu[k] = bu[k];
    for (Index i = 0; i < d.nbu[k]; ++i)
      bound_pair(uf[k][bu[k][i]], qp.lbu[k][i], qp.ubu[k][i]);
    if (d.ng[k] > 0) {
      qp.C[k] = random_matrix(rng, d.ng[k], d.nx[k]);
      qp.D[k] = random_matrix(rng, d.ng[k], d.nu[k]);
      const Vector g = qp.C[k] * xf[k] + qp.D[k] * uf[k];
      for (Index i = 0; i < d.ng[k]; ++i) bound_pair(g[i], qp.lg[k][i], qp.ug[k][i]);
    }
  }
  qp.x0 = xf[0];
  if (xf_out) *xf_out = xf;
  if (uf_out) *uf_out = uf;
  return qp;
}

/// The same QP in scaled variables x = diag(sx_k) xs, u = diag(su_k) us, with scale factors
/// log-uniform in [1/spread, spread] per component and stage, every general row multiplied by a
/// factor from the same range and the cost by one: a badly scaled twin with the same optimum (up
/// to the scaling) for a solver without its own scaling.
inline OcpQp badly_scaled(std::mt19937& rng, const OcpQp& qp, double spread) {
  OcpQp s = qp;
  const OcpQpDims& d = qp.dims;
  auto factor = [&]() { return std::exp(uniform(rng, -std::log(spread), std::log(spread))); };
  std::vector<Vector> sx(d.N + 1), su(d.N + 1);
  for (Index k = 0; k <= d.N; ++k) {
    sx[k].resize(d.nx[k]);
    su[k].resize(d.nu[k]);
    for (Index i = 0; i < d.nx[k]; ++i) sx[k][i] = factor();
    for (Index i = 0; i < d.nu[k]; ++i) su[k][i] = factor();
  }
  const double cost = factor();
  for (Index k = 0; k <= d.N; ++k) {
    const auto Sx = sx[k].asDiagonal();
    const auto Su = su[k].asDiagonal();
    s.Q[k] = cost * (Sx * qp.Q[k] * Sx);
    s.R[k] = cost * (Su * qp.R[k] * Su);
    s.S[k] = cost * (Su * qp.S[k] * Sx);
    s.q[k] = cost * (Sx * qp.q[k]);
    s.r[k] = cost * (Su * qp.r[k]);
    if (k < d.N) {
      const Vector inv = sx[k + 1].cwiseInverse();
      s.A[k] = inv.asDiagonal() * qp.A[k] * Sx;
      s.B[k] = inv.asDiagonal() * qp.B[k] * Su;
      s.b[k] = inv.asDiagonal() * qp.b[k];
    }
    for (Index i = 0; i < d.nbx[k]; ++i) {
      const double f = sx[k][qp.idxbx[k][i]];
      s.lbx[k][i] = qp.lbx[k][i] / f;
      s.ubx[k][i] = qp.ubx[k][i] / f;
    }
    for (Index i = 0; i < d.nbu[k]; ++i) {
      const double f = su[k][qp.idxbu[k][i]];
      s.lbu[k][i] = qp.lbu[k][i] / f;
      s.ubu[k][i] = qp.ubu[k][i] / f;
    }
    for (Index i = 0; i < d.ng[k]; ++i) {
      const double f = factor();
      s.C[k].row(i) = f * (qp.C[k].row(i) * Sx);
      s.D[k].row(i) = f * (qp.D[k].row(i) * Su);
      s.lg[k][i] = f * qp.lg[k][i];
      s.ug[k][i] = f * qp.ug[k][i];
    }
  }
  s.x0 = qp.x0.cwiseQuotient(sx[0]);
  return s;
}

/// KKT residuals of a primal-dual point, computed independently of any solver.
struct KktErrors {
  double stationarity = 0;    ///< max |grad_z L| over the free variables
  double dynamics = 0;        ///< max |A x + B u + b - x_next|, and |x_0 - x0| if fixed
  double primal = 0;          ///< max bound / general constraint violation
  double dual = 0;            ///< max negative multiplier, or nonzero multiplier on an inf side
  double complementarity = 0; ///< max |lam * (g - bound)| over finite sides
  double max_multiplier = 0;  ///< max |pi|, |lam| (for relative tolerances)
  double max() const { return std::max({stationarity, dynamics, primal, dual, complementarity}); }
};

inline KktErrors kkt_errors(const OcpQp& qp, const OcpQpSolution& s) {
  KktErrors e;
  const OcpQpDims& d = qp.dims;
  const Index N = d.N;
  auto side = [&](double lam_l, double lam_u, double value, double lb, double ub) {
    e.max_multiplier = std::max({e.max_multiplier, std::abs(lam_l), std::abs(lam_u)});
    e.dual = std::max({e.dual, -lam_l, -lam_u});
    if (std::isfinite(lb)) {
      e.primal = std::max(e.primal, lb - value);
      e.complementarity = std::max(e.complementarity, std::abs(lam_l * (value - lb)));
    } else {
      e.dual = std::max(e.dual, std::abs(lam_l));
    }
    if (std::isfinite(ub)) {
      e.primal = std::max(e.primal, value - ub);
      e.complementarity = std::max(e.complementarity, std::abs(lam_u * (ub - value)));
    } else {
      e.dual = std::max(e.dual, std::abs(lam_u));
    }
    return lam_u - lam_l;  // the coefficient of grad g in grad L
  };
  for (Index k = 0; k <= N; ++k) {
    const bool fixed0 = k == 0 && d.x0_fixed;
    Vector gx = qp.Q[k] * s.x[k] + qp.S[k].transpose() * s.u[k] + qp.q[k];
    Vector gu = qp.R[k] * s.u[k] + qp.S[k] * s.x[k] + qp.r[k];
    if (k < N) {
      gx += qp.A[k].transpose() * s.pi[k];
      gu += qp.B[k].transpose() * s.pi[k];
      const Vector c = qp.A[k] * s.x[k] + qp.B[k] * s.u[k] + qp.b[k] - s.x[k + 1];
      e.dynamics = std::max(e.dynamics, c.cwiseAbs().maxCoeff());
      e.max_multiplier = std::max(e.max_multiplier, s.pi[k].cwiseAbs().maxCoeff());
    }
    if (k > 0) gx -= s.pi[k - 1];
    for (Index i = 0; i < d.nbu[k]; ++i) {
      const Index j = qp.idxbu[k][i];
      gu[j] += side(s.lam_lbu[k][i], s.lam_ubu[k][i], s.u[k][j], qp.lbu[k][i], qp.ubu[k][i]);
    }
    if (!fixed0) {
      for (Index i = 0; i < d.nbx[k]; ++i) {
        const Index j = qp.idxbx[k][i];
        gx[j] += side(s.lam_lbx[k][i], s.lam_ubx[k][i], s.x[k][j], qp.lbx[k][i], qp.ubx[k][i]);
      }
    }
    if (d.ng[k] > 0) {
      const Vector g = qp.C[k] * s.x[k] + qp.D[k] * s.u[k];
      Vector coef(d.ng[k]);
      for (Index i = 0; i < d.ng[k]; ++i) {
        coef[i] = side(s.lam_lg[k][i], s.lam_ug[k][i], g[i], qp.lg[k][i], qp.ug[k][i]);
      }
      gx += qp.C[k].transpose() * coef;
      gu += qp.D[k].transpose() * coef;
    }
    if (!fixed0 && gx.size() > 0) e.stationarity = std::max(e.stationarity, gx.cwiseAbs().maxCoeff());
    if (gu.size() > 0) e.stationarity = std::max(e.stationarity, gu.cwiseAbs().maxCoeff());
  }
  if (d.x0_fixed && d.nx[0] > 0) {
    e.dynamics = std::max(e.dynamics, (s.x[0] - qp.x0).cwiseAbs().maxCoeff());
  }
  return e;
}

/// Largest absolute entry over the QP's data (finite bounds included), at least 1.
inline double data_scale(const OcpQp& qp) {
  double m = 1.0;
  auto upd = [&](const auto& v) {
    for (const auto& a : v)
      for (Index i = 0; i < a.size(); ++i)
        if (std::isfinite(a.data()[i])) m = std::max(m, std::abs(a.data()[i]));
  };
  upd(qp.A); upd(qp.B); upd(qp.b); upd(qp.Q); upd(qp.S); upd(qp.R); upd(qp.q); upd(qp.r);
  upd(qp.C); upd(qp.D); upd(qp.lbx); upd(qp.ubx); upd(qp.lbu); upd(qp.ubu); upd(qp.lg); upd(qp.ug);
  return m;
}

/// Max difference between two solutions' primal parts (x, u), and of the dynamics multipliers.
inline double primal_difference(const OcpQpSolution& a, const OcpQpSolution& b) {
  double m = 0;
  for (std::size_t k = 0; k < a.x.size(); ++k) {
    if (a.x[k].size() > 0) m = std::max(m, (a.x[k] - b.x[k]).cwiseAbs().maxCoeff());
    if (a.u[k].size() > 0) m = std::max(m, (a.u[k] - b.u[k]).cwiseAbs().maxCoeff());
  }
  return m;
}
inline double primal_scale(const OcpQpSolution& a) {
  double m = 1;
  for (std::size_t k = 0; k < a.x.size(); ++k) {
    if (a.x[k].size() > 0) m = std::max(m, a.x[k].cwiseAbs().maxCoeff());
    if (a.u[k].size() > 0) m = std::max(m, a.u[k].cwiseAbs().maxCoeff());
  }
  return m;
}
inline double dual_difference(const OcpQpSolution& a, const OcpQpSolution& b) {
  double m = 0;
  auto upd = [&](const std::vector<Vector>& p, const std::vector<Vector>& q) {
    for (std::size_t k = 0; k < p.size(); ++k)
      if (p[k].size() > 0) m = std::max(m, (p[k] - q[k]).cwiseAbs().maxCoeff());
  };
  upd(a.pi, b.pi);
  upd(a.lam_lbx, b.lam_lbx); upd(a.lam_ubx, b.lam_ubx);
  upd(a.lam_lbu, b.lam_lbu); upd(a.lam_ubu, b.lam_ubu);
  upd(a.lam_lg, b.lam_lg); upd(a.lam_ug, b.lam_ug);
  return m;
}

// The next problem of a warm-start test: the cost's linear terms moved by up to cost_step, x0 by
// up to x0_step (as the next SQP iteration or MPC step sees it); the same random draws in the
// same order as the loops this replaced, so the seeded tests keep their instances.
inline OcpQp perturbed(std::mt19937& rng, const OcpQp& qp, double cost_step, double x0_step) {
  OcpQp next = qp;
  for (Index k = 0; k <= qp.dims.N; ++k) {
    next.q[k] += random_vector(rng, next.q[k].size(), cost_step);
    next.r[k] += random_vector(rng, next.r[k].size(), cost_step);
  }
  next.x0 += random_vector(rng, next.x0.size(), x0_step);
  return next;
}

// A double integrator driven far from its start (x0 = (5, 0)) through tight input bounds
// (|u| <= 0.1): most input bounds are active, so the condensed active set needs many changes
// (more than its budget of max(10, N / 3) for N >= 24). x0 fixed, input boxes only.
inline OcpQp tight_input_lq(Index N) {
  OcpQpDims dims = OcpQpDims::uniform(N, 2, 1);
  for (Index k = 0; k < N; ++k) dims.nbu[k] = 1;
  OcpQp qp(dims);
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k].setIdentity();
    if (k == N) break;
    qp.A[k] << 1.0, 0.1, 0.0, 1.0;
    qp.B[k] << 0.0, 0.1;
    qp.R[k](0, 0) = 0.01;
    qp.lbu[k][0] = -0.1;
    qp.ubu[k][0] = 0.1;
  }
  qp.x0 << 5.0, 0.0;
  qp.validate();
  return qp;
}

}  // namespace nmpc::test
