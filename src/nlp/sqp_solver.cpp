#include "nmpc/nlp/sqp_solver.hpp"

#include "detail/sqp_internal.hpp"
#include "qp/detail/avx2_kernels.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

// The SQP solver: options, setup, the iteration (solve) and the KKT test. Its pieces live beside
// it: sqp_qp.cpp (the QP of an iteration, from the stage blocks, and its elastic twin),
// sqp_globalization.cpp (filter, watchdog, second-order correction, merit search),
// sqp_regularization.cpp (the stage Hessian blocks made positive definite), sqp_real_time.cpp
// (the real-time iteration's preparation and feedback phases).

namespace nmpc {

SqpHessian parse_sqp_hessian(const std::string& word) {
  if (word == "exact") return SqpHessian::Exact;
  if (word == "gauss-newton") return SqpHessian::GaussNewton;
  throw SetupError("sqp hessian must be \"exact\" or \"gauss-newton\", got \"" + word + "\"");
}

const char* to_string(SqpHessian hessian) { return hessian == SqpHessian::Exact ? "exact" : "gauss-newton"; }

SqpGlobalization parse_sqp_globalization(const std::string& word) {
  if (word == "filter-line-search") return SqpGlobalization::FilterLineSearch;
  if (word == "merit-line-search") return SqpGlobalization::MeritLineSearch;
  if (word == "full-step") return SqpGlobalization::FullStep;
  throw SetupError("sqp globalization must be \"filter-line-search\", \"merit-line-search\" or \"full-step\", got \"" +
                   word + "\"");
}

const char* to_string(SqpGlobalization globalization) {
  switch (globalization) {
    case SqpGlobalization::FilterLineSearch: return "filter-line-search";
    case SqpGlobalization::MeritLineSearch: return "merit-line-search";
    case SqpGlobalization::FullStep: return "full-step";
  }
  return "filter-line-search";
}

RiccatiIpmOptions default_sqp_qp_options() {
  RiccatiIpmOptions o;
  o.tol_stationarity = 1e-10;
  o.tol_equality = 1e-10;
  o.tol_inequality = 1e-10;
  o.tol_complementarity = 1e-10;
  return o;
}

std::string SqpOptions::validate() const {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(tol_stationarity)) return "SqpOptions: tol_stationarity must be > 0";
  if (!positive(tol_equality)) return "SqpOptions: tol_equality must be > 0";
  if (!positive(tol_inequality)) return "SqpOptions: tol_inequality must be > 0";
  if (!positive(tol_complementarity)) return "SqpOptions: tol_complementarity must be > 0";
  if (max_iterations < 1) return "SqpOptions: max_iterations must be >= 1";
  if (!(max_time_s > 0.0)) return "SqpOptions: max_time_s must be positive";
  if (!positive(min_eigenvalue)) return "SqpOptions: min_eigenvalue must be > 0";
  if (!(std::isfinite(min_eigenvalue_relative) && min_eigenvalue_relative >= 0.0 && min_eigenvalue_relative < 1.0))
    return "SqpOptions: min_eigenvalue_relative must be in [0, 1)";
  if (!(armijo > 0.0 && armijo < 0.5)) return "SqpOptions: armijo must be in (0, 0.5)";
  if (!(backtracking > 0.0 && backtracking < 1.0)) return "SqpOptions: backtracking must be in (0, 1)";
  if (!(min_step > 0.0 && min_step < 1.0)) return "SqpOptions: min_step must be in (0, 1)";
  if (!(std::isfinite(penalty_margin) && penalty_margin >= 0.0)) return "SqpOptions: penalty_margin must be >= 0";
  if (!(filter_gamma_theta > 0.0 && filter_gamma_theta < 1.0)) return "SqpOptions: filter_gamma_theta must be in (0, 1)";
  if (!(filter_gamma_f > 0.0 && filter_gamma_f < 1.0)) return "SqpOptions: filter_gamma_f must be in (0, 1)";
  if (!positive(filter_delta)) return "SqpOptions: filter_delta must be > 0";
  if (!(std::isfinite(filter_s_theta) && filter_s_theta > 1.0)) return "SqpOptions: filter_s_theta must be > 1";
  if (!(std::isfinite(filter_s_f) && filter_s_f >= 1.0)) return "SqpOptions: filter_s_f must be >= 1";
  if (!positive(filter_theta_max)) return "SqpOptions: filter_theta_max must be > 0";
  if (!(positive(filter_theta_min) && filter_theta_min < filter_theta_max))
    return "SqpOptions: filter_theta_min must be in (0, filter_theta_max)";
  if (watchdog_trigger < 0) return "SqpOptions: watchdog_trigger must be >= 0";
  if (watchdog_iterations < 1) return "SqpOptions: watchdog_iterations must be >= 1";
  if (max_soc < 0) return "SqpOptions: max_soc must be >= 0";
  if (!(soc_decrease > 0.0 && soc_decrease < 1.0)) return "SqpOptions: soc_decrease must be in (0, 1)";
  if (!positive(elastic_penalty)) return "SqpOptions: elastic_penalty must be > 0";
  if (!(infeasibility_reduction >= 0.0 && infeasibility_reduction < 1.0))
    return "SqpOptions: infeasibility_reduction must be in [0, 1)";
  if (print_level < 0 || print_level > 1) return "SqpOptions: print_level must be 0 or 1";
  if (!(std::isfinite(newton_near_solution) && newton_near_solution >= 0.0))
    return "SqpOptions: newton_near_solution must be >= 0";
  if (!(std::isfinite(hessian_shift_initial) && hessian_shift_initial > 0.0))
    return "SqpOptions: hessian_shift_initial must be > 0";
  if (hessian_shift_trials < 0 || hessian_shift_trials > 60) return "SqpOptions: hessian_shift_trials must be in 0..60";
  if (!(std::isfinite(qp_tolerance_factor) && qp_tolerance_factor >= 0.0))
    return "SqpOptions: qp_tolerance_factor must be >= 0";
  if (!positive(qp_tolerance_max)) return "SqpOptions: qp_tolerance_max must be > 0";
  if (!positive(real_time_qp_tolerance)) return "SqpOptions: real_time_qp_tolerance must be > 0";
  const std::string qp_message = qp.validate();
  if (!qp_message.empty()) return "SqpOptions: qp: " + qp_message;
  // A QP's residuals become the NLP's at the next iterate: QPs solved more loosely than the SQP's
  // own tolerance leave it stalled above that tolerance until the iteration cap (seen: VdP with
  // QPs to 1e-6, every step 50 iterations and max_iterations).
  const struct {
    const char* name;
    double qp_tol, sqp_tol;
  } pairs[] = {{"stationarity", qp.tol_stationarity, tol_stationarity},
               {"equality", qp.tol_equality, tol_equality},
               {"inequality", qp.tol_inequality, tol_inequality},
               {"complementarity", qp.tol_complementarity, tol_complementarity}};
  for (const auto& p : pairs) {
    if (p.qp_tol > p.sqp_tol) {
      char text[200];
      std::snprintf(text, sizeof text,
                    "SqpOptions: qp.tol_%s (%.3g) must not exceed tol_%s (%.3g): the SQP cannot converge past its "
                    "QPs' tolerance",
                    p.name, p.qp_tol, p.name, p.sqp_tol);
      return text;
    }
  }
  return {};
}

