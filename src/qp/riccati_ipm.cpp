#include "nmpc/qp/riccati_ipm.hpp"

#include "core/detail/initialized_llt.hpp"

#include <algorithm>
#include <chrono>
#include <array>
#include <cmath>

// Notation of docs/formulation.md, "The OCP QP". Per stage k the inequality rows are ordered
// [box rows on u (nbu); box rows on x (nbx); general rows (ng)] = ni rows, g(z) their values, and
// each row has a lower side (index i) and an upper side (index ni + i):
//   lower:  g_i(z) - lb_i - t_i = 0,       upper:  ub_i - g_i(z) - t_{ni+i} = 0,      t, lam >= 0.
// An infinite side has mask 0: its lam is 0, its t is 1, its residuals are 0, and it adds nothing.

namespace nmpc {

namespace {

constexpr double kBig = 1e300;
constexpr std::size_t kStallWindow = 4;  // iterations over which the primal residual must stall

double inf_norm(const Vector& v) { return v.size() > 0 ? v.cwiseAbs().maxCoeff() : 0.0; }

// Cholesky of m with the smallest diagonal shift from the sequence 0, (reg0, 10 reg0, ... <= reg_max)
// times max(1, max |m_ii|) that makes it succeed. `work` receives m + shift I. Returns false if none does.
bool regularized_llt(const Matrix& m, Matrix& work, Eigen::LLT<Matrix>& llt, double reg0,
                     double reg_max, double& reg_used) {
  work = m;
  llt.compute(work);
  if (llt.info() == Eigen::Success) return true;
  // A factor of a matrix that is not positive definite: the Newton step of a nonconvex or
  // dual-degenerate problem. Shift the diagonal until it is (the step stays a descent direction;
  // the residuals are computed from the unshifted data, so convergence is still to the true KKT).
  // The shift is relative to the largest diagonal entry: near the solution W = lam / t puts
  // entries of 1e15 and more on the diagonal, and rounding alone then makes a pivot negative.
  const double scale = std::max(1.0, m.diagonal().cwiseAbs().maxCoeff());
  for (double reg = reg0; reg <= reg_max; reg *= 10.0) {
    work = m;
    work.diagonal().array() += reg * scale;
    llt.compute(work);
    if (llt.info() == Eigen::Success) {
      reg_used = std::max(reg_used, reg);
      return true;
    }
  }
  return false;
}

void symmetrize(Matrix& P) {
  const Index n = P.rows();
  for (Index j = 0; j < n; ++j) {
    for (Index i = j + 1; i < n; ++i) {
      const double a = 0.5 * (P(i, j) + P(j, i));
      P(i, j) = a;
      P(j, i) = a;
    }
  }
}

}  // namespace

std::string RiccatiIpmOptions::validate() const {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(tol_stationarity)) return "RiccatiIpmOptions: tol_stationarity must be > 0";
  if (!positive(tol_equality)) return "RiccatiIpmOptions: tol_equality must be > 0";
  if (!positive(tol_inequality)) return "RiccatiIpmOptions: tol_inequality must be > 0";
  if (!positive(tol_complementarity)) return "RiccatiIpmOptions: tol_complementarity must be > 0";
  if (max_iterations < 1) return "RiccatiIpmOptions: max_iterations must be >= 1";
  if (!(max_time_s > 0.0)) return "RiccatiIpmOptions: max_time_s must be positive";
  if (!positive(mu0)) return "RiccatiIpmOptions: mu0 must be > 0";
  if (!positive(initial_slack)) return "RiccatiIpmOptions: initial_slack must be > 0";
  if (!(step_fraction > 0.0 && step_fraction < 1.0)) {
    return "RiccatiIpmOptions: step_fraction must be in (0, 1)";
  }
  if (!positive(warm_start_push)) return "RiccatiIpmOptions: warm_start_push must be > 0";
  if (!positive(regularization)) return "RiccatiIpmOptions: regularization must be > 0";
  if (!(std::isfinite(max_regularization) && max_regularization >= regularization)) {
    return "RiccatiIpmOptions: max_regularization must be finite and >= regularization";
  }
  if (!(infeasibility_tolerance > 0.0 && infeasibility_tolerance < 1e-2)) {
    return "RiccatiIpmOptions: infeasibility_tolerance must be in (0, 1e-2)";
  }
  if (!(unboundedness_tolerance > 0.0 && unboundedness_tolerance < 1e-2)) {
    return "RiccatiIpmOptions: unboundedness_tolerance must be in (0, 1e-2)";
  }
  if (extra_refinement_steps < 0) return "RiccatiIpmOptions: extra_refinement_steps must be >= 0";
  if (!(divergence_limit > 1.0)) return "RiccatiIpmOptions: divergence_limit must be > 1";
  return {};
}

