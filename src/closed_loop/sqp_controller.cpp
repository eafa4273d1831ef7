#include "nmpc/closed_loop/sqp_controller.hpp"

#include "detail/plan_memory.hpp"

#include <chrono>

namespace nmpc {

namespace {

// A transcription solved by our SQP. The primal-dual solution of the last solved step is kept
// (w_prev_, lambda_prev_, z_prev_) as the shift warm start and the prediction.
class SqpController final : public MpcController {
 public:
  SqpController(std::unique_ptr<Transcription> transcription, const ControllerOptions& options)
      : nlp_(std::move(transcription)), options_(options), sqp_(*nlp_, options.sqp) {
    plan_.resize(nlp_->horizon(), nlp_->nu());
    // Every buffer at its final size, so that no step allocates.
    w_.setZero(nlp_->num_variables());
    w_prev_.setZero(nlp_->num_variables());
    z_.setZero(nlp_->num_variables());
    z_prev_.setZero(nlp_->num_variables());
    lambda_.setZero(nlp_->num_constraints());
    lambda_prev_.setZero(nlp_->num_constraints());
    u0_.setZero(nlp_->nu());
  }

  ControlStep step(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) override {
    const auto start = std::chrono::steady_clock::now();
    ControlStep out;
    nlp_->set_initial_state(x, u_prev);
    nlp_->initial_guess(options_.initial_guess, have_solution_ ? &w_prev_ : nullptr, w_);
    if (options_.initial_guess == InitialGuess::Shift && have_solution_) {
      sqp_.shift_multipliers(lambda_prev_, z_prev_, lambda_, z_);
    } else {
      lambda_.setZero();
      z_.setZero();
    }
    // A real-time iteration tracks the last solution; without one, converge first.
    sqp_.set_real_time_iteration(options_.sqp.real_time_iteration && have_solution_);
    const SqpResult r = sqp_.solve(w_, lambda_, z_);
    out.status = r.status;
    out.iterations = r.iterations;
    const bool usable = r.status == SolveStatus::Solved && w_.allFinite();
    // A solve stopped by its time budget returns its last accepted iterate. From the shift guess,
    // that guess is the fallback plan (the previous solution moved on by one sample); an iterate
    // that dominates it (no larger violation, no larger cost) is the better plan and is applied,
    // clipped to the input and rate bounds. The step's status still says time_limit.
    const bool improved = !usable && r.status == SolveStatus::TimeLimit && r.iterations > 0 && have_solution_ &&
                          options_.initial_guess == InitialGuess::Shift && w_.allFinite() &&
                          r.violation <= r.initial_violation && r.objective <= r.initial_objective;
    if (usable || improved) {
      const OcpProblem& p = nlp_->problem();
      if (usable) {
        u = nlp_->control(w_, 0).cwiseMax(p.u_min).cwiseMin(p.u_max);
      } else {
        u0_ = nlp_->control(w_, 0);
        fallback_input(p, u0_, u_prev, u);
      }
      w_prev_ = w_;
      lambda_prev_ = lambda_;
      z_prev_ = z_;
      have_solution_ = true;
      for (int k = 0; k < nlp_->horizon(); ++k) plan_.remember_row(k, nlp_->control(w_prev_, k));
      plan_.mark_valid();
      out.status_word = usable ? "ok" : "time_limit";
    } else {
      plan_.fallback(nlp_->problem(), u_prev, u);
      have_solution_ = false;  // an unconverged iterate is not a warm start
      out.fallback = true;
      // A QP's iteration cap is not the SQP's: the word says which option to raise.
      out.status_word = r.qp_failed && r.status == SolveStatus::MaxIterations
                            ? "qp_max_iterations"
                            : to_string(r.status == SolveStatus::Solved ? SolveStatus::EvaluationFailed : r.status);
    }
    out.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return out;
  }

  const char* method_name() const override { return nlp_->method_name(); }
  const char* solver_name() const override { return "sqp"; }

  void prediction(Matrix& X, Matrix& U) const override {
    if (!have_solution_) {
      X.resize(0, 0);
      U.resize(0, 0);
      return;
    }
    nlp_->trajectory(w_prev_, X, U);
  }

 private:
  std::unique_ptr<Transcription> nlp_;
  ControllerOptions options_;
  SqpSolver sqp_;
  Vector w_, w_prev_, lambda_, lambda_prev_, z_, z_prev_, u0_;
  detail::PlanMemory plan_;
  bool have_solution_ = false;
};

}  // namespace

std::unique_ptr<MpcController> make_sqp_controller(std::unique_ptr<Transcription> transcription,
                                                   const ControllerOptions& options) {
  if (!transcription) throw SetupError("make_sqp_controller: no transcription");
  return std::make_unique<SqpController>(std::move(transcription), options);
}

}  // namespace nmpc
