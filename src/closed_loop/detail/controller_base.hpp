// ControllerBase: the step of every MpcController, written once (private to src/closed_loop).
//
// One step is always the same skeleton: solve (fix x_0 and u_prev, build the guess, run the
// solver), judge the answer, then either apply it (u_0 clipped to the input bounds, the plan and
// the warm start remembered, status "ok") or fall back (the previous plan's next input, or the
// reference us, clipped to the input and rate bounds; the warm start forgotten; a status word
// naming the failure), all inside one wall-time measurement. A controller supplies the hooks:
//
//     solve()            set the initial state, the guess, run the solver; fill status, iterations
//                        (a failed solve may run once more from the rollout guess:
//                        solve_or_retry_from_rollout)
//     prepare_next() / solve_prepared()  the real-time iteration's two phases (SQP only)
//     usable()           the answer is a solution to apply
//     improved()         not usable, yet better than the fallback (the SQP's time-budget iterate):
//                        applied clipped to the input AND rate bounds, remembered, status word kept
//     planned_control(k) u_k of the current answer
//     accept() / reject() remember the answer as the next warm start / forget it
//     failure_word()     the status word of a failed step (default: the status's word)
//     predicted_trajectory(X, U) the remembered solution's open-loop prediction
//     apply_reference(Xs, Us) the per-stage reference (set_reference checked the sizes) to the method
//
// Common mistakes: call initialize() at the end of the derived constructor (it sizes the plan, so that
// no step allocates); planned_control must read the answer of this step's
// solve, before and after accept().
#pragma once

#include "nmpc/closed_loop/mpc_controller.hpp"

#include "plan_memory.hpp"

#include <chrono>

namespace nmpc::detail {

class ControllerBase : public MpcController {
 public:
  ControlStep step(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) final {
    prepared_ = false;
    return run(x, u_prev, u, false);
  }

  bool prepare(ConstVectorRef u_prev) final {
    prepared_ = have_solution_ && prepare_next(u_prev);
    return prepared_;
  }

  ControlStep feedback(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) final {
    const bool prepared = prepared_;
    prepared_ = false;
    return run(x, u_prev, u, prepared);
  }

  void prediction(Matrix& X, Matrix& U) const final {
    if (!have_solution_) {
      X.resize(0, 0);
      U.resize(0, 0);
      return;
    }
    predicted_trajectory(X, U);
  }

  void set_reference(const Matrix& Xs, const Matrix& Us) final {
    const OcpProblem& p = problem();
    if (Xs.rows() != p.N + 1 || Xs.cols() != p.nx() || Us.rows() != p.N || Us.cols() != p.nu())
      throw SetupError("set_reference: expected Xs " + std::to_string(p.N + 1) + "x" + std::to_string(p.nx()) +
                       " and Us " + std::to_string(p.N) + "x" + std::to_string(p.nu()) + ", got " +
                       std::to_string(Xs.rows()) + "x" + std::to_string(Xs.cols()) + " and " +
                       std::to_string(Us.rows()) + "x" + std::to_string(Us.cols()));
    if (!Xs.allFinite() || !Us.allFinite()) throw SetupError("set_reference: entries must be finite");
    us0_ = Us.row(0).transpose();
    apply_reference(Xs, Us);
  }

 protected:
  /// Sizes the plan. Call once, at the end of the derived constructor.
  void initialize() {
    const OcpProblem& p = problem();
    plan_.resize(p.N, p.nu());
    u0_.setZero(p.nu());
    Matrix Xs, Us;
    p.reference_preview(0.0, Xs, Us);
    us0_ = Us.row(0).transpose();
  }
  bool have_solution() const { return have_solution_; }
  /// A solve of multiple shooting or collocation: solve_from(options.initial_guess, out), and
  /// when that failed from a guess that was no previous solution, solve_from(Rollout, out) once
  /// more (ControllerOptions::retry_from_rollout); out's iterations count both.
  template <class SolveFrom>
  void solve_or_retry_from_rollout(const ControllerOptions& options, ControlStep& out, SolveFrom&& solve_from) {
    solve_from(options.initial_guess, out);
    const bool from_solution = options.initial_guess == InitialGuess::Shift && have_solution_;
    if (!options.retry_from_rollout || from_solution || options.initial_guess == InitialGuess::Rollout ||
        out.status == SolveStatus::TimeLimit || usable(out))
      return;
    const int first_iterations = out.iterations;
    out.retried = true;
    solve_from(InitialGuess::Rollout, out);
    out.iterations += first_iterations;
  }

  virtual const OcpProblem& problem() const = 0;
  virtual void solve(ConstVectorRef x, ConstVectorRef u_prev, ControlStep& out) = 0;
  /// Real-time iteration's preparation (only called with a solution): true when it built the
  /// next QP, which solve_prepared() then finishes for the measured x. Default: no split.
  virtual bool prepare_next(ConstVectorRef) { return false; }
  virtual void solve_prepared(ConstVectorRef x, ConstVectorRef u_prev, ControlStep& out) { solve(x, u_prev, out); }
  virtual bool usable(const ControlStep& out) const = 0;
  virtual bool improved(const ControlStep&) const { return false; }
  virtual Eigen::VectorBlock<const Vector> planned_control(int k) const = 0;
  virtual void accept() {}
  virtual void reject() {}
  virtual const char* failure_word(const ControlStep& out) const {
    return to_string(out.status == SolveStatus::Solved ? SolveStatus::EvaluationFailed : out.status);
  }
  virtual void predicted_trajectory(Matrix& X, Matrix& U) const = 0;
  /// Passes a checked per-stage reference to the method (its cost, guess and linearization).
  virtual void apply_reference(const Matrix& Xs, const Matrix& Us) = 0;

 private:
  // The step's skeleton; `prepared`: the solver's QP was built by prepare() (real-time iteration).
  ControlStep run(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u, bool prepared) {
    const auto start = std::chrono::steady_clock::now();
    ControlStep out;
    if (prepared) {
      solve_prepared(x, u_prev, out);
    } else {
      solve(x, u_prev, out);
    }
    const bool ok = usable(out);
    const bool better = !ok && improved(out);
    if (ok || better) {
      const OcpProblem& p = problem();
      if (ok) {
        // Guard against a solution a hair outside the bounds (an interior point's tolerance).
        u = planned_control(0).cwiseMax(p.u_min).cwiseMin(p.u_max);
      } else {
        u0_ = planned_control(0);
        fallback_input(p, us0_, u0_, u_prev, u);
      }
      accept();
      for (int k = 0; k < p.N; ++k) plan_.remember_row(k, planned_control(k));
      plan_.mark_valid();
      have_solution_ = true;
      out.status_word = ok ? "ok" : to_string(out.status);
    } else {
      plan_.fallback(problem(), us0_, u_prev, u);
      reject();
      have_solution_ = false;  // an unusable answer is not a warm start
      out.fallback = true;
      out.status_word = failure_word(out);
    }
    out.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return out;
  }

  PlanMemory plan_;
  Vector u0_, us0_;  ///< u_0 of an improved iterate; the input reference of stage 0 (the fallback's)
  bool have_solution_ = false;
  bool prepared_ = false;  ///< prepare() built the next QP: feedback() solves it
};

}  // namespace nmpc::detail