namespace {

// The QP solver's options for this transcription: with soft-bound rows, the warm start's
// multiplier floor of with_soft_row_warm_start (without them the default floor is kept: a floor of
// 0.1 costs the CSTR 10%).
RiccatiIpmOptions qp_options(const StageStructuredNlp& problem, const SqpOptions& options) {
  const auto& rows = problem.stage_rows();
  const bool soft = std::any_of(rows.begin(), rows.end(), [](const StageRow& r) { return r.kind == RowKind::SoftBound; });
  return with_soft_row_warm_start(options.qp, soft ? problem.slack_l1_weight() : 0.0);
}

// The rate rows the QP holds: one per input, in input order, before the interval's other rows
// (the QP's state carries u_{k-1}); returns their count (0 or nu). Any other arrangement of the
// stated kinds is a SetupError, so that no row is dropped from the QP.
int checked_rate_rows(const StageStructuredNlp& problem) {
  const auto& rows = problem.stage_rows();
  int rate = 0;
  while (rate < static_cast<int>(rows.size()) && rows[static_cast<std::size_t>(rate)].kind == RowKind::Rate) {
    if (rows[static_cast<std::size_t>(rate)].input != rate)
      throw SetupError("SqpSolver: rate row " + std::to_string(rate) + " is on input " +
                       std::to_string(rows[static_cast<std::size_t>(rate)].input) + ": the QP holds one per input, in order");
    ++rate;
  }
  if (rate != 0 && rate != problem.nu())
    throw SetupError("SqpSolver: " + std::to_string(rate) + " rate rows for " + std::to_string(problem.nu()) +
                     " inputs: the QP holds one per input or none");
  for (std::size_t i = static_cast<std::size_t>(rate); i < rows.size(); ++i)
    if (rows[i].kind != RowKind::SoftBound && rows[i].kind != RowKind::Path)
      throw SetupError(std::string("SqpSolver: an interval's ") + to_string(rows[i].kind) +
                       " row after its rate rows: the QP holds only soft-bound and path rows there");
  return rate;
}

const SqpOptions& checked(const SqpOptions& options) {
  const std::string message = options.validate();
  if (!message.empty()) throw SetupError(message);
  return options;
}

// |m| times the slack of the side m belongs to (m > 0: upper, m < 0: lower), the slack clamped at
// zero: a side violated by v - ub > 0 has no slack left, and the violation is the inequality
// residual's (IPOPT measures complementarity on its relaxed bounds, the same at a violation below
// its relaxation). Counting m x violation here would make a step at the edge of feasibility, with
// multipliers of 1e4 on a side violated by 1.5e-9 (within tol_inequality), fail the test forever.
// A multiplier on an absent side counts in full.
double complementarity(double m, double v, double lb, double ub) {
  if (m > 0.0) return std::isfinite(ub) ? m * std::max(0.0, ub - v) : m;
  if (m < 0.0) return std::isfinite(lb) ? -m * std::max(0.0, v - lb) : -m;
  return 0.0;
}

}  // namespace


