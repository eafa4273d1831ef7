// MpcController: one method and one solver, turned into a feedback law u = kappa(x).
//
// step(x, u_prev, u) does everything a control loop does per sample: fixes the initial state,
// builds the initial guess (warm start), solves, and writes the input to apply. It never throws
// and never writes a non-finite or out-of-bounds input: when the solver fails, the controller falls
// back to its previous plan shifted by one step (or, where there is none, to the input reference us_0),
// clipped to the input and rate bounds, and the returned ControlStep says so.
//
//     ControllerOptions opt;  opt.method = Method::MultipleShooting;  opt.solver = SolverKind::Ipopt;
//     auto mpc = make_controller(problem, opt);
//     ControlStep s = mpc->step(x, u_prev, u);   // s.status, s.iterations, s.time_s
//     mpc->set_reference(Xs, Us);                  // a moving reference: stage k's xs_k, us_k
//
// Common mistakes: u_prev is the input applied during the previous sample (the reference us at the
// first step): the rate bounds of u_0 are measured from it.
#pragma once

#include "nmpc/nlp/ipopt_solver.hpp"
#include "nmpc/nlp/sqp_solver.hpp"
#include "nmpc/ocp/ocp_problem.hpp"
#include "nmpc/ocp/scaling.hpp"
#include "nmpc/qp/riccati_ipm.hpp"
#include "nmpc/transcribe/direct_collocation.hpp"
#include "nmpc/transcribe/multiple_shooting.hpp"
#include "nmpc/transcribe/successive_linearization.hpp"

#include <memory>
#include <string>

