#include "nmpc/qp/riccati_ipm.hpp"

#include "qp/detail/small_dense.hpp"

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

namespace sd = detail::small;

double inf_norm(const Vector& v) { return sd::amax(v.size(), v.data()); }

// Partial Cholesky (first nc columns, sd::potrf_lower) of the symmetric n x n matrix whose lower
// triangle is m (leading dimension ldm), into work (ldw), with the smallest shift of the first nc
// diagonal entries from the sequence 0, (reg0, 10 reg0, ... <= reg_max) times max(1, max |m_ii|,
// i < nc) that makes it succeed. Returns false if none does.
bool regularized_potrf(Index n, Index nc, const double* m, Index ldm, double* work, Index ldw,
                       double reg0, double reg_max, double& reg_used) {
  auto load = [&]() {
    for (Index j = 0; j < n; ++j) std::copy(m + j * ldm + j, m + j * ldm + n, work + j * ldw + j);
  };
  load();
  if (sd::potrf_lower(n, nc, work, ldw)) return true;
  // A factor of a matrix that is not positive definite: the Newton step of a nonconvex or
  // dual-degenerate problem. Shift the diagonal until it is (the step stays a descent direction;
  // the residuals are computed from the unshifted data, so convergence is still to the true KKT).
  // The shift is relative to the largest diagonal entry: near the solution W = lam / t puts
  // entries of 1e15 and more on the diagonal, and rounding alone then makes a pivot negative.
  double scale = 1.0;
  for (Index i = 0; i < nc; ++i) scale = std::max(scale, std::abs(m[i + i * ldm]));
  for (double reg = reg0; reg <= reg_max; reg *= 10.0) {
    load();
    for (Index i = 0; i < nc; ++i) work[i + i * ldw] += reg * scale;
    if (sd::potrf_lower(n, nc, work, ldw)) {
      reg_used = std::max(reg_used, reg);
      return true;
    }
  }
  return false;
}

// Views into a stage's factor F (column-major nz x nz, leading dimension nz), z = [u; x]:
// L (nu x nu lower), Lk = St' L^{-T} (nx x nu) and P (nx x nx, full after mirror_lower).
const double* fac_L(const detail::RiccatiStage& s) { return s.F.data(); }
const double* fac_Lk(const detail::RiccatiStage& s) { return s.F.data() + s.nu; }
Index fac_P_offset(const detail::RiccatiStage& s) {
  return s.nx > 0 ? s.nu * s.nz + s.nu : 0;  // no offset past an empty block
}
const double* fac_P(const detail::RiccatiStage& s) { return s.F.data() + fac_P_offset(s); }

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
  if (!positive(warm_start_multiplier_push)) return "RiccatiIpmOptions: warm_start_multiplier_push must be > 0";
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
  st_.resize(n);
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
    s.nz = s.nu + s.nx;
    const Index nx = s.nx, nx1 = s.nx1, ni = s.ni, ng = s.ng, nz = s.nz;
    for (Vector* v : {&s.z, &s.res_z, &s.dz, &s.lp, &s.rho_z, &s.sdz, &s.sz, &s.hz}) {
      v->setZero(nz);
    }
    for (Vector* v : {&s.pi, &s.res_pi, &s.dpi, &s.Pbp, &s.rho_pi, &s.sdpi}) v->setZero(nx1);
    for (Vector* v : {&s.lam, &s.t, &s.mask, &s.d, &s.res_t, &s.res_c, &s.dlam, &s.dt,
                      &s.dlam_aff, &s.dt_aff, &s.sdlam, &s.sdt}) {
      v->setZero(2 * ni);
    }
    for (Vector* v : {&s.gz, &s.dgz, &s.w, &s.v}) v->setZero(ni);
    for (Matrix* m : {&s.H, &s.H0, &s.M, &s.F}) m->setZero(nz, nz);
    s.BA.setZero(nx1, nz);
    s.PBA.setZero(nx1, nz);
    s.DC.setZero(ng, nz);
    s.GW.setZero(ng, nz);
    const Index np0 = k == 0 && !dims.x0_fixed ? nx : 0;
    s.P0.setZero(np0, np0);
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