SqpSolver::SqpSolver(StageStructuredNlp& problem, const SqpOptions& options)
    : nlp_(problem), options_(checked(options)), ipm_(options_.qp_solver, qp_options(problem, options_)) {
  nx_ = nlp_.nx();
  nu_ = nlp_.nu();
  N_ = nlp_.horizon();
  nc_ = nlp_.inner_variables();
  nd_ = nlp_.dynamics_rows();
  nr_ = checked_rate_rows(nlp_);
  ns_ = nlp_.stage_size();
  nb_ = nlp_.block_rows();
  ngr_ = static_cast<int>(nb_) - nd_ - nr_;
  nterm_ = nlp_.terminal_row_count();
  ngen_ = ngr_ + nterm_;
  nv_ = static_cast<int>(ns_) - nx_ - nc_;  // u_k and the slacks s_k
  nxa_ = nx_ + (nr_ > 0 ? nu_ : 0);
  nz_ = nx_ + nv_;
  nw_ = nlp_.num_variables();
  ng_ = nlp_.num_constraints();
  if (nd_ != nc_ + nx_)
    throw SetupError("SqpSolver: a dynamics block must have as many rows as extra states plus x_{k+1} (" +
                     std::to_string(nd_) + " rows, " + std::to_string(nc_ + nx_) + " unknowns)");

  // Bounds the QP carries: only finite components (RiccatiIpm drops infinite sides, but each
  // listed row still costs work per iteration).
  auto bounded = [&](Index v) { return nlp_.is_bounded(v); };
  bx_.assign(N_ + 1, {});
  bu_.assign(N_ + 1, {});
  bc_.assign(N_ + 1, {});
  for (int k = 0; k <= N_; ++k) {
    for (Index i = 0; i < nx_ && k > 0; ++i)
      if (bounded(nlp_.state_offset(k) + i)) bx_[k].push_back(i);
    if (k == N_) break;
    for (Index i = 0; i < nv_; ++i)  // u_k, then s_k >= 0
      if (bounded(nlp_.control_offset(k) + i)) bu_[k].push_back(i);
    for (Index i = 0; i < nc_; ++i)
      if (bounded(nlp_.state_offset(k) + nx_ + i)) bc_[k].push_back(i);
  }

  // QP stage k: state [dx_k; du_{k-1}] (with rate bounds), input [du_k; ds_k]; general rows:
  // rate rows, collocation-state bounds, soft-bound rows.
  OcpQpDims dims = OcpQpDims::uniform(N_, nxa_, nv_, true);
  for (int k = 0; k <= N_; ++k) {
    dims.nbx[k] = static_cast<Index>(bx_[k].size());
    dims.nbu[k] = static_cast<Index>(bu_[k].size());
    dims.ng[k] = k < N_ ? nr_ + static_cast<Index>(bc_[k].size()) + general_rows(k) : 0;
  }
  dims.validate();
  qp_ = OcpQp(dims);
  for (int k = 0; k <= N_; ++k) {
    for (std::size_t i = 0; i < bx_[k].size(); ++i) qp_.idxbx[k][i] = bx_[k][i];
    for (std::size_t i = 0; i < bu_[k].size(); ++i) qp_.idxbu[k][i] = bu_[k][i];
    if (k == N_) break;
    // The state carries u_k to stage k+1, and row i of the rate block is du_k[i] - du_{k-1}[i].
    if (nr_ > 0) qp_.B[k].bottomLeftCorner(nu_, nu_).setIdentity();
    for (int i = 0; i < nr_; ++i) {
      qp_.C[k](i, nx_ + i) = -1.0;
      qp_.D[k](i, i) = 1.0;
    }
  }
  sol_ = OcpQpSolution(dims);
  ipm_.setup(dims);

  grad_.setZero(nw_);
  g_.setZero(ng_);
  G_.setZero(ngen_, nz_);
  gconst_.setZero(ngen_);
  gm_.setZero(ngen_);

  lu_.assign(static_cast<std::size_t>(N_), DenseLu{});
  for (DenseLu& lu : lu_) lu.resize(nd_);
  lu_cc_.assign(static_cast<std::size_t>(N_), DenseLu{});
  for (DenseLu& lu : lu_cc_) lu.resize(nc_);
  elimination_.assign(static_cast<std::size_t>(N_), Elimination::General);
  block_passed_.assign(static_cast<std::size_t>(N_) + 1, 0);
  Matrix T = Matrix::Zero(ns_, nz_);
  T.topLeftCorner(nx_, nx_).setIdentity();
  T.bottomRightCorner(nv_, nv_).setIdentity();
  T_.assign(N_, T);
  t_.assign(N_, Vector::Zero(ns_));
  K_.setZero(nd_, nd_);
  E_.setZero(nd_, nz_ + 1);
  Zc_.setZero(nc_, nz_ + 1);
  Hz_.setZero(nz_, nz_);
  Hn_.setZero(nx_, nx_);
  gz_.setZero(nz_);
  gc_.setZero(nc_);
  zz_.setZero(nz_);
  V_z_.setZero(nz_, nz_);
  work_z_.setZero(nz_, nz_);
  V_n_.setZero(nx_, nx_);
  work_n_.setZero(nx_, nx_);
  p_.setZero(nw_);
  lambda_qp_.setZero(ng_);
  z_qp_.setZero(nw_);
  dy_.setZero(ns_);
  rc_.setZero(nd_);
  stat_.setZero(nw_);
  w_trial_.setZero(nw_);
  g_trial_.setZero(ng_);
  grad_trial_.setZero(nw_);
  filter_.reserve(static_cast<std::size_t>(options_.max_iterations) + 1);
  for (Vector* v : {&w_wd_, &z_wd_, &grad_wd_, &p_wd_, &z_qp_wd_, &p_save_, &z_qp_save_, &w_start_, &z_start_,
                    &w_first_, &z_first_})
    v->setZero(nw_);
  for (Vector* v : {&lambda_wd_, &g_wd_, &lambda_qp_wd_, &lambda_qp_save_, &g_soc_, &lambda_start_, &lambda_first_})
    v->setZero(ng_);
  if (options_.elastic_mode) {  // here, so that no solve allocates
    elastic_ = ElasticQp(options_.qp);
    elastic_.setup(qp_.dims);
  }
}
bool SqpSolver::point_finite(double f, const Vector& g) {
  return std::isfinite(f) && detail::all_finite(g.data(), g.size());
}

