#include "nmpc/nlp/sqp_solver.hpp"

#include "detail/sqp_internal.hpp"

#include <algorithm>
#include <cmath>

// Real-time iteration in two phases (docs/formulation.md, "Real-time iteration"): the
// preparation linearizes at the shifted plan and builds the QP while the plant moves; the
// feedback embeds the measured state, solves that QP and takes its full step.

namespace nmpc {

SqpResult SqpSolver::prepare_feedback(const Vector& w, const Vector& lambda, const Vector& z) {
  SqpResult r;
  prepared_ = false;
  if (w.size() != nw_ || lambda.size() != ng_ || z.size() != nw_) {
    r.message = "w, lambda or z does not have the problem's size";
    return r;
  }
  double f = 0.0;
  if (!linearize(w, f, /*prepared=*/true, r)) return r;
  if (!evaluate_hessian(w, lambda)) {
    r.status = SolveStatus::EvaluationFailed;
    r.message = "the Hessian is not finite at the prepared point";
    return r;
  }
  // The one QP to a fixed tolerance, not inexactly: its step is the step
  // (SqpOptions::real_time_qp_tolerance).
  set_qp_tolerances(nullptr);
  build_qp(w);
  prepared_warm_ = options_.qp_warm_start && (lambda.any() || z.any());
  if (prepared_warm_) qp_guess_from(lambda, z);
  // The stage active set's factor, or full condensing: neither depends on the state measured next.
  ipm_.prepare(qp_, prepared_warm_ ? &sol_ : nullptr);
  prepared_ = true;
  r.status = SolveStatus::Solved;
  r.message = "prepared";
  r.objective = r.initial_objective = f;
  r.violation = r.initial_violation = violation_l1(w, g_);
  return r;
}

SqpResult SqpSolver::feedback(Vector& w, Vector& lambda, Vector& z) {
  SqpResult r;
  if (!prepared_) {
    r.message = "feedback without a prepared QP (prepare_feedback first)";
    return r;
  }
  prepared_ = false;
  if (w.size() != nw_ || lambda.size() != ng_ || z.size() != nw_) {
    r.message = "w, lambda or z does not have the problem's size";
    return r;
  }
  // x_0 is fixed at lb = ub = the measured state: the QP's dx_0 moves the prepared point onto it.
  qp_.x0.head(nx_) = nlp_.variable_lower().head(nx_) - w.head(nx_);
  if (std::isfinite(options_.max_time_s)) ipm_.set_time_limit(std::min(options_.max_time_s, options_.qp.max_time_s));
  // The guess was loaded by the preparation, the QP's matrices condensed there.
  RiccatiIpmResult qr = solve_qp(prepared_warm_, r, /*prepared=*/true);
  elastic_fallback(qr, lambda, z, r);
  if (qr.status != SolveStatus::Solved) {
    r.status = qr.status;
    r.message = detail::qp_failure_message(qr.status);
    r.qp_failed = true;
    return r;
  }
  expand_step();
  w += p_;
  lambda = lambda_qp_;
  z = z_qp_;
  r.iterations = 1;
  r.last_step = 1.0;
  if (!w.allFinite()) {
    r.status = SolveStatus::EvaluationFailed;
    r.message = "the real-time iteration's step is not finite";
    return r;
  }
  r.status = SolveStatus::Solved;
  r.message = "one real-time iteration (feedback)";
  return r;
}

}  // namespace nmpc
