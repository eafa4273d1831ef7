#include "nmpc/closed_loop/sqp_controller.hpp"

#include "detail/controller_base.hpp"

namespace nmpc {

namespace {

// A transcription solved by our SQP. The primal-dual solution of the last solved step is kept
// (w_prev_, lambda_prev_, z_prev_) as the shift warm start and the prediction.
class SqpController final : public detail::ControllerBase {
 public:
  SqpController(std::unique_ptr<Transcription> transcription, const ControllerOptions& options)
      : nlp_(std::move(transcription)), options_(options), sqp_(*nlp_, options.sqp) {
    // Every buffer at its final size, so that no step allocates.
    w_.setZero(nlp_->num_variables());
    w_prev_.setZero(nlp_->num_variables());
    z_.setZero(nlp_->num_variables());
    z_prev_.setZero(nlp_->num_variables());
    lambda_.setZero(nlp_->num_constraints());
    lambda_prev_.setZero(nlp_->num_constraints());
    x_predicted_.setZero(nlp_->nx());
    initialize();
  }

  const char* method_name() const override { return nlp_->method_name(); }
  const char* solver_name() const override { return "sqp"; }

 private:
  const OcpProblem& problem() const override { return nlp_->problem(); }

  void solve(ConstVectorRef x, ConstVectorRef u_prev, ControlStep& out) override {
    nlp_->set_initial_state(x, u_prev);
    solve_or_retry_from_rollout(options_, out, [this](InitialGuess guess, ControlStep& o) { solve_from(guess, o); });
  }

  void solve_from(InitialGuess guess, ControlStep& out) {
    const bool shifted = guess == InitialGuess::Shift && have_solution();
    nlp_->initial_guess(guess, have_solution() ? &w_prev_ : nullptr, w_);
    if (shifted) {
      sqp_.shift_multipliers(lambda_prev_, z_prev_, lambda_, z_);
    } else {
      lambda_.setZero();
      z_.setZero();
    }
    // A real-time iteration tracks the last solution; without one, converge first.
    sqp_.set_real_time_iteration(options_.sqp.real_time_iteration && shifted);
    result_ = sqp_.solve(w_, lambda_, z_);
    out.status = result_.status;
    out.iterations = result_.iterations;
  }

  // Real-time iteration's preparation: the last solution shifted, x_0 at the state it predicts
  // (its x_1), linearized and the QP built; the measured state only enters at the feedback.
  bool prepare_next(ConstVectorRef u_prev) override {
    if (!options_.sqp.real_time_iteration || options_.initial_guess != InitialGuess::Shift) return false;
    x_predicted_ = nlp_->state(w_prev_, 1);
    nlp_->set_initial_state(x_predicted_, u_prev);
    nlp_->initial_guess(InitialGuess::Shift, &w_prev_, w_);
    sqp_.shift_multipliers(lambda_prev_, z_prev_, lambda_, z_);
    return sqp_.prepare_feedback(w_, lambda_, z_).status == SolveStatus::Solved;
  }

  void solve_prepared(ConstVectorRef x, ConstVectorRef u_prev, ControlStep& out) override {
    nlp_->set_initial_state(x, u_prev);
    result_ = sqp_.feedback(w_, lambda_, z_);
    out.status = result_.status;
    out.iterations = result_.iterations;
  }

  bool usable(const ControlStep&) const override { return result_.status == SolveStatus::Solved && w_.allFinite(); }

  // A solve stopped by its time budget returns its last accepted iterate. From the shift guess,
  // that guess is the fallback plan (the previous solution moved on by one sample); an iterate
  // that dominates it (no larger violation, no larger cost) is the better plan and is applied,
  // clipped to the input and rate bounds. The step's status still says time_limit.
  // A solve that ends Infeasible through its elastic QPs (a stationary point of the violation, or
  // no step from it that the line search accepts) returns the plan that violates the constraints
  // least from its guess (ControllerOptions::apply_least_violation); the status still says
  // infeasible. Not a QP found infeasible without elastic mode: its point is the guess.
  bool improved(const ControlStep&) const override {
    const SqpResult& r = result_;
    if (!(r.iterations > 0 && w_.allFinite())) return false;
    if (r.status == SolveStatus::Infeasible) return options_.apply_least_violation && r.elastic_qps > 0;
    return r.status == SolveStatus::TimeLimit && have_solution() && options_.initial_guess == InitialGuess::Shift &&
           r.violation <= r.initial_violation && r.objective <= r.initial_objective;
  }

  Eigen::VectorBlock<const Vector> planned_control(int k) const override { return nlp_->control(w_, k); }

  void accept() override {
    w_prev_ = w_;
    lambda_prev_ = lambda_;
    z_prev_ = z_;
  }

  // A QP's iteration cap is not the SQP's: the word says which option to raise.
  const char* failure_word(const ControlStep& out) const override {
    if (result_.qp_failed && result_.status == SolveStatus::MaxIterations) return "qp_max_iterations";
    return ControllerBase::failure_word(out);
  }

  void predicted_trajectory(Matrix& X, Matrix& U) const override { nlp_->trajectory(w_prev_, X, U); }
  // The SQP reads the cost's gradient and Hessian from the transcription at every iterate.
  void apply_reference(const Matrix& Xs, const Matrix& Us) override { nlp_->set_reference(Xs, Us); }

  std::unique_ptr<Transcription> nlp_;
  ControllerOptions options_;
  SqpSolver sqp_;
  SqpResult result_;
  Vector w_, w_prev_, lambda_, lambda_prev_, z_, z_prev_, x_predicted_;
};

}  // namespace

std::unique_ptr<MpcController> make_sqp_controller(std::unique_ptr<Transcription> transcription,
                                                   const ControllerOptions& options) {
  if (!transcription) throw SetupError("make_sqp_controller: no transcription");
  return std::make_unique<SqpController>(std::move(transcription), options);
}

}  // namespace nmpc