RiccatiIpm::RiccatiIpm(const RiccatiIpmOptions& options) : options_(options) {
  const std::string msg = options_.validate();
  if (!msg.empty()) throw SetupError(msg);
}

void RiccatiIpm::setup(const OcpQpDims& dims) {
  dims.validate();
  dims_ = dims;
  const auto n = static_cast<std::size_t>(dims.N + 1);
  st_.clear();
  st_.resize(n);  // default-inserted in place: a never-computed Eigen::LLT must not be copied
  for (std::size_t k = 0; k < n; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.nx = dims.nx[k];
    s.nu = dims.nu[k];
    s.nx1 = k + 1 < n ? dims.nx[k + 1] : 0;
    s.nbx = dims.nbx[k];
    s.nbu = dims.nbu[k];
    s.nb = s.nbx + s.nbu;
    s.ng = dims.ng[k];
    s.ni = s.nb + s.ng;
    const Index nx = s.nx, nu = s.nu, nx1 = s.nx1, ni = s.ni, ng = s.ng;
    for (Vector* v : {&s.x, &s.res_x, &s.dx, &s.qt, &s.p, &s.sx, &s.hx, &s.rho_x, &s.sdx}) v->setZero(nx);
    for (Vector* v : {&s.u, &s.res_u, &s.du, &s.rt, &s.lsu, &s.su, &s.hu, &s.rho_u, &s.sdu}) v->setZero(nu);
    for (Vector* v : {&s.pi, &s.res_pi, &s.dpi, &s.Pbp, &s.rho_pi, &s.sdpi}) v->setZero(nx1);
    for (Vector* v : {&s.lam, &s.t, &s.mask, &s.d, &s.res_t, &s.res_c, &s.dlam, &s.dt,
                      &s.dlam_aff, &s.dt_aff, &s.sdlam, &s.sdt}) {
      v->setZero(2 * ni);
    }
    for (Vector* v : {&s.gz, &s.dgz, &s.w, &s.v}) v->setZero(ni);
    s.Rt.setZero(nu, nu);
    s.St.setZero(nu, nx);
    s.Qt.setZero(nx, nx);
    s.CW.setZero(ng, nx);
    s.DW.setZero(ng, nu);
    s.BtP.setZero(nu, nx1);
    s.AtP.setZero(nx, nx1);
    s.Ru.setZero(nu, nu);
    s.Sk.setZero(nu, nx);
    s.P.setZero(nx, nx);
    s.llt = detail::initialized_llt(nu);
    s.llt_p = detail::initialized_llt(k == 0 && !dims.x0_fixed ? nx : 0);
    if (k == 0 && !dims.x0_fixed) s.P0.setZero(nx, nx);
  }
  is_setup_ = true;
}

bool RiccatiIpm::same_dims(const OcpQpDims& d) const {
  return is_setup_ && d.N == dims_.N && d.nx == dims_.nx && d.nu == dims_.nu &&
         d.nbx == dims_.nbx && d.nbu == dims_.nbu && d.ng == dims_.ng &&
         d.x0_fixed == dims_.x0_fixed;
}

RiccatiIpmResult RiccatiIpm::solve(const OcpQp& qp, OcpQpSolution& solution) {
  return run(qp, solution, false);
}

RiccatiIpmResult RiccatiIpm::solve_warm(const OcpQp& qp, OcpQpSolution& solution) {
  return run(qp, solution, true);
}

// The inequality data that the IPM needs each solve: which sides are finite (mask) and their
// bound values (d, zero on absent sides so that no infinity enters an arithmetic expression).
void RiccatiIpm::load_data(const OcpQp& qp) {
  n_active_ = 0;
  cost_scale_ = 1.0;
  for (Index k = 0; k <= dims_.N; ++k) {
    cost_scale_ = std::max({cost_scale_, inf_norm(qp.q[k]), inf_norm(qp.r[k]),
                            qp.Q[k].size() > 0 ? qp.Q[k].cwiseAbs().maxCoeff() : 0.0,
                            qp.R[k].size() > 0 ? qp.R[k].cwiseAbs().maxCoeff() : 0.0,
                            qp.S[k].size() > 0 ? qp.S[k].cwiseAbs().maxCoeff() : 0.0});
  }
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    auto set_row = [&](Index i, double lb, double ub, bool use) {
      const bool has_l = use && std::isfinite(lb);
      const bool has_u = use && std::isfinite(ub);
      s.mask[i] = has_l ? 1.0 : 0.0;
      s.d[i] = has_l ? lb : 0.0;
      s.mask[ni + i] = has_u ? 1.0 : 0.0;
      s.d[ni + i] = has_u ? ub : 0.0;
      n_active_ += (has_l ? 1 : 0) + (has_u ? 1 : 0);
    };
    for (Index i = 0; i < s.nbu; ++i) set_row(i, qp.lbu[k][i], qp.ubu[k][i], true);
    // With x_0 fixed, bounds on x_0 are constants and are dropped (see ocp_qp.hpp).
    const bool use_x = !(k == 0 && dims_.x0_fixed);
    for (Index i = 0; i < s.nbx; ++i) set_row(s.nbu + i, qp.lbx[k][i], qp.ubx[k][i], use_x);
    for (Index i = 0; i < s.ng; ++i) set_row(s.nb + i, qp.lg[k][i], qp.ug[k][i], true);
  }
}