bool SqpSolver::derivatives_finite() const {
  return detail::all_finite(grad_.data(), grad_.size()) && nlp_.jacobian_blocks_finite();
}

bool SqpSolver::evaluate_point(const Vector& w, double& f) {
  const bool ok = nlp_.eval_objective(w, f) && nlp_.eval_constraints(w, g_trial_);
  return ok && point_finite(f, g_trial_);
}

bool SqpSolver::evaluate_point_with_derivatives(const Vector& w, const Vector& from, double& f) {
  const bool objective = nlp_.eval_objective(w, f);
  const bool gradient = nlp_.eval_gradient(w, grad_trial_);
  const bool blocks = nlp_.eval_blocks(w, {.jacobian = true, .constraints = g_trial_.data()});
  trial_derivatives_ = gradient && blocks;
  if (!trial_derivatives_) {
    // The derivative pass stopped short: its values may be incomplete and its blocks are neither
    // point's. from's blocks again, and the value pass alone.
    drop_trial_derivatives(from);
    return evaluate_point(w, f);
  }
  return objective && point_finite(f, g_trial_);
}

void SqpSolver::drop_trial_derivatives(const Vector& w) {
  trial_derivatives_ = false;
  (void)nlp_.eval_blocks(w, {.jacobian = true});  // they were evaluated there before
}

bool SqpSolver::evaluate_derivatives(const Vector& w) {
  const bool ok = nlp_.eval_gradient(w, grad_) && nlp_.eval_blocks(w, {.jacobian = true});
  return ok && derivatives_finite();
}

bool SqpSolver::linearize(const Vector& w, double& f, bool prepared, SqpResult& r) {
  // The values and the derivatives in one pass over the model (the dynamics' values come with
  // their Jacobians: the numbers of a separate value pass).
  const bool objective = nlp_.eval_objective(w, f);
  const bool gradient = nlp_.eval_gradient(w, grad_);
  const bool blocks = nlp_.eval_blocks(w, {.jacobian = true, .constraints = g_.data()});
  if (!objective || !point_finite(f, g_)) {
    r.status = SolveStatus::EvaluationFailed;
    r.message = prepared ? "the model is not finite at the prepared point" : "the model is not finite at the initial point";
    return false;
  }
  if (!gradient || !blocks || !derivatives_finite()) {
    r.status = SolveStatus::EvaluationFailed;
    r.message = prepared ? "the derivatives are not finite at the prepared point"
                         : "the derivatives are not finite at the initial point";
    return false;
  }
  return true;
}

bool SqpSolver::evaluate_hessian(const Vector& w, const Vector& lambda) {
  // Gauss-Newton (the option, or the exact Hessian's restart): the cost's Hessian alone (constant
  // for a quadratic cost, and cheap: no model derivatives), rewritten at every iteration since the
  // blocks are the problem's storage.
  const bool exact = options_.hessian == SqpHessian::Exact && !gauss_newton_fallback_;
  const BlockRequest request{.hessian = true, .obj_factor = 1.0, .lambda = exact ? lambda.data() : nullptr};
  return nlp_.eval_blocks(w, request) && nlp_.hessian_blocks_finite();
}

