#include "nmpc/closed_loop/mpc_controller.hpp"

#include "nmpc/closed_loop/sqp_controller.hpp"
#include "nmpc/qp/elastic_qp.hpp"
#include "nmpc/qp/ocp_qp_nlp.hpp"

#include "detail/controller_base.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc {

Method parse_method(const std::string& word) {
  if (word == "multiple-shooting" || word == "ms") return Method::MultipleShooting;
  if (word == "collocation" || word == "dc") return Method::Collocation;
  if (word == "successive-linearization" || word == "sl") return Method::SuccessiveLinearization;
  throw SetupError("unknown method '" + word +
                   "' (methods: multiple-shooting (ms), collocation (dc), successive-linearization (sl))");
}

const char* to_string(Method method) {
  switch (method) {
    case Method::MultipleShooting: return "multiple-shooting";
    case Method::Collocation: return "collocation";
    case Method::SuccessiveLinearization: return "successive-linearization";
  }
  return "multiple-shooting";
}

SolverKind parse_solver(const std::string& word) {
  if (word == "ipopt") return SolverKind::Ipopt;
  if (word == "sqp") return SolverKind::Sqp;
  if (word == "qp") return SolverKind::Qp;
  throw SetupError("unknown solver '" + word + "' (solvers: ipopt, sqp, qp)");
}

SolverKind default_solver(Method method) {
  return method == Method::SuccessiveLinearization ? SolverKind::Qp : SolverKind::Ipopt;
}

const char* to_string(SolverKind solver) {
  switch (solver) {
    case SolverKind::Ipopt: return "ipopt";
    case SolverKind::Sqp: return "sqp";
    case SolverKind::Qp: return "qp";
  }
  return "ipopt";
}

void fallback_input(const OcpProblem& problem, const Vector& plan_next, ConstVectorRef u_prev, VectorRef u) {
  fallback_input(problem, problem.us, plan_next, u_prev, u);
}

void fallback_input(const OcpProblem& problem, ConstVectorRef us, const Vector& plan_next, ConstVectorRef u_prev,
                    VectorRef u) {
  const bool usable = plan_next.size() == u.size() && plan_next.allFinite();
  for (Index i = 0; i < u.size(); ++i) {
    double v = usable ? plan_next[i] : us[i];
    double lo = problem.u_min[i], hi = problem.u_max[i];
    if (std::isfinite(u_prev[i])) {
      // Honour the rate bounds where they are compatible with the input bounds.
      const double rlo = std::max(lo, u_prev[i] + problem.du_min[i]);
      const double rhi = std::min(hi, u_prev[i] + problem.du_max[i]);
      if (rlo <= rhi) {
        lo = rlo;
        hi = rhi;
      }
    }
    v = std::clamp(v, lo, hi);
    if (!std::isfinite(v)) v = std::isfinite(lo) ? lo : (std::isfinite(hi) ? hi : 0.0);
    u[i] = v;
  }
}

namespace {

// A transcription (multiple shooting or collocation) solved by IPOPT.
class NlpIpoptController final : public detail::ControllerBase {
 public:
  NlpIpoptController(std::unique_ptr<Transcription> transcription, const ControllerOptions& options)
      : nlp_(std::move(transcription)), options_(options), ipopt_(options.ipopt) {
    initialize();
  }

  const char* method_name() const override { return nlp_->method_name(); }
  const char* solver_name() const override { return "ipopt"; }

 private:
  const OcpProblem& problem() const override { return nlp_->problem(); }

  void solve(ConstVectorRef x, ConstVectorRef u_prev, ControlStep& out) override {
    nlp_->set_initial_state(x, u_prev);
    solve_or_retry_from_rollout(options_, out, [this](InitialGuess guess, ControlStep& o) { solve_from(guess, o); });
  }

  void solve_from(InitialGuess guess, ControlStep& out) {
    nlp_->initial_guess(guess, have_solution() ? &result_.w : nullptr, w0_);
    ipopt_.solve(*nlp_, w0_, result_);
    out.status = result_.status;
    out.iterations = result_.iterations;
    // IPOPT's point of local infeasibility (a stationary point of the violation; not a failed
    // restoration, which IPOPT reports as infeasible too): ControllerOptions::apply_least_violation.
    least_violation_ = options_.apply_least_violation && result_.status == SolveStatus::Infeasible &&
                       result_.local_infeasibility && result_.iterations > 0 &&
                       result_.w.size() == nlp_->num_variables() && result_.w.allFinite();
  }