// The data that the IPM needs each solve: which inequality sides are finite (mask) and their
// bound values (d, zero on absent sides so that no infinity enters an arithmetic expression); the
// stage matrices on z = [u; x] in contiguous storage, so that each product is one small kernel.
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
    const Index ni = s.ni, nu = s.nu, nx = s.nx;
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

    s.H.topLeftCorner(nu, nu) = qp.R[k];
    s.H.topRightCorner(nu, nx) = qp.S[k];
    s.H.bottomLeftCorner(nx, nu) = qp.S[k].transpose();
    s.H.bottomRightCorner(nx, nx) = qp.Q[k];
    // The factorization reads lower triangles only; Q enters as (Q + Q')/2, as it did when P was
    // symmetrized after the recursion (R: its lower triangle, as Eigen::LLT read it).
    for (Index j = 0; j < nx; ++j) {
      for (Index i = j; i < nx; ++i) {
        s.H(nu + i, nu + j) = 0.5 * (qp.Q[k](i, j) + qp.Q[k](j, i));
      }
    }
    s.H0.triangularView<Eigen::Lower>() = s.H;
    s.H.bottomRightCorner(nx, nx) = qp.Q[k];  // the residuals use the data as given
    if (k < dims_.N) {
      s.BA.leftCols(nu) = qp.B[k];
      s.BA.rightCols(nx) = qp.A[k];
    }
    if (s.ng > 0) {
      s.DC.leftCols(nu) = qp.D[k];
      s.DC.rightCols(nx) = qp.C[k];
    }
  }
}

// out = g(z): the box rows pick components of z, the general rows are [D C] z.
void RiccatiIpm::compute_gz(const OcpQp& qp, Index k, const Vector& z, Vector& out) const {
  const detail::RiccatiStage& s = st_[k];
  for (Index i = 0; i < s.nbu; ++i) out[i] = z[qp.idxbu[k][i]];
  for (Index i = 0; i < s.nbx; ++i) out[s.nbu + i] = z[s.nu + qp.idxbx[k][i]];
  if (s.ng > 0) {
    double* g = out.data() + s.nb;
    std::fill(g, g + s.ng, 0.0);
    sd::gemv_n(s.ng, s.nz, 1.0, s.DC.data(), s.ng, z.data(), g);
  }
}

// out_z += G' y for y of size ni.
void RiccatiIpm::add_gt(const OcpQp& qp, Index k, const Vector& y, Vector& out_z) const {
  const detail::RiccatiStage& s = st_[k];
  for (Index i = 0; i < s.nbu; ++i) out_z[qp.idxbu[k][i]] += y[i];
  for (Index i = 0; i < s.nbx; ++i) out_z[s.nu + qp.idxbx[k][i]] += y[s.nbu + i];
  if (s.ng > 0) sd::gemv_t(s.ng, s.nz, 1.0, s.DC.data(), s.ng, y.data() + s.nb, out_z.data());
}

void RiccatiIpm::init_cold(const OcpQp& qp) {
  // The initial multipliers scale with the cost: with Hessian entries of 1e6 the optimal
  // multipliers are of that size too, and starting them at 1 costs dozens of short steps.
  const double mu0 = options_.mu0 * cost_scale_;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.z.setZero();
    s.pi.setZero();
  }
  if (dims_.x0_fixed) st_[0].xs(st_[0].z) = qp.x0;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    compute_gz(qp, k, s.z, s.gz);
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
  // Slacks are in the constraints' units, multipliers in the cost's: separate floors.
  const double push = options_.warm_start_push;
  const double push_lam = options_.warm_start_multiplier_push;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.xs(s.z) = g.x[k];
    s.us(s.z) = g.u[k];
    if (k < dims_.N) s.pi = g.pi[k];
  }
  if (dims_.x0_fixed) st_[0].xs(st_[0].z) = qp.x0;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nbu = s.nbu, nb = s.nb;
    s.lam.segment(0, nbu) = g.lam_lbu[k];
    s.lam.segment(nbu, s.nbx) = g.lam_lbx[k];
    s.lam.segment(nb, s.ng) = g.lam_lg[k];
    s.lam.segment(ni, nbu) = g.lam_ubu[k];
    s.lam.segment(ni + nbu, s.nbx) = g.lam_ubx[k];
    s.lam.segment(ni + nb, s.ng) = g.lam_ug[k];
    compute_gz(qp, k, s.z, s.gz);
    // The guess is pushed into the interior: an IPM cannot start on the boundary (t = 0 or
    // lam = 0 would freeze that side), and a guess with a large complementarity gap is not warm.
    for (Index i = 0; i < ni; ++i) {
      const double sl = s.gz[i] - s.d[i], su = s.d[ni + i] - s.gz[i];
      const bool al = s.mask[i] > 0.0, au = s.mask[ni + i] > 0.0;
      s.t[i] = al ? std::max(sl, push) : 1.0;
      s.t[ni + i] = au ? std::max(su, push) : 1.0;
      s.lam[i] = al && std::isfinite(s.lam[i]) ? std::max(s.lam[i], push_lam) : (al ? push_lam : 0.0);
      s.lam[ni + i] =
          au && std::isfinite(s.lam[ni + i]) ? std::max(s.lam[ni + i], push_lam) : (au ? push_lam : 0.0);
    }
  }
}

