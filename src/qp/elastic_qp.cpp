#include "nmpc/qp/elastic_qp.hpp"

#include <algorithm>
#include <limits>

namespace nmpc {

ElasticQp::ElasticQp(const RiccatiIpmOptions& options) : options_(options), ipm_(options) {}

// Stage k of the elastic QP: inputs [u_k; e+; e-] (one pair per general row and state bound),
// the slacks boxed below by 0, the rows [the general rows; the state bounds as rows].
void ElasticQp::setup(const OcpQpDims& d) {
  OcpQpDims e = d;
  for (Index k = 0; k <= d.N; ++k) {
    const Index rows = d.ng[k] + d.nbx[k];
    e.nu[k] = d.nu[k] + 2 * rows;
    e.nbu[k] = d.nbu[k] + 2 * rows;
    e.nbx[k] = 0;
    e.ng[k] = rows;
  }
  dims_ = d;
  eqp_ = OcpQp(e);
  esol_ = OcpQpSolution(e);
  ipm_ = RiccatiIpm(options_);
  ipm_.setup(e);
  is_setup_ = true;
}

void ElasticQp::load(const OcpQp& qp, double rho) {
  const OcpQpDims& d = qp.dims;
  constexpr double l2 = 1.0;  // the slacks' quadratic term: strict convexity, negligible against rho
  for (Index k = 0; k <= d.N; ++k) {
    const Index nv = d.nu[k], ngk = d.ng[k], nbx = d.nbx[k], rows = ngk + nbx;
    if (k < d.N) {
      eqp_.A[k] = qp.A[k];
      eqp_.B[k].setZero();
      eqp_.B[k].leftCols(nv) = qp.B[k];
      eqp_.b[k] = qp.b[k];
    }
    eqp_.Q[k] = qp.Q[k];
    eqp_.q[k] = qp.q[k];
    eqp_.S[k].setZero();
    eqp_.S[k].topRows(nv) = qp.S[k];
    eqp_.R[k].setZero();
    eqp_.R[k].topLeftCorner(nv, nv) = qp.R[k];
    for (Index j = nv; j < nv + 2 * rows; ++j) eqp_.R[k](j, j) = 2.0 * l2;  // (no diagonal view: R may be empty)
    eqp_.r[k].head(nv) = qp.r[k];
    for (Index j = nv; j < nv + 2 * rows; ++j) eqp_.r[k][j] = rho;
    const Index nbu = d.nbu[k];
    for (Index i = 0; i < nbu; ++i) {
      eqp_.idxbu[k][i] = qp.idxbu[k][i];
      eqp_.lbu[k][i] = qp.lbu[k][i];
      eqp_.ubu[k][i] = qp.ubu[k][i];
    }
    for (Index j = 0; j < 2 * rows; ++j) {
      eqp_.idxbu[k][nbu + j] = nv + j;
      eqp_.lbu[k][nbu + j] = 0.0;
      eqp_.ubu[k][nbu + j] = kInf;
    }
    // Row i: (the original row, or the state bound's x component) + e+_i - e-_i.
    eqp_.C[k].setZero();
    eqp_.D[k].setZero();
    eqp_.C[k].topRows(ngk) = qp.C[k];
    eqp_.D[k].topLeftCorner(ngk, nv) = qp.D[k];
    eqp_.lg[k].head(ngk) = qp.lg[k];
    eqp_.ug[k].head(ngk) = qp.ug[k];
    // With x_0 fixed its bounds are ignored (ocp_qp.hpp): a measured state outside them is no
    // violation the plan could mend.
    const bool drop = k == 0 && d.x0_fixed;
    for (Index i = 0; i < nbx; ++i) {
      eqp_.C[k](ngk + i, qp.idxbx[k][i]) = 1.0;
      eqp_.lg[k][ngk + i] = drop ? -kInf : qp.lbx[k][i];
      eqp_.ug[k][ngk + i] = drop ? kInf : qp.ubx[k][i];
    }
    for (Index i = 0; i < rows; ++i) {
      eqp_.D[k](i, nv + i) = 1.0;
      eqp_.D[k](i, nv + rows + i) = -1.0;
    }
  }
  eqp_.x0 = qp.x0;
}

RiccatiIpmResult ElasticQp::solve(const OcpQp& qp, double rho, const RiccatiIpmOptions& tolerances,
                                  OcpQpSolution& solution) {
  RiccatiIpmResult er;
  if (!is_setup_ || !(qp.dims == dims_) || !solution.matches(dims_) || !(rho > 0.0)) {
    er.message = "ElasticQp: not set up for these dims, or rho <= 0";
    return er;
  }
  load(qp, rho);
  // RiccatiIpm's stationarity tolerance is relative to the largest cost entry, which here is
  // the penalty: 1e-10 relative to 1e4 left an SQP's stationarity at 1.4e-6 with a zero step,
  // iterate after iterate, to its cap. The elastic QP is held to the plain QP's absolute
  // tolerance instead, down to the rounding floor of terms of size rho.
  const double scale = cost_scale(qp), elastic_scale = std::max({2.0, scale, rho});
  constexpr double rounding = 100.0 * std::numeric_limits<double>::epsilon();
  ipm_.set_tolerances(std::max(tolerances.tol_stationarity * scale / elastic_scale, rounding), tolerances.tol_equality,
                      tolerances.tol_inequality, tolerances.tol_complementarity);
  ipm_.set_time_limit(tolerances.max_time_s);
  er = ipm_.solve(eqp_, esol_);
  if (er.status != SolveStatus::Solved) return er;
  // The violation the step leaves: the slacks (the dynamics and the input bounds are exact here).
  const OcpQpDims& d = qp.dims;
  violation_sum_ = 0.0;
  max_violation_ = 0.0;
  for (Index k = 0; k <= d.N; ++k) {
    const Index nv = d.nu[k], rows = d.ng[k] + d.nbx[k];
    for (Index j = nv; j < nv + 2 * rows; ++j) {
      const double e = std::max(0.0, esol_.u[k][j]);
      violation_sum_ += e;
      max_violation_ = std::max(max_violation_, e);
    }
  }
  // Back into the plain QP's layout: the step, the dynamics' and the rows' multipliers.
  for (Index k = 0; k <= d.N; ++k) {
    const Index nv = d.nu[k], ngk = d.ng[k], nbx = d.nbx[k], nbu = d.nbu[k];
    solution.x[k] = esol_.x[k];
    solution.u[k] = esol_.u[k].head(nv);
    if (k < d.N) solution.pi[k] = esol_.pi[k];
    solution.lam_lbu[k] = esol_.lam_lbu[k].head(nbu);
    solution.lam_ubu[k] = esol_.lam_ubu[k].head(nbu);
    solution.lam_lg[k] = esol_.lam_lg[k].head(ngk);
    solution.lam_ug[k] = esol_.lam_ug[k].head(ngk);
    solution.lam_lbx[k] = esol_.lam_lg[k].segment(ngk, nbx);
    solution.lam_ubx[k] = esol_.lam_ug[k].segment(ngk, nbx);
  }
  return er;
}

}  // namespace nmpc