  bool usable(const ControlStep&) const override {
    return result_.status == SolveStatus::Solved && result_.w.size() == nlp_->num_variables() &&
           result_.w.allFinite();
  }
  bool improved(const ControlStep&) const override { return least_violation_; }

  Eigen::VectorBlock<const Vector> planned_control(int k) const override { return nlp_->control(result_.w, k); }

  void predicted_trajectory(Matrix& X, Matrix& U) const override { nlp_->trajectory(result_.w, X, U); }
  void apply_reference(const Matrix& Xs, const Matrix& Us) override { nlp_->set_reference(Xs, Us); }

  std::unique_ptr<Transcription> nlp_;
  ControllerOptions options_;
  IpoptSolver ipopt_;
  NlpResult result_;
  Vector w0_;
  bool least_violation_ = false;  // the last solve ended at a point of local infeasibility
};

// The L1 weight of the problem's slacks (soft state bounds, soft path and terminal rows), 0
// without them: their QP's warm start needs a higher multiplier floor (with_soft_row_warm_start).
double slack_l1_weight(const OcpProblem& p) {
  const bool soft_states = p.soft_state_bounds && !p.bounded_states().empty();
  return soft_states || p.path.soft_count() > 0 || p.terminal.soft_count() > 0 ? p.soft_l1 : 0.0;
}

// Successive linearization: one QP per step, solved by our Riccati interior point (`qp`) or by
// IPOPT (`ipopt`, the authors' isQP=False variant).
class SuccessiveLinearizationController final : public detail::ControllerBase {
 public:
  SuccessiveLinearizationController(const OcpProblem& problem, const ControllerOptions& options)
      : sl_(problem, options.successive_linearization),
        options_(options),
        qp_(sl_.dims()),
        solution_(sl_.dims()),
        ipm_(options.qp_solver, with_soft_row_warm_start(options.qp, slack_l1_weight(problem))) {
    ipm_.setup(sl_.dims());
    if (options_.solver == SolverKind::Qp && options_.qp_elastic_fallback) {
      if (!(options_.qp_elastic_penalty > 0.0) || !(options_.qp_elastic_penalty <= options_.qp_elastic_penalty_max) ||
          !std::isfinite(options_.qp_elastic_penalty_max))
        throw SetupError("qp_elastic_penalty must be > 0 and at most qp_elastic_penalty_max (finite)");
      if (!(options_.qp_relaxed_feasibility >= 0.0) || !std::isfinite(options_.qp_relaxed_feasibility))
        throw SetupError("qp_relaxed_feasibility must be finite and >= 0");
      elastic_ = ElasticQp(options_.qp);
      elastic_.setup(sl_.dims());
    }
    if (options_.solver == SolverKind::Ipopt) {
      sl_.prepare(sl_.problem().xs, sl_.problem().us, qp_);  // the structure only (a model with sqrt(x) has no derivative at 0)
      nlp_ = std::make_unique<OcpQpNlp>(qp_);
      ipopt_ = std::make_unique<IpoptSolver>(options_.ipopt);
      sl_.reject();
    }
    initialize();
  }

  const char* method_name() const override { return "successive-linearization"; }
  const char* solver_name() const override { return to_string(options_.solver); }

 private:
  const OcpProblem& problem() const override { return sl_.problem(); }

  void solve(ConstVectorRef x, ConstVectorRef u_prev, ControlStep& out) override {
    if (!sl_.prepare(x, u_prev, qp_)) {
      out.status = SolveStatus::EvaluationFailed;
    } else if (options_.solver == SolverKind::Qp) {
      const bool warm = options_.qp_warm_start && have_solution();
      if (warm && options_.qp_warm_start_shift) RiccatiIpm::shift(qp_.dims, solution_);
      const RiccatiIpmResult r = warm ? ipm_.solve_warm(qp_, solution_) : ipm_.solve(qp_, solution_);
      out.status = r.status;
      out.iterations = r.iterations;
      least_violation_ = false;
      if (r.status == SolveStatus::Solved) {
        multiplier_max_ = r.max_multiplier;
      } else if (elastic_.is_setup() && (r.status == SolveStatus::Infeasible || r.status == SolveStatus::NumericalFailure ||
                                         r.status == SolveStatus::MaxIterations)) {
        solve_elastic(out);
      }
    } else {
      nlp_->update(qp_);
      w0_ = nlp_->pack(solution_);
      ipopt_->solve(*nlp_, w0_, nlp_result_);
      out.status = nlp_result_.status;
      out.iterations = nlp_result_.iterations;
      const bool answer = nlp_result_.w.size() == nlp_->num_variables() && nlp_result_.w.allFinite() &&
                          nlp_result_.lambda.allFinite();
      // IPOPT's point of local infeasibility of the linearized QP (its restoration's stationary
      // point of the violation), as the elastic QP's least-violation plan of solver qp:
      // ControllerOptions::apply_least_violation.
      least_violation_ = options_.apply_least_violation && nlp_result_.status == SolveStatus::Infeasible &&
                         nlp_result_.local_infeasibility && nlp_result_.iterations > 0 && answer;
      if ((nlp_result_.status == SolveStatus::Solved && answer) || least_violation_)
        nlp_->solution_from_nlp(nlp_result_.w, nlp_result_.lambda, solution_);
    }
  }