void RiccatiIpm::compute_residuals(const OcpQp& qp) {
  const Index N = dims_.N;
  double stat = 0.0, eq = 0.0, ineq = 0.0, comp = 0.0, gap = 0.0;
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz, nx1 = s.nx1;
    // Stationarity (formulation.md): H z + [r; q] + [B'pi_k; A'pi_k - pi_{k-1}] - G'(lam_l - lam_u).
    s.res_z.setZero();
    sd::gemv_n(nz, nz, 1.0, s.H.data(), nz, s.z.data(), s.res_z.data());
    s.us(s.res_z) += qp.r[k];
    s.xs(s.res_z) += qp.q[k];
    if (k < N) {
      sd::gemv_t(nx1, nz, 1.0, s.BA.data(), nx1, s.pi.data(), s.res_z.data());
      s.res_pi.setZero();
      sd::gemv_n(nx1, nz, 1.0, s.BA.data(), nx1, s.z.data(), s.res_pi.data());
      s.res_pi += qp.b[k];
      s.res_pi -= st_[k + 1].xs(st_[k + 1].z);
      eq = std::max(eq, inf_norm(s.res_pi));
    }
    if (k > 0) s.xs(s.res_z) -= st_[k - 1].pi;
    for (Index i = 0; i < ni; ++i) s.v[i] = s.lam[ni + i] - s.lam[i];
    add_gt(qp, k, s.v, s.res_z);
    compute_gz(qp, k, s.z, s.gz);
    for (Index i = 0; i < ni; ++i) {
      s.res_t[i] = s.mask[i] * (s.gz[i] - s.d[i] - s.t[i]);
      s.res_t[ni + i] = s.mask[ni + i] * (s.d[ni + i] - s.gz[i] - s.t[ni + i]);
    }
    if (!(k == 0 && dims_.x0_fixed)) stat = std::max(stat, sd::amax(nx, s.res_z.data() + nu));
    stat = std::max(stat, sd::amax(nu, s.res_z.data()));
    ineq = std::max(ineq, inf_norm(s.res_t));
    for (Index i = 0; i < 2 * ni; ++i) {
      const double pair = s.lam[i] * s.t[i];
      if (pair > comp || pair != pair) comp = pair;  // a NaN stays (non-finite iterate)
      gap += pair;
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
// On z = [u; x] this is one partial Cholesky of M = [Rt St'; St Qt] + [B A]' P_next [B A]: its
// first nu columns are [L; Sk' L^{-T}] (Ru = L L') and its trailing block becomes P.
bool RiccatiIpm::factorize(const OcpQp& qp, double& reg_used) {
  const Index N = dims_.N;
  const double reg0 = options_.regularization, reg_max = options_.max_regularization;
  for (Index k = N; k >= 0; --k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz, nx1 = s.nx1, ng = s.ng;
    for (Index i = 0; i < ni; ++i) s.w[i] = s.lam[i] / s.t[i] + s.lam[ni + i] / s.t[ni + i];
    s.M = s.H0;
    for (Index i = 0; i < s.nbu; ++i) {
      const Index j = qp.idxbu[k][i];
      s.M(j, j) += s.w[i];
    }
    for (Index i = 0; i < s.nbx; ++i) {
      const Index j = nu + qp.idxbx[k][i];
      s.M(j, j) += s.w[s.nbu + i];
    }
    if (ng > 0) {
      for (Index j = 0; j < nz; ++j) {
        for (Index r = 0; r < ng; ++r) s.GW(r, j) = s.w[s.nb + r] * s.DC(r, j);
      }
      sd::gemm_tn_lower(nz, ng, s.DC.data(), ng, s.GW.data(), ng, s.M.data(), nz);
    }
    if (k < N) {
      const detail::RiccatiStage& n1 = st_[k + 1];
      s.PBA.setZero();
      sd::gemm_nn(nx1, nz, nx1, fac_P(n1), n1.nz, s.BA.data(), nx1, s.PBA.data(), nx1);
      sd::gemm_tn_lower(nz, nx1, s.BA.data(), nx1, s.PBA.data(), nx1, s.M.data(), nz);
    }
    if (!regularized_potrf(nz, nu, s.M.data(), nz, s.F.data(), nz, reg0, reg_max, reg_used)) {
      return false;
    }
    double* P = s.F.data() + fac_P_offset(s);
    sd::mirror_lower(nx, P, nz);
    if (k == 0 && !dims_.x0_fixed && nx > 0) {
      if (!regularized_potrf(nx, nx, P, nz, s.P0.data(), nx, reg0, reg_max, reg_used)) return false;
    }
  }
  return true;
}

// Vector part of the recursion and the forward substitution; then the slack and multiplier steps
// (formulation.md, "Newton step"). The right-hand side is (res_z, res_pi, res_t, res_c), or for
// `correction` the Newton-system residual (rho_z, rho_pi, 0, 0) of the last step. `need_dpi`
// false skips dpi (the predictor's dpi is never used).
void RiccatiIpm::solve_newton(const OcpQp& qp, bool correction, bool need_dpi) {
  const Index N = dims_.N;
  for (Index k = N; k >= 0; --k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz, nx1 = s.nx1;
    // lp = [rt; qt] + [B A]' (P_next bb + p_next), then lsu = L^{-1} (...), p -= Sk' lsu.
    if (correction) {
      s.lp = s.rho_z;
    } else {
      // v = (rc_l + lam_l r_tl) / t_l - (rc_u + lam_u r_tu) / t_u; absent sides give 0.
      for (Index i = 0; i < ni; ++i) {
        s.v[i] = (s.res_c[i] + s.lam[i] * s.res_t[i]) / s.t[i] -
                 (s.res_c[ni + i] + s.lam[ni + i] * s.res_t[ni + i]) / s.t[ni + i];
      }
      s.lp = s.res_z;
      add_gt(qp, k, s.v, s.lp);
    }
    if (k < N) {
      const detail::RiccatiStage& n1 = st_[k + 1];
      const Vector& bb = correction ? s.rho_pi : s.res_pi;
      s.Pbp = n1.xs(n1.lp);
      sd::gemv_n(nx1, nx1, 1.0, fac_P(n1), n1.nz, bb.data(), s.Pbp.data());
      sd::gemv_t(nx1, nz, 1.0, s.BA.data(), nx1, s.Pbp.data(), s.lp.data());
    }
    if (nu > 0) {
      sd::trsv_ln(nu, fac_L(s), nz, s.lp.data());
      sd::gemv_n(nx, nu, -1.0, fac_Lk(s), nz, s.lp.data(), s.lp.data() + nu);
    }
  }
  detail::RiccatiStage& s0 = st_[0];
  if (dims_.x0_fixed || s0.nx == 0) {
    s0.xs(s0.dz).setZero();
  } else {
    double* dx0 = s0.dz.data() + s0.nu;
    for (Index i = 0; i < s0.nx; ++i) dx0[i] = -s0.lp[s0.nu + i];
    sd::trsv_ln(s0.nx, s0.P0.data(), s0.nx, dx0);
    sd::trsv_lt(s0.nx, s0.P0.data(), s0.nx, dx0);
  }
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz, nx1 = s.nx1;
    if (nu > 0) {
      // du = -L^{-T} (L^{-1} Sk dx + L^{-1} su)
      double* du = s.dz.data();
      std::copy(s.lp.data(), s.lp.data() + nu, du);
      sd::gemv_t(nx, nu, 1.0, fac_Lk(s), nz, du + nu, du);
      sd::trsv_lt(nu, fac_L(s), nz, du);
      for (Index i = 0; i < nu; ++i) du[i] = -du[i];
    }
    if (k < N) {
      detail::RiccatiStage& n1 = st_[k + 1];
      auto dx1 = n1.xs(n1.dz);
      dx1 = correction ? s.rho_pi : s.res_pi;
      sd::gemv_n(nx1, nz, 1.0, s.BA.data(), nx1, s.dz.data(), dx1.data());
      if (need_dpi) {
        s.dpi = n1.xs(n1.lp);
        sd::gemv_n(nx1, nx1, 1.0, fac_P(n1), n1.nz, dx1.data(), s.dpi.data());
      }
    }
    compute_gz(qp, k, s.dz, s.dgz);
    if (correction) {
      for (Index i = 0; i < ni; ++i) {
        s.dt[i] = s.mask[i] * s.dgz[i];
        s.dt[ni + i] = -s.mask[ni + i] * s.dgz[i];
      }
      for (Index i = 0; i < 2 * ni; ++i) s.dlam[i] = -(s.lam[i] * s.dt[i]) / s.t[i];
    } else {
      for (Index i = 0; i < ni; ++i) {
        s.dt[i] = s.mask[i] * (s.dgz[i] + s.res_t[i]);
        s.dt[ni + i] = s.mask[ni + i] * (s.res_t[ni + i] - s.dgz[i]);
      }
      for (Index i = 0; i < 2 * ni; ++i) s.dlam[i] = -(s.res_c[i] + s.lam[i] * s.dt[i]) / s.t[i];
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
    const Index ni = s.ni, nz = s.nz, nx1 = s.nx1;
    s.rho_z = s.res_z;
    sd::gemv_n(nz, nz, 1.0, s.H.data(), nz, s.dz.data(), s.rho_z.data());
    if (k < N) {
      sd::gemv_t(nx1, nz, 1.0, s.BA.data(), nx1, s.dpi.data(), s.rho_z.data());
      s.rho_pi = s.res_pi;
      sd::gemv_n(nx1, nz, 1.0, s.BA.data(), nx1, s.dz.data(), s.rho_pi.data());
      s.rho_pi -= st_[k + 1].xs(st_[k + 1].dz);
    }
    if (k > 0) s.xs(s.rho_z) -= st_[k - 1].dpi;
    for (Index i = 0; i < ni; ++i) s.v[i] = s.dlam[ni + i] - s.dlam[i];
    add_gt(qp, k, s.v, s.rho_z);
  }
  // Keep the first solution (the correction solve overwrites every entry of the step): swapping
  // the buffers is free, copying them is not.
  for (detail::RiccatiStage& s : st_) {
    s.sdz.swap(s.dz);
    s.sdpi.swap(s.dpi);
    s.sdlam.swap(s.dlam);
    s.sdt.swap(s.dt);
  }
  solve_newton(qp, true, true);
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.dz += s.sdz;
    s.dpi += s.sdpi;
    s.dlam += s.sdlam;
    s.dt += s.sdt;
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
      // Selects instead of branches: the signs of the step are unpredictable.
      const double at = s.dt[i] < 0.0 ? -s.t[i] / s.dt[i] : kBig;
      const double al = s.dlam[i] < 0.0 ? -s.lam[i] / s.dlam[i] : kBig;
      alpha = std::min(alpha, at);
      alpha = std::min(alpha, al);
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
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz, nx1 = s.nx1;
    const bool fixed0 = (k == 0 && dims_.x0_fixed);
    s.sz.setZero();  // [su; sx] = E'pi - G'(lam_l - lam_u) on the stage's variables
    if (k < N) {
      sd::gemv_t(nx1, nz, 1.0, s.BA.data(), nx1, pi.data(), s.sz.data());
      value += pi.dot(qp.b[k]);
      if (fixed0) {
        s.Pbp.setZero();  // the constant A_0 x0
        sd::gemv_n(nx1, nx, 1.0, s.BA.data() + nu * nx1, nx1, s.z.data() + nu, s.Pbp.data());
        value += pi.dot(s.Pbp);
      }
    }
    if (k > 0) s.xs(s.sz) -= use_step ? st_[k - 1].dpi : st_[k - 1].pi;
    s.v = lam.tail(ni) - lam.head(ni);
    add_gt(qp, k, s.v, s.sz);
    for (Index i = 0; i < ni; ++i) value += lam[i] * s.d[i] - lam[ni + i] * s.d[ni + i];
    if (fixed0 && s.ng > 0) {
      // g = C x0 + D u: the bounds on D u are lb - C x0 and ub - C x0.
      double* cx0 = s.dgz.data() + s.nb;
      std::fill(cx0, cx0 + s.ng, 0.0);
      sd::gemv_n(s.ng, nx, 1.0, s.DC.data() + nu * s.ng, s.ng, s.z.data() + nu, cx0);
      value += s.v.segment(s.nb, s.ng).dot(s.dgz.segment(s.nb, s.ng));
    } else if (!fixed0) {
      z1 += s.xs(s.z).lpNorm<1>();
    }
    if (!fixed0) sn = std::max(sn, sd::amax(nx, s.sz.data() + nu));
    sn = std::max(sn, sd::amax(nu, s.sz.data()));
    z1 += s.us(s.z).lpNorm<1>();
  }
  sn /= ny;
  value /= ny;
  neg /= ny;
  const double tol = options_.infeasibility_tolerance;
  return sn <= tol && neg <= tol && value > std::max(tol, 10.0 * z1 * sn);
}

// A recession direction d (the Newton step, normalized) with H d = 0, E d = 0, G d >= 0 on the
// finite lower sides and <= 0 on the finite upper sides, and a negative slope [q; r]'d makes the
// cost unbounded below (formulation.md, "Certificates"). The cheap tests run first: on most
// iterations the slope or E d already rules the certificate out and H d is never formed.
bool RiccatiIpm::unboundedness_certificate(const OcpQp& qp) {
  const Index N = dims_.N;
  double nd = 0.0;
  for (const detail::RiccatiStage& s : st_) nd = std::max(nd, inf_norm(s.dz));
  if (!(nd > 0.0) || !std::isfinite(nd)) return false;
  double en = 0.0, rec = 0.0, slope = 0.0;
  for (Index k = 0; k <= N; ++k) {
    const detail::RiccatiStage& s = st_[k];
    slope += qp.q[k].dot(s.xs(s.dz)) + qp.r[k].dot(s.us(s.dz));
    // E dz = -res_pi by construction of the forward substitution.
    if (k < N) en = std::max(en, inf_norm(s.res_pi));
  }
  const double tol = options_.unboundedness_tolerance;
  if (!(en / nd <= tol && slope / nd < -std::sqrt(tol))) return false;
  double hn = 0.0;
  for (Index k = 0; k <= N; ++k) {
    detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni;
    compute_gz(qp, k, s.dz, s.dgz);  // G dz of the refined step (refine() leaves it stale)
    for (Index i = 0; i < ni; ++i) {
      if (s.mask[i] > 0.0) rec = std::max(rec, -s.dgz[i]);
      if (s.mask[ni + i] > 0.0) rec = std::max(rec, s.dgz[i]);
    }
    s.hz.setZero();
    sd::gemv_n(s.nz, s.nz, 1.0, s.H.data(), s.nz, s.dz.data(), s.hz.data());
    if (!(k == 0 && dims_.x0_fixed)) hn = std::max(hn, sd::amax(s.nx, s.hz.data() + s.nu));
    hn = std::max(hn, sd::amax(s.nu, s.hz.data()));
  }
  return hn / nd <= tol && rec / nd <= tol;
}

// The cost at the current iterate, with the preallocated scratch (OcpQp::objective allocates).
double RiccatiIpm::objective_value(const OcpQp& qp) {
  double f = 0.0;
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.hz.setZero();
    sd::gemv_n(s.nz, s.nz, 0.5, s.H.data(), s.nz, s.z.data(), s.hz.data());
    f += s.z.dot(s.hz) + qp.q[k].dot(s.xs(s.z)) + qp.r[k].dot(s.us(s.z));
  }
  return f;
}

void RiccatiIpm::store(const OcpQp& qp, OcpQpSolution& sol) const {
  (void)qp;
  for (Index k = 0; k <= dims_.N; ++k) {
    const detail::RiccatiStage& s = st_[k];
    const Index ni = s.ni, nbu = s.nbu, nb = s.nb;
    sol.x[k] = s.xs(s.z);
    sol.u[k] = s.us(s.z);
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
      solve_newton(qp, false, false);
      const double a_aff = std::min(1.0, max_step());
      double gap_aff = 0.0;
      for (detail::RiccatiStage& s : st_) {
        for (Index i = 0; i < 2 * s.ni; ++i) {
          gap_aff += (s.lam[i] + a_aff * s.dlam[i]) * (s.t[i] + a_aff * s.dt[i]);
        }
        s.dlam_aff.swap(s.dlam);  // the corrector solve overwrites dlam and dt
        s.dt_aff.swap(s.dt);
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
    solve_newton(qp, false, true);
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
      s.z += alpha * s.dz;
      s.pi += alpha * s.dpi;
      s.lam += alpha * s.dlam;
      s.t += alpha * s.dt;
      zmax = std::max({zmax, inf_norm(s.z), inf_norm(s.pi), inf_norm(s.lam)});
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
