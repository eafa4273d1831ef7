#include "nmpc/nlp/sqp_solver.hpp"

#include "detail/sqp_internal.hpp"

#include <cmath>
#include <limits>

// The SQP's globalization (docs/formulation.md, "Globalization"): the filter line search with
// its watchdog and second-order correction, the l1-merit search, and the outcome of a failed one.

namespace nmpc {

void SqpSolver::line_search_failed(bool after_elastic, double alpha, SqpResult& r) const {
  r.last_step = alpha;
  if (after_elastic) {
    // A linearization of this solve was inconsistent, and the steps since lower the violation no
    // further: a stationary point of the violation that is not feasible (IPOPT's local
    // infeasibility).
    r.status = SolveStatus::Infeasible;
    r.message = "locally infeasible: the linearization is inconsistent and no step lowers the violation";
    return;
  }
  r.status = SolveStatus::NumericalFailure;
  r.message = "line search failed";
}

void SqpSolver::save_watchdog_point(const Vector& w, const Vector& lambda, const Vector& z, double f, double mu) {
  merit_wd_ = merit_now_;
  slope_wd_ = slope_now_;
  noise_wd_ = noise_now_;
  mu_wd_ = mu;
  w_wd_ = w;
  lambda_wd_ = lambda;
  z_wd_ = z;
  f_wd_ = f;
  g_wd_ = g_;
  grad_wd_ = grad_;
  p_wd_ = p_;
  lambda_qp_wd_ = lambda_qp_;
  z_qp_wd_ = z_qp_;
}

void SqpSolver::restore_watchdog_point(Vector& w, Vector& lambda, Vector& z, double& f) {
  // The Jacobian blocks are not the saved point's: the next full step is evaluated alone, so
  // that a refusal does not rewrite them (SqpOptions::trial_derivatives).
  last_step_full_ = false;
  w = w_wd_;
  lambda = lambda_wd_;
  z = z_wd_;
  f = f_wd_;
  g_ = g_wd_;
  grad_ = grad_wd_;
  p_ = p_wd_;
  lambda_qp_ = lambda_qp_wd_;
  z_qp_ = z_qp_wd_;
}

bool SqpSolver::watchdog_full_step(const Vector& w, double& f_trial) {
  w_trial_ = w + p_;
  if (!evaluate_point(w_trial_, f_trial)) return false;
  // A point beyond the filter's bound on theta ends the watchdog (the model blown up, say).
  return options_.globalization != SqpGlobalization::FilterLineSearch ||
         violation_l1(w_trial_, g_trial_) <= theta_max_;
}

bool SqpSolver::watchdog_accepts(double f_trial) {
  const double theta_trial = violation_l1(w_trial_, g_trial_);
  if (options_.globalization == SqpGlobalization::MeritLineSearch)
    return f_trial + mu_wd_ * theta_trial <= merit_wd_ + options_.armijo * slope_wd_ + noise_wd_;
  const double theta_wd = violation_l1(w_wd_, g_wd_);
  bool f_type = false;
  if (!filter_accepts(theta_trial, f_trial, theta_wd, f_wd_, grad_wd_.dot(p_wd_), 1.0, rounding_noise_f(f_wd_),
                      rounding_noise_theta(w_wd_), f_type))
    return false;
  if (!f_type && filter_.size() < filter_.capacity())
    filter_.push_back({(1.0 - options_.filter_gamma_theta) * theta_wd, f_wd_ - options_.filter_gamma_f * theta_wd});
  return true;
}

bool SqpSolver::line_search_step(Vector& w, Vector& lambda, Vector& z, double& f, double& mu, int& refused,
                                 int& watchdog_left, double& alpha, double& f_trial, const char*& step_kind,
                                 SqpResult& r) {
  // The watchdog (Chamberlain et al.): after watchdog_trigger refused full steps in a row, up to
  // watchdog_iterations full steps on trial; the first that the globalization accepts against the
  // saved point ends it, else the solve goes back to the saved point and backtracks along its step.
  const bool filter = options_.globalization == SqpGlobalization::FilterLineSearch;
  alpha = 1.0;
  if (watchdog_left > 0) {
    const bool finite = watchdog_full_step(w, f_trial);
    if (finite && watchdog_accepts(f_trial)) {
      watchdog_left = 0;
      refused = 0;
      step_kind = "watchdog accepted";
      return true;
    }
    if (finite && --watchdog_left > 0) {
      step_kind = "watchdog trial";
      return true;
    }
    watchdog_left = 0;
    refused = -10;  // a failed watchdog waits longer before the next
    restore_watchdog_point(w, lambda, z, f);
  }
  auto search = [&](bool full_step_only) {
    return filter ? filter_search(w, f, full_step_only, alpha, f_trial, r)
                  : merit_search(w, f, mu, full_step_only, alpha, f_trial);
  };
  const bool watch = options_.watchdog_trigger > 0 && refused + 1 >= options_.watchdog_trigger;
  Search s = search(watch);
  step_kind = filter ? "filter" : "merit";
  if (s == Search::FullStepRefused) {
    // Start the watchdog: save the point and its step, take the full step on trial.
    save_watchdog_point(w, lambda, z, f, mu);
    watchdog_left = options_.watchdog_iterations;
    step_kind = "watchdog start";
    alpha = 1.0;
    if (!watchdog_full_step(w, f_trial)) {
      watchdog_left = 0;
      refused = -10;
      s = search(false);
    }
  } else if (s == Search::Accepted) {
    refused = alpha < 1.0 ? refused + 1 : 0;
  }
  if (s != Search::Failed) return true;
  // No acceptable point along p: IPOPT would restore feasibility here. After the filter, the l1
  // merit with a penalty above the multipliers weighs the violation up; its step restarts the filter.
  if (filter && merit_search(w, f, mu, false, alpha, f_trial) == Search::Accepted) {
    step_kind = "filter failed: merit";
    filter_.clear();
    return true;
  }
  line_search_failed(r.elastic_qps > 0, alpha, r);
  return false;
}

double SqpSolver::rounding_noise_f(double f) const {
  return 10.0 * std::numeric_limits<double>::epsilon() * (1.0 + std::abs(f));
}

double SqpSolver::rounding_noise_theta(const Vector& w) const {
  // Each |g_i| is a difference of terms of the size of w.
  return 10.0 * std::numeric_limits<double>::epsilon() * static_cast<double>(ng_ + nw_) * std::max(1.0, detail::inf_norm(w));
}

SqpSolver::Search SqpSolver::merit_search(const Vector& w, double f, double& mu, bool full_step_only, double& alpha,
                                          double& f_trial) {
  const double largest = std::max(detail::inf_norm(lambda_qp_), detail::inf_norm(z_qp_));
  mu = std::max(mu, (1.0 + options_.penalty_margin) * largest);
  const double violation = violation_l1(w, g_);
  const double gp = grad_.dot(p_);
  // The step satisfies the linearized constraints, so the merit's directional derivative is
  // grad f' p - mu violation. With a positive grad f' p the penalty is raised until that is at
  // most -grad f' p (mu >= 2 grad f' p / violation); a step that is not a descent direction at a
  // feasible point (grad f' p >= 0, violation 0) is tested for a decrease all the same.
  if (gp > 0.0 && violation > 0.0) mu = std::max(mu, 2.0 * gp / violation);
  const double merit = f + mu * violation;
  const double slope = std::min(gp - mu * violation, 0.0);
  // Merit differences below rounding level are noise, not an increase (near the solution,
  // rejecting them stalls a converging iteration).
  const double noise = rounding_noise_f(f) + mu * rounding_noise_theta(w);
  merit_now_ = merit;
  slope_now_ = slope;
  noise_now_ = noise;
  alpha = 1.0;
  for (;;) {
    w_trial_ = w + alpha * p_;
    if (evaluate_point(w_trial_, f_trial)) {
      const double merit_trial = f_trial + mu * violation_l1(w_trial_, g_trial_);
      if (merit_trial <= merit + options_.armijo * alpha * slope + noise) return Search::Accepted;
    }
    if (full_step_only) return Search::FullStepRefused;
    alpha *= options_.backtracking;
    if (alpha < options_.min_step) return Search::Failed;
  }
}

bool SqpSolver::filter_accepts(double theta_trial, double f_trial, double theta, double f, double gp, double alpha,
                               double noise_f, double noise_theta, bool& f_type) const {
  f_type = false;
  if (!(theta_trial <= theta_max_)) return false;
  for (const FilterEntry& e : filter_)
    if (theta_trial >= e.theta && f_trial >= e.f + noise_f) return false;
  const bool switching = gp < 0.0 && alpha * std::pow(-gp, options_.filter_s_f) >
                                         options_.filter_delta * std::pow(theta, options_.filter_s_theta);
  if (theta <= theta_min_ && switching) {
    // Nearly feasible and f's decrease dominates: Armijo on f.
    f_type = true;
    return f_trial <= f + options_.armijo * alpha * gp + noise_f;
  }
  return theta_trial <= (1.0 - options_.filter_gamma_theta) * theta + noise_theta ||
         f_trial <= f - options_.filter_gamma_f * theta + noise_f;
}

SqpSolver::Search SqpSolver::filter_search(const Vector& w, double f, bool full_step_only, double& alpha,
                                           double& f_trial, SqpResult& r) {
  const double theta = violation_l1(w, g_);
  const double gp = grad_.dot(p_);
  const double noise_f = rounding_noise_f(f), noise_theta = rounding_noise_theta(w);
  alpha = 1.0;
  for (;;) {
    w_trial_ = w + alpha * p_;
    bool f_type = false;
    // SqpOptions::trial_derivatives: the full step's derivatives with its values, where the last
    // step was full (near a solution nearly every full step is accepted).
    const bool with_derivatives = alpha == 1.0 && options_.trial_derivatives && last_step_full_;
    const bool finite = with_derivatives ? evaluate_point_with_derivatives(w_trial_, w, f_trial)
                                         : evaluate_point(w_trial_, f_trial);
    const double theta_trial = finite ? violation_l1(w_trial_, g_trial_) : kInf;
    if (finite && filter_accepts(theta_trial, f_trial, theta, f, gp, alpha, noise_f, noise_theta, f_type)) {
      // A theta-type point: the current point (with margins) joins the filter.
      if (!f_type && filter_.size() < filter_.capacity())
        filter_.push_back({(1.0 - options_.filter_gamma_theta) * theta, f - options_.filter_gamma_f * theta});
      return Search::Accepted;
    }
    // Refused: the corrections and the shorter steps build on w's Jacobian blocks.
    if (trial_derivatives_) drop_trial_derivatives(w);
    if (alpha == 1.0 && finite && theta_trial >= theta && options_.max_soc > 0 &&
        second_order_correction(w, f, theta, gp, theta_trial, f_trial, r)) {
      alpha = 1.0;
      return Search::Accepted;
    }
    if (full_step_only) return Search::FullStepRefused;
    alpha *= options_.backtracking;
    if (alpha < options_.min_step) return Search::Failed;
  }
}

bool SqpSolver::second_order_correction(const Vector& w, double f, double theta, double gp, double theta_trial,
                                        double& f_trial, SqpResult& r) {
  // Waechter and Biegler's step on the QP: the dynamics rows' constants become
  // c_soc = c_soc_prev + c(w + p_soc_prev) (c_soc_0 = c(w)), the rest of the QP stays; the
  // corrected full step w + p_soc is tested as the full step was.
  p_save_ = p_;
  lambda_qp_save_ = lambda_qp_;
  z_qp_save_ = z_qp_;
  g_soc_ = g_;
  const double noise_f = rounding_noise_f(f), noise_theta = rounding_noise_theta(w);
  double theta_prev = theta_trial;
  bool accepted = false;
  for (int i = 0; i < options_.max_soc; ++i) {
    for (int k = 0; k < N_; ++k) g_soc_.segment(nlp_.constraint_offset(k), nd_) += g_trial_.segment(nlp_.constraint_offset(k), nd_);
    g_.swap(g_soc_);
    build_qp(w);
    g_.swap(g_soc_);
    const RiccatiIpmResult qr = ipm_.solve_warm(qp_, sol_);
    r.qp_iterations += qr.iterations;
    if (qr.status != SolveStatus::Solved) break;
    expand_step();
    w_trial_ = w + p_;
    if (!evaluate_point(w_trial_, f_trial)) break;
    const double theta_soc = violation_l1(w_trial_, g_trial_);
    bool f_type = false;
    if (filter_accepts(theta_soc, f_trial, theta, f, gp, 1.0, noise_f, noise_theta, f_type)) {
      if (!f_type && filter_.size() < filter_.capacity())
        filter_.push_back({(1.0 - options_.filter_gamma_theta) * theta, f - options_.filter_gamma_f * theta});
      accepted = true;
      break;
    }
    if (theta_soc > options_.soc_decrease * theta_prev) break;  // the corrections stopped helping
    theta_prev = theta_soc;
  }
  if (!accepted) {
    p_ = p_save_;
    lambda_qp_ = lambda_qp_save_;
    z_qp_ = z_qp_save_;
  }
  return accepted;
}

}  // namespace nmpc