void SqpSolver::kkt_residuals(const Vector& w, const Vector& lambda, const Vector& z, SqpResult& r) {
  // grad f + J' lambda + z from the blocks: interval k's rows act on (y_k, x_{k+1}), a rate
  // row also on u_{k-1} (-1), the terminal rows on (y_{N-1}, x_N).
  stat_ = grad_ + z;
  const Index cols = ns_ + nx_;
  // s += J' l: the AVX2 kernel where the CPU has it (Eigen's run-time-size GEMV costs several
  // times the arithmetic on these blocks: 5 x 12 for the CSTR).
  const bool avx2 = detail::avx2::available();
  const auto add_transposed = [&](const auto& J, const double* l, auto&& s) {
    if (avx2) {
      detail::avx2::gemv_t(J.rows(), J.cols(), 1.0, J.data(), J.outerStride(), l, s.data());
    } else {
      s.noalias() += J.transpose() * Eigen::Map<const Vector>(l, J.rows());
    }
  };
  for (int k = 0; k < N_; ++k) {
    const Index row0 = nlp_.constraint_offset(k);
    auto s = stat_.segment(nlp_.state_offset(k), cols);
    add_transposed(nlp_.dynamics_jacobian(k), lambda.data() + row0, s);
    if (nb_ > nd_) add_transposed(nlp_.row_jacobian(k), lambda.data() + row0 + nd_, s);
    for (int i = 0; i < nr_ && k > 0; ++i) stat_[nlp_.control_offset(k - 1) + i] -= lambda[row0 + nd_ + i];
  }
  if (nterm_ > 0)
    add_transposed(nlp_.terminal_jacobian(), lambda.data() + nlp_.terminal_row_offset(),
                   stat_.segment(nlp_.state_offset(N_ - 1), cols));
  // x_0 is fixed: its rows of the stationarity define its (unused) bound multiplier.
  r.res_stationarity = nw_ > nx_ ? stat_.tail(nw_ - nx_).cwiseAbs().maxCoeff() : 0.0;
  double eq = 0.0, ineq = 0.0, comp = 0.0;
  const Vector& glb = nlp_.constraint_lower();
  const Vector& gub = nlp_.constraint_upper();
  for (int k = 0; k < N_; ++k) {
    const Index row0 = nlp_.constraint_offset(k);
    for (Index i = 0; i < nd_; ++i) eq = std::max(eq, std::abs(g_[row0 + i]));
    for (Index i = nd_; i < nb_; ++i) {
      const Index row = row0 + i;
      ineq = std::max(ineq, detail::outside(g_[row], glb[row], gub[row]));
      comp = std::max(comp, complementarity(lambda[row], g_[row], glb[row], gub[row]));
    }
  }
  for (Index row = nlp_.terminal_row_offset(); row < ng_; ++row) {
    ineq = std::max(ineq, detail::outside(g_[row], glb[row], gub[row]));
    comp = std::max(comp, complementarity(lambda[row], g_[row], glb[row], gub[row]));
  }
  const Vector& lb = nlp_.variable_lower();
  const Vector& ub = nlp_.variable_upper();
  for (Index j = 0; j < nw_; ++j) {
    ineq = std::max(ineq, detail::outside(w[j], lb[j], ub[j]));
    if (j >= nx_) comp = std::max(comp, complementarity(z[j], w[j], lb[j], ub[j]));
  }
  r.res_equality = eq;
  r.res_inequality = ineq;
  r.res_complementarity = comp;
}

double SqpSolver::violation_l1(const Vector& w, const Vector& g) const {
  const Vector& glb = nlp_.constraint_lower();
  const Vector& gub = nlp_.constraint_upper();
  const Vector& lb = nlp_.variable_lower();
  const Vector& ub = nlp_.variable_upper();
  double v = 0.0;
  for (int k = 0; k < N_; ++k) {
    const Index row0 = nlp_.constraint_offset(k);
    for (Index i = 0; i < nd_; ++i) v += std::abs(g[row0 + i]);
    for (Index i = nd_; i < nb_; ++i) v += detail::outside(g[row0 + i], glb[row0 + i], gub[row0 + i]);
  }
  for (Index row = nlp_.terminal_row_offset(); row < ng_; ++row) v += detail::outside(g[row], glb[row], gub[row]);
  for (Index j = 0; j < nw_; ++j) v += detail::outside(w[j], lb[j], ub[j]);
  return v;
}
void SqpSolver::set_qp_tolerances(const SqpResult* r) {
  const RiccatiIpmOptions& q = options_.qp;
  // A real-time iteration's one QP is solved to a fixed tolerance, not inexactly: its step is
  // the step (formulation.md; SqpOptions::real_time_qp_tolerance).
  const bool rti = r == nullptr || options_.real_time_iteration;
  const double factor = rti ? 0.0 : options_.qp_tolerance_factor;
  const double kkt =
      r != nullptr ? std::max({r->res_stationarity, r->res_equality, r->res_inequality, r->res_complementarity}) : 0.0;
  // A forcing term that falls with the square of the residual (Dembo, Eisenstat and Steihaug:
  // quadratic local convergence is kept), so the QPs that decide the converged point are exact.
  auto tol = [&](double floor) {
    if (rti) return std::max(floor, options_.real_time_qp_tolerance);
    return std::clamp(factor * kkt * kkt, floor, std::max(floor, options_.qp_tolerance_max));
  };
  ipm_.set_tolerances(tol(q.tol_stationarity), tol(q.tol_equality), tol(q.tol_inequality), tol(q.tol_complementarity));
}