void RiccatiIpm::compute_gz(const OcpQp& qp, Index k, const Vector& x, const Vector& u,
                            Vector& out) const {
  const detail::RiccatiStage& s = st_[k];
  for (Index i = 0; i < s.nbu; ++i) out[i] = u[qp.idxbu[k][i]];
  for (Index i = 0; i < s.nbx; ++i) out[s.nbu + i] = x[qp.idxbx[k][i]];
  if (s.ng > 0) {
    out.segment(s.nb, s.ng).noalias() = qp.C[k] * x;
    out.segment(s.nb, s.ng).noalias() += qp.D[k] * u;
  }
}

// out += G' y for y of size ni.
void RiccatiIpm::add_gt(const OcpQp& qp, Index k, const Vector& y, Vector& out_x,
                        Vector& out_u) const {
  const detail::RiccatiStage& s = st_[k];
  for (Index i = 0; i < s.nbu; ++i) out_u[qp.idxbu[k][i]] += y[i];
  for (Index i = 0; i < s.nbx; ++i) out_x[qp.idxbx[k][i]] += y[s.nbu + i];
  if (s.ng > 0) {
    out_x.noalias() += qp.C[k].transpose() * y.segment(s.nb, s.ng);
    out_u.noalias() += qp.D[k].transpose() * y.segment(s.nb, s.ng);
  }
}

void RiccatiIpm::init_cold(const OcpQp& qp) {
  // The initial multipliers scale with the cost: with Hessian entries of 1e6 the optimal
  // multipliers are of that size too, and starting them at 1 costs dozens of short steps.
  const double mu0 = options_.mu0 * cost_scale_;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.x.setZero();
    s.u.setZero();
    s.pi.setZero();
  }
  if (dims_.x0_fixed) st_[0].x = qp.x0;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    compute_gz(qp, k, s.x, s.u, s.gz);
    const Index ni = s.ni;
    for (Index i = 0; i < ni; ++i) {
      const double sl = s.gz[i] - s.d[i], su = s.d[ni + i] - s.gz[i];
      s.t[i] = s.mask[i] > 0.0 ? std::max(sl, options_.initial_slack) : 1.0;
      s.t[ni + i] = s.mask[ni + i] > 0.0 ? std::max(su, options_.initial_slack) : 1.0;
    }
    s.lam = s.mask.cwiseProduct((mu0 / s.t.array()).matrix());
  }
}

void RiccatiIpm::init_warm(const OcpQp& qp, const OcpQpSolution& g) {
  const double push = options_.warm_start_push;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.x = g.x[k];
    s.u = g.u[k];
    if (k < dims_.N) s.pi = g.pi[k];
  }
  if (dims_.x0_fixed) st_[0].x = qp.x0;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nbu = s.nbu, nb = s.nb;
    s.lam.segment(0, nbu) = g.lam_lbu[k];
    s.lam.segment(nbu, s.nbx) = g.lam_lbx[k];
    s.lam.segment(nb, s.ng) = g.lam_lg[k];
    s.lam.segment(ni, nbu) = g.lam_ubu[k];
    s.lam.segment(ni + nbu, s.nbx) = g.lam_ubx[k];
    s.lam.segment(ni + nb, s.ng) = g.lam_ug[k];
    compute_gz(qp, k, s.x, s.u, s.gz);
    // The guess is pushed into the interior: an IPM cannot start on the boundary (t = 0 or
    // lam = 0 would freeze that side), and a guess with a large complementarity gap is not warm.
    for (Index i = 0; i < ni; ++i) {
      const double sl = s.gz[i] - s.d[i], su = s.d[ni + i] - s.gz[i];
      const bool al = s.mask[i] > 0.0, au = s.mask[ni + i] > 0.0;
      s.t[i] = al ? std::max(sl, push) : 1.0;
      s.t[ni + i] = au ? std::max(su, push) : 1.0;
      s.lam[i] = al && std::isfinite(s.lam[i]) ? std::max(s.lam[i], push) : (al ? push : 0.0);
      s.lam[ni + i] =
          au && std::isfinite(s.lam[ni + i]) ? std::max(s.lam[ni + i], push) : (au ? push : 0.0);
    }
  }
}