  // ControllerOptions::qp_elastic_fallback: the elastic form of a QP our solver did not solve.
  void solve_elastic(ControlStep& out) {
    // The penalty must exceed the QP's multipliers for the elastic QP to keep a feasible QP's
    // answer (exact penalty); a linearization at the edge of feasibility can have multipliers of
    // 1e6 where the last step's were 1e3 (measured: the rotary pendulum at its arm bound, whose
    // elastic QP at 1e5 traded a 0.06 violation for cost). So it is raised 10x while the largest
    // violation is above qp_relaxed_feasibility and the last raise at least halved the slacks'
    // sum, up to qp_elastic_penalty_max.
    double rho = std::max(options_.qp_elastic_penalty, 10.0 * multiplier_max_);
    double last_sum = kInf, multipliers = 0.0;
    bool solved = false;
    for (;; rho *= 10.0) {
      const RiccatiIpmResult er = elastic_.solve(qp_, rho, ipm_.options(), solution_);
      out.iterations += er.iterations;
      if (er.status != SolveStatus::Solved) break;  // keeps the last solved elastic answer, if any
      solved = true;
      multipliers = er.max_multiplier;
      const double sum = elastic_.violation_sum();
      if (elastic_.max_violation() <= options_.qp_relaxed_feasibility || !(sum <= 0.5 * last_sum) ||
          10.0 * rho > options_.qp_elastic_penalty_max)
        break;
      last_sum = sum;
    }
    if (!solved) return;  // the plain QP's status names the failure
    if (elastic_.max_violation() <= options_.qp_relaxed_feasibility) {
      out.status = SolveStatus::Solved;
      multiplier_max_ = multipliers;
    } else {
      out.status = SolveStatus::Infeasible;
      least_violation_ = options_.apply_least_violation;
    }
  }

  bool usable(const ControlStep& out) const override {
    return out.status == SolveStatus::Solved && sl_.control(solution_, 0).allFinite();
  }
  bool improved(const ControlStep&) const override { return least_violation_ && sl_.control(solution_, 0).allFinite(); }

  Eigen::VectorBlock<const Vector> planned_control(int k) const override { return sl_.control(solution_, k); }
  void accept() override { sl_.accept(solution_); }
  void apply_reference(const Matrix& Xs, const Matrix& Us) override { sl_.set_reference(Xs, Us); }
  void reject() override { sl_.reject(); }

  void predicted_trajectory(Matrix& X, Matrix& U) const override {
    const OcpProblem& p = sl_.problem();
    X.resize(p.N + 1, p.nx());
    U.resize(p.N, p.nu());
    for (int k = 0; k <= p.N; ++k) X.row(k) = sl_.state(solution_, k).transpose();
    for (int k = 0; k < p.N; ++k) U.row(k) = sl_.control(solution_, k).transpose();
  }

  SuccessiveLinearization sl_;
  ControllerOptions options_;
  OcpQp qp_;
  OcpQpSolution solution_;
  OcpQpSolver ipm_;
  std::unique_ptr<OcpQpNlp> nlp_;
  std::unique_ptr<IpoptSolver> ipopt_;
  NlpResult nlp_result_;
  Vector w0_;
  ElasticQp elastic_;            // set up when qp_elastic_fallback
  double multiplier_max_ = 0.0;  // the last solved QP's largest multiplier (the elastic penalty's floor)
  bool least_violation_ = false; // this step's answer is the elastic QP's least-violation plan
};

}  // namespace