SqpResult SqpSolver::solve(Vector& w, Vector& lambda, Vector& z) {
  if (w.size() != nw_) {
    SqpResult r;
    r.message = "w does not have num_variables() entries";
    return r;
  }
  if (lambda.size() != ng_) lambda.setZero(ng_);
  if (z.size() != nw_) z.setZero(nw_);
  const auto start = std::chrono::steady_clock::now();
  const bool restart = options_.hessian == SqpHessian::Exact && options_.gauss_newton_restart &&
                       !options_.real_time_iteration;
  if (restart) {
    w_start_ = w;
    lambda_start_ = lambda;
    z_start_ = z;
  }
  gauss_newton_fallback_ = false;
  SqpResult first = iterate(w, lambda, z, start);
  // A stall of the exact Hessian far from a solution (a linearization whose multipliers are far
  // off, eigenvalues clipped to near zero, steps the line search cuts to 1e-3 and below) is not
  // where the Gauss-Newton Hessian, which needs no multipliers, stalls: solve again with it from
  // the same guess. Only the failures a different step can change are retried.
  const bool retry = restart && (first.status == SolveStatus::MaxIterations ||
                                 first.status == SolveStatus::NumericalFailure ||
                                 first.status == SolveStatus::Infeasible);
  if (!retry) return first;
  const bool first_infeasible = first.status == SolveStatus::Infeasible;
  if (first_infeasible) {
    w_first_ = w;
    lambda_first_ = lambda;
    z_first_ = z;
  }
  w = w_start_;
  lambda = lambda_start_;
  z = z_start_;
  gauss_newton_fallback_ = true;
  SqpResult second = iterate(w, lambda, z, start);
  gauss_newton_fallback_ = false;
  // A point of local infeasibility is an answer (the least-violation plan,
  // ControllerOptions::apply_least_violation); a restart that ends short of a solution does not
  // replace it (measured: an unseen rotary pendulum whose step IPOPT reports infeasible, the
  // exact Hessian's infeasible in 6 iterations, the Gauss-Newton restart zig-zagging to its cap).
  SqpResult& kept = first_infeasible && second.status != SolveStatus::Solved ? first : second;
  const SqpResult& other = &kept == &first ? second : first;
  if (&kept == &first) {
    w = w_first_;
    lambda = lambda_first_;
    z = z_first_;
  }
  kept.iterations += other.iterations;
  kept.qp_iterations += other.qp_iterations;
  kept.elastic_qps += other.elastic_qps;
  kept.initial_violation = first.initial_violation;
  kept.initial_objective = first.initial_objective;
  kept.gauss_newton_restart = true;
  return kept;
}