void RiccatiIpm::compute_residuals(const OcpQp& qp) {
  const Index N = dims_.N;
  double stat = 0.0, eq = 0.0, ineq = 0.0, comp = 0.0, gap = 0.0;
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    // Stationarity (formulation.md): H z + [q; r] + [A'pi_k - pi_{k-1}; B'pi_k] - G'(lam_l - lam_u).
    s.res_u.noalias() = qp.R[k] * s.u;
    s.res_u.noalias() += qp.S[k] * s.x;
    s.res_u += qp.r[k];
    s.res_x.noalias() = qp.Q[k] * s.x;
    s.res_x.noalias() += qp.S[k].transpose() * s.u;
    s.res_x += qp.q[k];
    if (k < N) {
      s.res_u.noalias() += qp.B[k].transpose() * s.pi;
      s.res_x.noalias() += qp.A[k].transpose() * s.pi;
      s.res_pi.noalias() = qp.A[k] * s.x;
      s.res_pi.noalias() += qp.B[k] * s.u;
      s.res_pi += qp.b[k];
      s.res_pi -= st_[k + 1].x;
      eq = std::max(eq, inf_norm(s.res_pi));
    }
    if (k > 0) s.res_x -= st_[k - 1].pi;
    s.v = s.lam.tail(ni) - s.lam.head(ni);
    add_gt(qp, k, s.v, s.res_x, s.res_u);
    compute_gz(qp, k, s.x, s.u, s.gz);
    s.res_t.head(ni) = s.mask.head(ni).cwiseProduct(s.gz - s.d.head(ni) - s.t.head(ni));
    s.res_t.tail(ni) = s.mask.tail(ni).cwiseProduct(s.d.tail(ni) - s.gz - s.t.tail(ni));
    if (!(k == 0 && dims_.x0_fixed)) stat = std::max(stat, inf_norm(s.res_x));
    stat = std::max(stat, inf_norm(s.res_u));
    ineq = std::max(ineq, inf_norm(s.res_t));
    if (ni > 0) {
      const double c = s.lam.cwiseProduct(s.t).maxCoeff();
      comp = std::max(comp, c);
      gap += s.lam.dot(s.t);
    }
  }
  res_stat_ = stat;
  res_eq_ = eq;
  res_ineq_ = ineq;
  res_comp_ = comp;
  mu_ = n_active_ > 0 ? gap / static_cast<double>(n_active_) : 0.0;
}

// Condensed Hessians and the matrix part of the backward Riccati recursion (formulation.md):
//   Ru = Rt + B'P B,  Sk = St + B'P A,  P = Qt + A'P A - Sk' Ru^{-1} Sk,  P_N = Qt_N.
bool RiccatiIpm::factorize(const OcpQp& qp, double& reg_used) {
  const Index N = dims_.N;
  const double reg0 = options_.regularization, reg_max = options_.max_regularization;
  for (Index k = N; k >= 0; --k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    s.w = s.lam.head(ni).cwiseQuotient(s.t.head(ni)) + s.lam.tail(ni).cwiseQuotient(s.t.tail(ni));
    s.Rt = qp.R[k];
    s.St = qp.S[k];
    s.Qt = qp.Q[k];
    for (Index i = 0; i < s.nbu; ++i) {
      const Index j = qp.idxbu[k][i];
      s.Rt(j, j) += s.w[i];
    }
    for (Index i = 0; i < s.nbx; ++i) {
      const Index j = qp.idxbx[k][i];
      s.Qt(j, j) += s.w[s.nbu + i];
    }
    if (s.ng > 0) {
      s.CW.noalias() = s.w.segment(s.nb, s.ng).asDiagonal() * qp.C[k];
      s.DW.noalias() = s.w.segment(s.nb, s.ng).asDiagonal() * qp.D[k];
      s.Rt.noalias() += qp.D[k].transpose() * s.DW;
      s.St.noalias() += qp.D[k].transpose() * s.CW;
      s.Qt.noalias() += qp.C[k].transpose() * s.CW;
    }
    if (k < N) {
      const Matrix& P1 = st_[k + 1].P;
      s.BtP.noalias() = qp.B[k].transpose() * P1;
      s.AtP.noalias() = qp.A[k].transpose() * P1;
      s.Rt.noalias() += s.BtP * qp.B[k];
      s.St.noalias() += s.BtP * qp.A[k];
      s.P = s.Qt;
      s.P.noalias() += s.AtP * qp.A[k];
    } else {
      s.P = s.Qt;
    }
    if (s.nu > 0) {
      if (!regularized_llt(s.Rt, s.Ru, s.llt, reg0, reg_max, reg_used)) return false;
      s.Sk = s.St;
      s.llt.matrixL().solveInPlace(s.Sk);
      s.P.noalias() -= s.Sk.transpose() * s.Sk;
    }
    symmetrize(s.P);
    if (k == 0 && !dims_.x0_fixed && s.nx > 0) {
      if (!regularized_llt(s.P, s.P0, s.llt_p, reg0, reg_max, reg_used)) return false;
    }
  }
  return true;
}