namespace {

// A controller of the scaled problem (x~ = x / sx, u~ = u / su) seen from outside in the
// problem's units: the state and the reference scaled in, the input and the prediction out.
class ScaledController final : public MpcController {
 public:
  ScaledController(std::unique_ptr<MpcController> inner, const OcpProblem& problem, Vector sx, Vector su)
      : inner_(std::move(inner)), sx_(std::move(sx)), su_(std::move(su)) {
    x_.setZero(sx_.size());
    u_prev_.setZero(su_.size());
    u_.setZero(su_.size());
    Xs_.setZero(problem.N + 1, sx_.size());
    Us_.setZero(problem.N, su_.size());
  }

  ControlStep step(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) override {
    return scaled(&MpcController::step, x, u_prev, u);
  }
  bool prepare(ConstVectorRef u_prev) override {
    u_prev_ = u_prev.cwiseQuotient(su_);
    return inner_->prepare(u_prev_);
  }
  ControlStep feedback(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) override {
    return scaled(&MpcController::feedback, x, u_prev, u);
  }
  const char* method_name() const override { return inner_->method_name(); }
  const char* solver_name() const override { return inner_->solver_name(); }
  void prediction(Matrix& X, Matrix& U) const override {
    inner_->prediction(X, U);
    if (X.rows() > 0) X = X * sx_.asDiagonal();
    if (U.rows() > 0) U = U * su_.asDiagonal();
  }
  void set_reference(const Matrix& Xs, const Matrix& Us) override {
    if (Xs.rows() != Xs_.rows() || Xs.cols() != Xs_.cols() || Us.rows() != Us_.rows() || Us.cols() != Us_.cols()) {
      inner_->set_reference(Xs, Us);  // the inner controller names the sizes it expects
      return;
    }
    Xs_.noalias() = Xs * sx_.cwiseInverse().asDiagonal();
    Us_.noalias() = Us * su_.cwiseInverse().asDiagonal();
    inner_->set_reference(Xs_, Us_);
  }

 private:
  using StepFunction = ControlStep (MpcController::*)(ConstVectorRef, ConstVectorRef, VectorRef);
  // The state and previous input scaled in, the inner controller's step, the input scaled out.
  ControlStep scaled(StepFunction inner_step, ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) {
    x_ = x.cwiseQuotient(sx_);
    u_prev_ = u_prev.cwiseQuotient(su_);
    const ControlStep out = (inner_.get()->*inner_step)(x_, u_prev_, u_);
    u = u_.cwiseProduct(su_);
    return out;
  }

  std::unique_ptr<MpcController> inner_;
  Vector sx_, su_, x_, u_prev_, u_;
  Matrix Xs_, Us_;
};

}  // namespace

std::unique_ptr<MpcController> make_controller(const OcpProblem& problem, const ControllerOptions& options) {
  if (options.scaling.mode != ScalingMode::None) {
    OcpProblem p = problem;
    p.fill_defaults();
    p.validate();
    Vector sx, su;
    scaling_factors(p, options.scaling, sx, su);
    ControllerOptions inner = options;
    inner.scaling.mode = ScalingMode::None;  // the inner controller sees the scaled problem as it is
    return std::make_unique<ScaledController>(make_controller(scale_problem(p, sx, su), inner), p, sx, su);
  }
  if (options.method == Method::SuccessiveLinearization) {
    if (options.solver == SolverKind::Sqp)
      throw SetupError("solver sqp is not available for method successive-linearization (use qp or ipopt)");
    return std::make_unique<SuccessiveLinearizationController>(problem, options);
  }
  if (options.solver != SolverKind::Ipopt && options.solver != SolverKind::Sqp)
    throw SetupError(std::string("solver ") + to_string(options.solver) + " is not available for method " +
                     to_string(options.method) + " (use ipopt or sqp)");
  std::unique_ptr<Transcription> nlp;
  if (options.method == Method::MultipleShooting)
    nlp = std::make_unique<MultipleShooting>(problem, options.multiple_shooting);
  else
    nlp = std::make_unique<DirectCollocation>(problem, options.collocation);
  if (options.solver == SolverKind::Sqp) {
    // One QP step per sample only tracks the solution when it starts from the last one.
    if (options.sqp.real_time_iteration && options.initial_guess != InitialGuess::Shift)
      throw SetupError(std::string("sqp.real_time_iteration needs initial_guess = \"shift\", not \"") +
                       to_string(options.initial_guess) + "\"");
    return make_sqp_controller(std::move(nlp), options);
  }
  return std::make_unique<NlpIpoptController>(std::move(nlp), options);
}

}  // namespace nmpc