SqpResult SqpSolver::iterate(Vector& w, Vector& lambda, Vector& z, std::chrono::steady_clock::time_point start) {
  SqpResult r;
  double f = 0.0;
  if (!linearize(w, f, /*prepared=*/false, r)) return r;
  double mu = 0.0;  // merit penalty, nondecreasing within a solve
  // The filter starts with the bound on theta only (Waechter and Biegler's theta_max).
  const double theta0 = violation_l1(w, g_);
  r.initial_violation = theta0;
  r.initial_objective = f;
  theta_max_ = options_.filter_theta_max * std::max(1.0, theta0);
  theta_min_ = options_.filter_theta_min * std::max(1.0, theta0);
  filter_.clear();
  last_shift_ = 0.0;
  trial_derivatives_ = false;
  last_step_full_ = true;
  last_elastic_rho_ = 0.0;
  // Watchdog: consecutive refused full steps (negative after a failed watchdog), full steps left.
  int refused = 0, watchdog_left = 0;
  const double qp_time_cap = options_.qp.max_time_s;
  int qp_iterations_before = 0;
  const char* step_kind = "";  // how the last step was taken, for print_level
  bool step_elastic = false;    // ... and whether its QP was the elastic one
  int stationary_violation = 0; // elastic QPs in a row that predict no lower violation
  bool newton_mode = false;     // the last step was Newton's (unregularized or shifted blocks), in full
  for (int it = 0;; ++it) {
    kkt_residuals(w, lambda, z, r);
    r.objective = f;
    r.violation = violation_l1(w, g_);
    r.iterations = it;
    if (options_.print_level > 0) {
      if (it == 0 && gauss_newton_fallback_) std::fprintf(stderr, "sqp  restart with the Gauss-Newton Hessian\n");
      if (it == 0) std::fprintf(stderr, "sqp  it  objective      theta      stationarity complement  | qp_it  alpha     elastic  step\n");
      std::fprintf(stderr, "sqp %3d  %-13.6e  %-9.3e  %-11.3e  %-10.3e | %5d  %-8.2e  %7d  %s%s\n", it, f,
                   r.violation, r.res_stationarity, r.res_complementarity, r.qp_iterations - qp_iterations_before,
                   r.last_step, r.elastic_qps, step_elastic ? "elastic, " : "", step_kind);
      qp_iterations_before = r.qp_iterations;
    }
    if (r.res_stationarity <= options_.tol_stationarity && r.res_equality <= options_.tol_equality &&
        r.res_inequality <= options_.tol_inequality && r.res_complementarity <= options_.tol_complementarity) {
      r.status = SolveStatus::Solved;
      r.message = "converged";
      return r;
    }
    if (it >= options_.max_iterations) {
      r.status = SolveStatus::MaxIterations;
      r.message = "iteration limit reached";
      return r;
    }

    if (std::isfinite(options_.max_time_s)) {
      const double left = options_.max_time_s -
                          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (left <= 0.0) {
        r.status = SolveStatus::TimeLimit;
        r.message = "the time budget ran out";
        return r;
      }
      ipm_.set_time_limit(std::min(left, qp_time_cap));
    }

    // The Hessian only now: the point that passes the test above needs none.
    if (!evaluate_hessian(w, lambda)) {
      r.status = SolveStatus::EvaluationFailed;
      r.message = "the Hessian is not finite at an iterate";
      return r;
    }
    // Near a solution (the last step full, theta small) the QP is first built with the stage
    // blocks as they are: where one is indefinite but the reduced Hessian is positive definite,
    // which the QP solver's unregularized Riccati factors show, its step is Newton's, and
    // regularizing the blocks would have slowed the convergence to linear.
    // Once taken in full, Newton's steps go on (newton_stays) wherever the violation goes: a
    // step that leaves the region and a clipped step that returns to it can cycle.
    const bool try_newton = options_.newton_near_solution > 0.0 && options_.hessian == SqpHessian::Exact &&
                            !gauss_newton_fallback_ && it > 0 && r.last_step == 1.0 &&
                            (r.violation <= options_.newton_near_solution * std::max(1.0, theta0) ||
                             (options_.newton_stays && newton_mode));
    regularize_blocks_ = !try_newton;
    set_qp_tolerances(&r);
    build_qp(w);
    regularize_blocks_ = true;
    // The QP's start: the controller's guess at the first iteration (its shifted multipliers),
    // later the previous QP's multipliers with a zero step (near convergence both are right).
    auto solve_step_qp = [&]() {
      bool warm = false;
      if (options_.qp_warm_start && it == 0 && (lambda.any() || z.any())) {
        qp_guess_from(lambda, z);
        warm = true;
      } else if (options_.qp_warm_start && it > 0) {
        for (int k = 0; k <= N_; ++k) {
          sol_.x[k].setZero();
          sol_.u[k].setZero();
        }
        warm = true;
      }
      return solve_qp(warm, r);
    };
    RiccatiIpmResult qr = solve_step_qp();
    // An infeasible QP, or one whose multipliers diverge (at the edge of feasibility), says
    // nothing about convexity: the shifted blocks would fail the same way, so the elastic QP
    // comes first, on the blocks as they are (Newton's step where its reduced Hessian is positive
    // definite), and the clipped blocks only if that fails.
    const bool inconsistent = qr.status == SolveStatus::Infeasible || qr.diverged;
    const bool unregularized = try_newton && blocks_indefinite_;
    bool newton_taken = try_newton && !blocks_indefinite_;  // every block positive definite: Newton's
    if (unregularized && options_.print_level > 0)
      std::fprintf(stderr, "sqp %3d  unregularized blocks: QP %s after %d iterations (%s), shift at the answer %.2g\n", it,
                   to_string(qr.status), qr.iterations, qr.message, qr.final_regularization);
    if (unregularized && !inconsistent && qr.status == SolveStatus::Solved && qr.final_regularization == 0.0)
      newton_taken = true;
    if (unregularized && !inconsistent && !(qr.status == SolveStatus::Solved && qr.final_regularization == 0.0)) {
      // Not convex on the dynamics' null space: the blocks shifted by the smallest delta found
      // that makes it so, else the clipped blocks.
      // Each of these QPs gets what is left of the time budget, not what the iteration started
      // with (a spent budget: a QP limit of 1 ns, which ends it at once with TimeLimit).
      auto limit_qp_time = [&]() {
        if (!std::isfinite(options_.max_time_s)) return true;
        const double left = options_.max_time_s -
                            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        ipm_.set_time_limit(std::max(1e-9, std::min(left, qp_time_cap)));
        return left > 0.0;
      };
      bool convex = false;
      double delta = last_shift_ > 0.0 ? last_shift_ / 3.0 : options_.hessian_shift_initial;
      for (int trial = 0; trial < options_.hessian_shift_trials && !convex; ++trial, delta *= 8.0) {
        if (!limit_qp_time()) break;
        block_shift_ = delta;
        build_qp(w);
        block_shift_ = 0.0;
        qr = solve_step_qp();
        convex = qr.status == SolveStatus::Solved && qr.final_regularization == 0.0;
        if (convex) last_shift_ = delta;
        if (options_.print_level > 0)
          std::fprintf(stderr, "sqp %3d  blocks shifted by %.2g: QP %s after %d iterations (%s), shift at the answer %.2g\n", it,
                       delta, to_string(qr.status), qr.iterations, qr.message, qr.final_regularization);
      }
      if (!convex) {
        build_qp(w);
        (void)limit_qp_time();
        qr = solve_step_qp();
      }
      newton_taken = convex;
    }
    bool elastic = elastic_fallback(qr, lambda, z, r);
    if (elastic) newton_taken = false;
    if (!elastic && qr.status != SolveStatus::Solved && unregularized && inconsistent) {
      build_qp(w);
      qr = solve_step_qp();
      elastic = elastic_fallback(qr, lambda, z, r);
    }
    // Local infeasibility (SqpOptions::infeasibility_reduction): the linearization, inconsistent,
    // predicts no lower violation at two iterations in a row.
    const bool no_reduction = elastic && r.violation > options_.tol_equality &&
                              r.violation - elastic_.violation_sum() <= options_.infeasibility_reduction * r.violation;
    stationary_violation = no_reduction ? stationary_violation + 1 : 0;
    if (stationary_violation >= 2) {
      r.status = SolveStatus::Infeasible;
      r.message = "locally infeasible: the violation is at a stationary point that the linearization cannot lower";
      return r;
    }
    // The watchdog's trial points are not tested: a QP that fails at one (a linearization far
    // off, a certificate made of rounding) sends the solve back to the saved point and its step.
    bool restored = false;
    if (qr.status != SolveStatus::Solved && watchdog_left > 0 && !options_.real_time_iteration &&
        qr.status != SolveStatus::TimeLimit) {
      watchdog_left = 0;
      refused = -10;
      restore_watchdog_point(w, lambda, z, f);
      restored = true;
    } else if (qr.status != SolveStatus::Solved) {
      // The QP's own outcome names the step's failure (an iteration cap, a time budget, ...).
      r.status = qr.status;
      r.message = detail::qp_failure_message(qr.status);
      r.qp_failed = true;
      if (options_.print_level > 0)
        std::fprintf(stderr, "sqp %3d  the QP failed after %d iterations: %s\n", it, qr.iterations, to_string(qr.status));
      return r;
    }
    if (!restored) expand_step();

    double alpha = 1.0, f_trial = 0.0;
    if (options_.real_time_iteration) {
      w_trial_ = w + p_;
      if (!evaluate_point(w_trial_, f_trial)) {
        r.status = SolveStatus::EvaluationFailed;
        r.message = "the model is not finite at the real-time iteration's step";
        return r;
      }
      w = w_trial_;
      lambda = lambda_qp_;
      z = z_qp_;
      r.iterations = 1;
      r.objective = f_trial;
      r.last_step = 1.0;
      r.status = SolveStatus::Solved;
      r.message = "one real-time iteration";
      return r;
    }
    step_elastic = elastic;
    if (options_.globalization != SqpGlobalization::FullStep) {
      if (!line_search_step(w, lambda, z, f, mu, refused, watchdog_left, alpha, f_trial, step_kind, r)) return r;
    } else {
      step_kind = "full";
      w_trial_ = w + p_;
      if (!evaluate_point(w_trial_, f_trial)) {
        r.status = SolveStatus::EvaluationFailed;
        r.message = "the model is not finite at the full step";
        return r;
      }
    }
    r.last_step = alpha;
    newton_mode = newton_taken && alpha == 1.0;
    w = w_trial_;  // a copy, not a swap: the caller's vector keeps its storage
    g_.swap(g_trial_);
    f = f_trial;
    lambda += alpha * (lambda_qp_ - lambda);
    z += alpha * (z_qp_ - z);
    last_step_full_ = alpha == 1.0;
    bool derivatives = false;
    if (trial_derivatives_) {  // the line search's full step brought them (w is that point)
      trial_derivatives_ = false;
      grad_.swap(grad_trial_);
      derivatives = derivatives_finite();
    } else {
      derivatives = evaluate_derivatives(w);
    }
    if (!derivatives) {
      r.status = SolveStatus::EvaluationFailed;
      r.message = "the derivatives are not finite at an iterate";
      return r;
    }
  }
}
void SqpSolver::shift_multipliers(const Vector& lambda_prev, const Vector& z_prev, Vector& lambda,
                                  Vector& z) const {
  lambda.resize(ng_);
  z.resize(nw_);
  if (lambda_prev.size() != ng_ || z_prev.size() != nw_) {
    lambda.setZero();
    z.setZero();
    return;
  }
  for (int k = 0; k + 1 < N_; ++k) {
    lambda.segment(nlp_.constraint_offset(k), nb_) = lambda_prev.segment(nlp_.constraint_offset(k + 1), nb_);
    z.segment(nlp_.state_offset(k), ns_) = z_prev.segment(nlp_.state_offset(k + 1), ns_);
  }
  lambda.segment(nlp_.constraint_offset(N_ - 1), nb_) = lambda_prev.segment(nlp_.constraint_offset(N_ - 1), nb_);
  lambda.tail(nterm_) = lambda_prev.tail(nterm_);  // the terminal rows keep theirs
  z.segment(nlp_.state_offset(N_ - 1), ns_ + nx_) = z_prev.segment(nlp_.state_offset(N_ - 1), ns_ + nx_);
}

}  // namespace nmpc