namespace nmpc {

enum class Method { MultipleShooting, Collocation, SuccessiveLinearization };
/// Accepts the names and aliases of SPEC.md (multiple-shooting/ms, collocation/dc,
/// successive-linearization/sl); throws SetupError otherwise.
Method parse_method(const std::string& word);
const char* to_string(Method method);

enum class SolverKind { Ipopt, Sqp, Qp };
SolverKind parse_solver(const std::string& word);
const char* to_string(SolverKind solver);
/// The solver a method uses when none is chosen: qp for successive linearization, else ipopt.
SolverKind default_solver(Method method);

struct ControllerOptions {
  Method method = Method::MultipleShooting;
  SolverKind solver = SolverKind::Ipopt;
  InitialGuess initial_guess = InitialGuess::Shift;
  /// Multiple shooting and collocation: a solve that fails from a guess that is not a previous
  /// solution (the first step, the step after a failure, every step of `zeros` or `reference`) is
  /// run once more from InitialGuess::Rollout, whose dynamics hold; the step's time and
  /// iterations count both solves. Not for a solve stopped by its time limit, nor when the guess
  /// is the rollout already. Can double a failing step's time: scenarios with a time_budget
  /// turn it off unless they set it.
  bool retry_from_rollout = true;
  /// Multiple shooting and collocation (IPOPT and our SQP): a step whose solve ends at a point of
  /// local infeasibility (our SQP: Infeasible through its elastic QPs; IPOPT:
  /// Infeasible_Problem_Detected) applies that plan's first input (clipped to the input and rate
  /// bounds) and keeps the plan as the next warm start; the step's status stays "infeasible".
  /// Where no plan satisfies the constraints (the plant already past what they allow) the plan
  /// that violates them least is the best input there is. false: such a step falls back (the
  /// previous plan's next input, or the reference input), as every failed step does. Measured
  /// (session 13; docs/methods.md): the short-track cart-pole with multiple shooting and our SQP,
  /// 20 failed steps, closed-loop cost 7470.6, never upright -> 9, 2187.5, upright (IPOPT there:
  /// 8 -> 26 failed steps). Successive linearization: our QP's elastic plan (qp_elastic_fallback)
  /// and, with IPOPT, its point of local infeasibility of the linearized QP (since session 20:
  /// tests/data/hard_closed_loops/maglev_low_start.toml, 300 -> 2 failed steps).
  bool apply_least_violation = true;
  MultipleShootingOptions multiple_shooting;
  DirectCollocationOptions collocation;
  SuccessiveLinearizationOptions successive_linearization;
  IpoptOptions ipopt;
  RiccatiIpmOptions qp;            ///< our structured QP solver (solver `qp`)
  /// Which of our QP solvers `qp` is: the Riccati recursion, full condensing or Auto (the
  /// default since the condensed active set: successive linearization VdP 12.0 -> 6.2 us, CSTR
  /// 62 -> 43 us per step, 2026-12-21; qp_solver.hpp).
  QpSolverKind qp_solver = QpSolverKind::Auto;
  bool qp_warm_start = true;       ///< start the QP solver from the previous step's solution (primal and dual)
  /// Successive linearization with solver `qp`: shift that solution one stage forward
  /// (RiccatiIpm::shift) before the warm start, so that stage k starts from the previous plan's
  /// stage k+1. On by default since session 12: fewer QP iterations on 11 of 13 plants measured
  /// (as many on VdP and the CSTR setpoint change; the cart-pole 1218 -> 802 per closed loop, the
  /// quadrotor 234 -> 151; docs/qp_kernels.md).
  bool qp_warm_start_shift = true;
  /// Successive linearization with solver `qp`: a QP our solver ends without an answer
  /// (infeasible, iterates diverging, or capped) is solved again in its elastic form
  /// (qp/elastic_qp.hpp: the state bounds and general rows relaxed by L1-penalized slacks, solved
  /// cold). The penalty starts at max(qp_elastic_penalty, 10 x the last solved QP's largest
  /// multiplier) and is raised 10x while a row is violated by more than qp_relaxed_feasibility
  /// and the raise at least halved the slacks' sum, up to qp_elastic_penalty_max.
  /// If no row is violated by more than qp_relaxed_feasibility (in the rows' units) the QP counts
  /// as solved: a plant at a state bound can make the next linearization infeasible at the
  /// rounding level (measured, session 14: an unseen rotary pendulum whose arm reached its bound,
  /// QPs infeasible by 2.5e-8 where the interior point's multipliers diverge; IPOPT solves the
  /// same QPs, its answer 2.9e-8 off the dynamics, within its constr_viol_tol of 1e-4). Beyond it
  /// the step is infeasible, and with apply_least_violation the elastic plan's first input is
  /// applied. false: such a step falls back.
  bool qp_elastic_fallback = true;
  double qp_elastic_penalty = 1e4;
  double qp_elastic_penalty_max = 1e10;
  double qp_relaxed_feasibility = 1e-6;
  SqpOptions sqp;                  ///< our SQP solver (solver `sqp`, multiple shooting and collocation)
  /// The variables the solvers see (ocp/scaling.hpp): none (the problem's units, the default),
  /// automatic or given scales. The controller scales the state in and the input out.
  ScalingOptions scaling;
};

struct ControlStep {
  SolveStatus status = SolveStatus::Failed;
  std::string status_word;  ///< "ok", or what failed (trajectory.csv's status column)
  bool fallback = false;    ///< the input is the fallback, not the solver's
  bool retried = false;     ///< the solve ran again from the rollout guess (ControllerOptions::retry_from_rollout)
  int iterations = 0;
  double time_s = 0.0;      ///< wall time of the whole step
};

class MpcController {
 public:
  virtual ~MpcController() = default;
  /// Writes into u the input to apply at measured state x; u_prev is the input applied before.
  virtual ControlStep step(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) = 0;
  /// Real-time iteration in two phases (acados' rti_phase; solver sqp with real_time_iteration):
  /// call prepare(u_prev) right after applying u_prev, while the plant moves: it shifts the last
  /// solution, linearizes there (x_0 at the state it predicts) and builds the QP. Then, when x is
  /// measured, feedback(x, u_prev, u) only embeds x, solves that QP and writes u, with step()'s
  /// fallback and status (time_s: the feedback phase alone). prepare() returns whether it
  /// prepared a QP: false for the other controllers, before the first solution and after a
  /// failure; feedback() is then a whole step(). A set_reference() between the phases reaches
  /// the next preparation only.
  virtual bool prepare(ConstVectorRef u_prev) {
    (void)u_prev;
    return false;
  }
  virtual ControlStep feedback(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) { return step(x, u_prev, u); }
  virtual const char* method_name() const = 0;
  virtual const char* solver_name() const = 0;
  /// The last solve's open-loop prediction: X is (N+1) x nx, U is N x nu (empty before a solve).
  virtual void prediction(Matrix& X, Matrix& U) const = 0;
  /// The reference of the next steps, per stage: Xs.row(k) is stage k's state reference (k =
  /// 0..N, x_N's last), Us.row(k) its input reference (k < N); with preview, the reference of
  /// t + k Ts at closed-loop time t (OcpProblem::reference_preview). It stays until set again
  /// (the default: the problem's reference at k Ts, i.e. xs, us when it does not move); the
  /// fallback without a plan uses Us.row(0). Throws SetupError for a wrong size or a non-finite
  /// entry; allocates nothing otherwise.
  virtual void set_reference(const Matrix& Xs, const Matrix& Us) = 0;
};

/// The controller for options.method x options.solver. Throws SetupError for a combination that
/// does not exist (e.g. successive linearization with sqp).
std::unique_ptr<MpcController> make_controller(const OcpProblem& problem, const ControllerOptions& options);

/// The fallback input: `plan_next` (the previous plan's next input, may be empty) or us, clipped to
/// the input bounds and to the rate bounds around u_prev.
void fallback_input(const OcpProblem& problem, const Vector& plan_next, ConstVectorRef u_prev, VectorRef u);
/// The same with the input reference `us` (nu) in place of problem.us.
void fallback_input(const OcpProblem& problem, ConstVectorRef us, const Vector& plan_next, ConstVectorRef u_prev,
                    VectorRef u);

}  // namespace nmpc