// Vector part of the recursion and the forward substitution; then the slack and multiplier steps
// (formulation.md, "Newton step"). The right-hand side is (res_x, res_u, res_pi, res_t, res_c), or
// for `correction` the Newton-system residual (rho_x, rho_u, rho_pi, 0, 0) of the last step.
void RiccatiIpm::solve_newton(const OcpQp& qp, bool correction) {
  const Index N = dims_.N;
  for (Index k = N; k >= 0; --k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    const Vector& bb = correction ? s.rho_pi : s.res_pi;
    if (correction) {
      s.rt = s.rho_u;
      s.qt = s.rho_x;
    } else {
      // v = (rc_l + lam_l r_tl) / t_l - (rc_u + lam_u r_tu) / t_u; absent sides give 0.
      s.v = (s.res_c.head(ni) + s.lam.head(ni).cwiseProduct(s.res_t.head(ni)))
                .cwiseQuotient(s.t.head(ni)) -
            (s.res_c.tail(ni) + s.lam.tail(ni).cwiseProduct(s.res_t.tail(ni)))
                .cwiseQuotient(s.t.tail(ni));
      s.rt = s.res_u;
      s.qt = s.res_x;
      add_gt(qp, k, s.v, s.qt, s.rt);
    }
    if (k < N) {
      const detail::RiccatiStage& n1 = st_[k + 1];
      s.Pbp = n1.p;
      s.Pbp.noalias() += n1.P * bb;
      s.lsu = s.rt;
      s.lsu.noalias() += qp.B[k].transpose() * s.Pbp;
      s.p = s.qt;
      s.p.noalias() += qp.A[k].transpose() * s.Pbp;
    } else {
      s.lsu = s.rt;
      s.p = s.qt;
    }
    if (s.nu > 0) {
      s.llt.matrixL().solveInPlace(s.lsu);
      s.p.noalias() -= s.Sk.transpose() * s.lsu;
    }
  }
  detail::RiccatiStage& s0 = st_[0];
  if (dims_.x0_fixed || s0.nx == 0) {
    s0.dx.setZero();
  } else {
    s0.dx = -s0.p;
    s0.llt_p.solveInPlace(s0.dx);
  }
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    if (s.nu > 0) {
      // du = -L^{-T} (L^{-1} Sk dx + L^{-1} su)
      s.du = s.lsu;
      s.du.noalias() += s.Sk * s.dx;
      s.llt.matrixU().solveInPlace(s.du);
      s.du = -s.du;
    }
    if (k < N) {
      detail::RiccatiStage& n1 = st_[k + 1];
      n1.dx = correction ? s.rho_pi : s.res_pi;
      n1.dx.noalias() += qp.A[k] * s.dx;
      n1.dx.noalias() += qp.B[k] * s.du;
      s.dpi = n1.p;
      s.dpi.noalias() += n1.P * n1.dx;
    }
    const Index ni = s.ni;
    compute_gz(qp, k, s.dx, s.du, s.dgz);
    if (correction) {
      s.dt.head(ni) = s.mask.head(ni).cwiseProduct(s.dgz);
      s.dt.tail(ni) = -s.mask.tail(ni).cwiseProduct(s.dgz);
      s.dlam = -s.lam.cwiseProduct(s.dt).cwiseQuotient(s.t);
    } else {
      s.dt.head(ni) = s.mask.head(ni).cwiseProduct(s.dgz + s.res_t.head(ni));
      s.dt.tail(ni) = s.mask.tail(ni).cwiseProduct(s.res_t.tail(ni) - s.dgz);
      s.dlam = -(s.res_c + s.lam.cwiseProduct(s.dt)).cwiseQuotient(s.t);
    }
  }
}

// One step of iterative refinement on the full (uncondensed) Newton system. Condensing puts
// W = lam / t, which reaches 1e12 and more near the solution, into the stage Hessians; the
// condensed solve then leaves an error of about eps * W * |dz| in the stationarity block, which
// stalls the stationarity residual around 1e-8. The residual rho of the full system is computed
// from the unscaled data and solved for with the same factorization.
void RiccatiIpm::refine(const OcpQp& qp) {
  const Index N = dims_.N;
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    s.rho_u = s.res_u;
    s.rho_u.noalias() += qp.R[k] * s.du;
    s.rho_u.noalias() += qp.S[k] * s.dx;
    s.rho_x = s.res_x;
    s.rho_x.noalias() += qp.Q[k] * s.dx;
    s.rho_x.noalias() += qp.S[k].transpose() * s.du;
    if (k < N) {
      s.rho_u.noalias() += qp.B[k].transpose() * s.dpi;
      s.rho_x.noalias() += qp.A[k].transpose() * s.dpi;
      s.rho_pi = s.res_pi;
      s.rho_pi.noalias() += qp.A[k] * s.dx;
      s.rho_pi.noalias() += qp.B[k] * s.du;
      s.rho_pi -= st_[k + 1].dx;
    }
    if (k > 0) s.rho_x -= st_[k - 1].dpi;
    s.v = s.dlam.tail(ni) - s.dlam.head(ni);
    add_gt(qp, k, s.v, s.rho_x, s.rho_u);
    s.sdx = s.dx;
    s.sdu = s.du;
    s.sdpi = s.dpi;
    s.sdlam = s.dlam;
    s.sdt = s.dt;
  }
  solve_newton(qp, true);
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.dx += s.sdx;
    s.du += s.sdu;
    s.dpi += s.sdpi;
    s.dlam += s.sdlam;
    s.dt += s.sdt;
    compute_gz(qp, k, s.dx, s.du, s.dgz);  // G dz of the refined step, for the certificates
  }
}

// Backtracks alpha until every pair keeps lam_i t_i >= centrality * mean(lam t) at the new point
// (the wide neighbourhood of the central path). Without it Mehrotra's aggressive steps drive a few
// slacks to 1e-20 while mu is still 1e-8; W = lam / t then exceeds 1e20 and the Newton step loses
// every digit of stationarity.
double RiccatiIpm::centred_step(double alpha) const {
  const double gamma = options_.centrality;
  const double m = static_cast<double>(n_active_);
  for (int trial = 0; trial < 40; ++trial) {
    double gap = 0.0, min_pair = kBig;
    for (const detail::RiccatiStage& s : st_) {
      for (Index i = 0; i < 2 * s.ni; ++i) {
        if (s.mask[i] == 0.0) continue;
        const double pair = (s.lam[i] + alpha * s.dlam[i]) * (s.t[i] + alpha * s.dt[i]);
        gap += pair;
        min_pair = std::min(min_pair, pair);
      }
    }
    if (min_pair >= gamma * gap / m) return alpha;
    alpha *= 0.8;
  }
  return alpha;
}

double RiccatiIpm::max_step() const {
  double alpha = kBig;
  for (const detail::RiccatiStage& s : st_) {
    for (Index i = 0; i < 2 * s.ni; ++i) {
      if (s.dt[i] < 0.0) alpha = std::min(alpha, -s.t[i] / s.dt[i]);
      if (s.dlam[i] < 0.0) alpha = std::min(alpha, -s.lam[i] / s.dlam[i]);
    }
  }
  return alpha;
}

// Farkas: with y = (pi, lam) >= 0 on the inequalities, if E'pi - G'(lam_l - lam_u) = 0 on the free
// variables and pi'c + lam_l'lb - lam_u'ub > 0 (c the constant of the dynamics, x0's terms moved
// into the constants), no z satisfies the constraints (formulation.md, "Certificates"). The value
// for a feasible zf is at most ||zf||_1 ||s||_inf, so it must beat that with the current iterate
// standing in for zf.
bool RiccatiIpm::infeasibility_certificate(const OcpQp& qp, bool use_step) {
  const Index N = dims_.N;
  double ny = 0.0, neg = 0.0;
  for (const detail::RiccatiStage& s : st_) {
    const Vector& pi = use_step ? s.dpi : s.pi;
    const Vector& lam = use_step ? s.dlam : s.lam;
    ny = std::max({ny, inf_norm(pi), inf_norm(lam)});
    for (Index i = 0; i < 2 * s.ni; ++i) neg = std::max(neg, -lam[i]);
  }
  if (!(ny > 0.0) || !std::isfinite(ny)) return false;
  double sn = 0.0, value = 0.0, z1 = 0.0;
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Vector& pi = use_step ? s.dpi : s.pi;
    const Vector& lam = use_step ? s.dlam : s.lam;
    const Index ni = s.ni;
    const bool fixed0 = (k == 0 && dims_.x0_fixed);
    s.sx.setZero();
    s.su.setZero();
    if (k < N) {
      s.sx.noalias() += qp.A[k].transpose() * pi;
      s.su.noalias() += qp.B[k].transpose() * pi;
      value += pi.dot(qp.b[k]);
      if (fixed0) {
        s.Pbp.noalias() = qp.A[k] * s.x;  // the constant A_0 x0
        value += pi.dot(s.Pbp);
      }
    }
    if (k > 0) s.sx -= use_step ? st_[k - 1].dpi : st_[k - 1].pi;
    s.v = lam.tail(ni) - lam.head(ni);
    add_gt(qp, k, s.v, s.sx, s.su);
    for (Index i = 0; i < ni; ++i) value += lam[i] * s.d[i] - lam[ni + i] * s.d[ni + i];
    if (fixed0 && s.ng > 0) {
      // g = C x0 + D u: the bounds on D u are lb - C x0 and ub - C x0.
      s.dgz.segment(s.nb, s.ng).noalias() = qp.C[k] * s.x;
      value += s.v.segment(s.nb, s.ng).dot(s.dgz.segment(s.nb, s.ng));
    } else if (!fixed0) {
      z1 += s.x.lpNorm<1>();
    }
    if (!fixed0) sn = std::max(sn, inf_norm(s.sx));
    sn = std::max(sn, inf_norm(s.su));
    z1 += s.u.lpNorm<1>();
  }
  sn /= ny;
  value /= ny;
  neg /= ny;
  const double tol = options_.infeasibility_tolerance;
  return sn <= tol && neg <= tol && value > std::max(tol, 10.0 * z1 * sn);
}

// A recession direction d (the Newton step, normalized) with H d = 0, E d = 0, G d >= 0 on the
// finite lower sides and <= 0 on the finite upper sides, and a negative slope [q; r]'d makes the
// cost unbounded below (formulation.md, "Certificates").
bool RiccatiIpm::unboundedness_certificate(const OcpQp& qp) {
  const Index N = dims_.N;
  double nd = 0.0;
  for (const detail::RiccatiStage& s : st_) nd = std::max({nd, inf_norm(s.dx), inf_norm(s.du)});
  if (!(nd > 0.0) || !std::isfinite(nd)) return false;
  double hn = 0.0, en = 0.0, rec = 0.0, slope = 0.0;
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    s.hu.noalias() = qp.R[k] * s.du;
    s.hu.noalias() += qp.S[k] * s.dx;
    s.hx.noalias() = qp.Q[k] * s.dx;
    s.hx.noalias() += qp.S[k].transpose() * s.du;
    if (!(k == 0 && dims_.x0_fixed)) hn = std::max(hn, inf_norm(s.hx));
    hn = std::max(hn, inf_norm(s.hu));
    slope += qp.q[k].dot(s.dx) + qp.r[k].dot(s.du);
    // E dz = -res_pi by construction of the forward substitution.
    if (k < N) en = std::max(en, inf_norm(s.res_pi));
    for (Index i = 0; i < ni; ++i) {
      if (s.mask[i] > 0.0) rec = std::max(rec, -s.dgz[i]);
      if (s.mask[ni + i] > 0.0) rec = std::max(rec, s.dgz[i]);
    }
  }
  const double tol = options_.unboundedness_tolerance;
  return hn / nd <= tol && en / nd <= tol && rec / nd <= tol && slope / nd < -std::sqrt(tol);
}

// The cost at the current iterate, with the preallocated scratch (OcpQp::objective allocates).
double RiccatiIpm::objective_value(const OcpQp& qp) {
  double f = 0.0;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.hx.noalias() = qp.Q[k] * s.x;
    s.hu.noalias() = qp.R[k] * s.u;
    s.hu *= 0.5;
    s.hu.noalias() += qp.S[k] * s.x;
    f += 0.5 * s.x.dot(s.hx) + s.u.dot(s.hu) + qp.q[k].dot(s.x) + qp.r[k].dot(s.u);
  }
  return f;
}

void RiccatiIpm::store(const OcpQp& qp, OcpQpSolution& sol) const {
  (void)qp;
  for (Index k = 0; k <= dims_.N; ++k) {
    const detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nbu = s.nbu, nb = s.nb;
    sol.x[k] = s.x;
    sol.u[k] = s.u;
    if (k < dims_.N) sol.pi[k] = s.pi;
    sol.lam_lbu[k] = s.lam.segment(0, nbu);
    sol.lam_lbx[k] = s.lam.segment(nbu, s.nbx);
    sol.lam_lg[k] = s.lam.segment(nb, s.ng);
    sol.lam_ubu[k] = s.lam.segment(ni, nbu);
    sol.lam_ubx[k] = s.lam.segment(ni + nbu, s.nbx);
    sol.lam_ug[k] = s.lam.segment(ni + nb, s.ng);
  }
}

RiccatiIpmResult RiccatiIpm::run(const OcpQp& qp, OcpQpSolution& solution, bool warm) {
  const auto start = std::chrono::steady_clock::now();
  RiccatiIpmResult res;
  if (!same_dims(qp.dims) || !solution.matches(dims_)) {
    res.status = SolveStatus::Failed;
    res.message = "dims differ from setup";
    return res;
  }
  const Index N = dims_.N;
  load_data(qp);
  if (warm) {
    init_warm(qp, solution);
  } else {
    init_cold(qp);
  }
  const RiccatiIpmOptions& o = options_;
  const double m = static_cast<double>(n_active_);
  auto finish = [&](SolveStatus status, const char* message) {
    res.status = status;
    res.message = message;
    res.res_stationarity = res_stat_;
    res.res_equality = res_eq_;
    res.res_inequality = res_ineq_;
    res.res_complementarity = res_comp_;
    store(qp, solution);
    res.objective = objective_value(qp);
    return res;
  };
  // Primal residual of the last iterations: a Farkas certificate is only trusted while the primal
  // residual stalls (it cannot reach zero on an infeasible problem, and it falls by orders of
  // magnitude within a few iterations on a feasible one). This guards against rounding-made
  // "certificates" on badly scaled feasible problems.
  std::array<double, kStallWindow> primal_hist{};
  primal_hist.fill(kBig);
  auto stalled = [&]() {
    const double now = std::max(res_eq_, res_ineq_);
    return now > std::max(o.tol_equality, o.tol_inequality) && now > 0.1 * primal_hist.front();
  };
  for (int it = 0;; ++it) {
    compute_residuals(qp);
    res.iterations = it;
    std::rotate(primal_hist.begin(), primal_hist.begin() + 1, primal_hist.end());
    primal_hist.back() = std::max(res_eq_, res_ineq_);
    if (!(std::isfinite(res_stat_) && std::isfinite(res_eq_) && std::isfinite(res_ineq_) &&
          std::isfinite(res_comp_))) {
      return finish(SolveStatus::NumericalFailure, "non-finite iterate");
    }
    // Stationarity is a sum of cost-sized terms: its rounding floor grows with the cost's scale.
    if (res_stat_ <= o.tol_stationarity * cost_scale_ && res_eq_ <= o.tol_equality &&
        res_ineq_ <= o.tol_inequality && res_comp_ <= o.tol_complementarity) {
      return finish(SolveStatus::Solved, "solved");
    }
    if (stalled() && infeasibility_certificate(qp, false)) {
      return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
    }
    if (it >= o.max_iterations) return finish(SolveStatus::MaxIterations, "iteration limit");
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > o.max_time_s)
      return finish(SolveStatus::TimeLimit, "time budget exhausted");
    double reg_now = 0.0;
    if (!factorize(qp, reg_now)) {
      return finish(SolveStatus::NumericalFailure, "Riccati factor indefinite after regularization");
    }
    res.max_regularization = std::max(res.max_regularization, reg_now);
    // Predictor (affine scaling): target lam_i t_i = 0.
    double sigma = 0.0;
    if (n_active_ > 0) {
      for (detail::RiccatiStage& s : st_) s.res_c = s.lam.cwiseProduct(s.t);
      solve_newton(qp, false);
      const double a_aff = std::min(1.0, max_step());
      double gap_aff = 0.0;
      for (detail::RiccatiStage& s : st_) {
        gap_aff += (s.lam + a_aff * s.dlam).dot(s.t + a_aff * s.dt);
        s.dlam_aff = s.dlam;
        s.dt_aff = s.dt;
      }
      const double mu_aff = gap_aff / m;
      sigma = mu_ > 0.0 ? std::clamp(std::pow(mu_aff / mu_, 3.0), 0.0, 1.0) : 0.0;
      // Corrector: centring sigma mu plus Mehrotra's second-order term dlam_aff .* dt_aff. The
      // target never goes below a tenth of the complementarity tolerance: aiming lower buys nothing
      // and drives slacks to 1e-17, where W = lam / t swamps the Riccati factors in rounding.
      const double target = std::max(sigma * mu_, 0.1 * o.tol_complementarity);
      for (detail::RiccatiStage& s : st_) {
        s.res_c = s.mask.cwiseProduct(
            ((s.lam.cwiseProduct(s.t) + s.dlam_aff.cwiseProduct(s.dt_aff)).array() - target)
                .matrix());
      }
    } else {
      for (detail::RiccatiStage& s : st_) s.res_c.setZero();
    }
    solve_newton(qp, false);
    // A regularized factorization is only an approximation of the Newton matrix: refine more.
    const int refinements = reg_now > 0.0 ? 1 + o.extra_refinement_steps : 1;
    for (int r = 0; r < refinements; ++r) refine(qp);
    if (stalled() && infeasibility_certificate(qp, true)) {
      return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
    }
    if (unboundedness_certificate(qp)) {
      return finish(SolveStatus::Unbounded, "dual infeasible (unbounded direction)");
    }
    double alpha = std::min(1.0, o.step_fraction * max_step());
    if (n_active_ > 0) alpha = centred_step(alpha);
    double zmax = 0.0;
    for (Index k = 0; k <= N; ++k) {
      detail::RiccatiStage& s = st_[k];
      s.x += alpha * s.dx;
      s.u += alpha * s.du;
      s.pi += alpha * s.dpi;
      s.lam += alpha * s.dlam;
      s.t += alpha * s.dt;
      zmax = std::max({zmax, inf_norm(s.x), inf_norm(s.u), inf_norm(s.pi), inf_norm(s.lam)});
    }
    if (!(zmax <= o.divergence_limit)) {
      res.iterations = it + 1;
      compute_residuals(qp);
      if (stalled() && infeasibility_certificate(qp, false)) {
        return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
      }
      return finish(SolveStatus::NumericalFailure, "iterates diverge without a certificate");
    }
  }
}

}  // namespace nmpc
