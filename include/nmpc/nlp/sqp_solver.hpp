// SqpSolver: the project's own sequential quadratic programming solver for stage-structured NLPs
// (nlp/stage_problem.hpp: multiple shooting, direct collocation; docs/formulation.md, "SQP"), with
// the OCP-structured QP solved by RiccatiIpm at every iteration.
//
// Each iteration linearizes the problem at the current primal-dual point (w, lambda, z): it has
// the problem write its stage blocks (dense per-interval Jacobians and Hessians, every row with
// its kind) and builds one OcpQp in the step variables (dx_k, du_k) from them directly. Multiple shooting's QP
// dynamics are the linearization of Phi(x_k, u_k); collocation's interval states are eliminated
// interval by interval (lifted collocation: the collocation-state step is an affine function of
// (dx_k, du_k)), so the iterates are exactly those of SQP on the full collocation NLP. The step is
// expanded back to every NLP variable, the multipliers of the eliminated equations are recovered,
// and a filter line search with a watchdog (or the l1-merit Armijo search, or a full step) updates the point.
//
//     MultipleShooting ms(problem, {});
//     SqpSolver sqp(ms, {});                    // allocates every workspace, once
//     ms.set_initial_state(x0, u_prev);
//     ms.initial_guess(InitialGuess::Zeros, nullptr, w);
//     Vector lambda, z;                         // empty: cold start (zero multipliers)
//     SqpResult r = sqp.solve(w, lambda, z);    // w, lambda, z: the primal-dual answer
//     ... next MPC step: initial_guess(Shift, ...), sqp.shift_multipliers(...), solve again ...
//
// Multipliers follow IPOPT's convention (L = f + lambda' g + z' w): lambda per constraint row,
// z per variable (z = z_upper - z_lower: positive on an active upper bound). The fixed x_0 has no
// multiplier of its own (its row of the stationarity is excluded, as for a fixed variable).
//
// Common mistakes:
//  - The solver keeps a reference to the transcription: construct it after the transcription and
//    call set_initial_state() on that same object before every solve.
//  - The derivatives live in the problem's stage blocks: a solve must not share its problem with
//    another evaluation running at the same time (another solver on the same object, another thread).
//  - Convergence is judged on the NLP's KKT residuals (absolute max-norms), not on the step size;
//    the QP subproblems therefore run at tighter tolerances (SqpOptions::qp) than the NLP's.
//  - A guess far from feasible is fine for the line search, not for the full-step option.
#pragma once

#include "nmpc/qp/elastic_qp.hpp"
#include "nmpc/qp/ocp_qp.hpp"
#include "nmpc/core/dense_lu.hpp"
#include "nmpc/qp/qp_solver.hpp"
#include "nmpc/qp/riccati_ipm.hpp"
#include "nmpc/nlp/stage_problem.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <chrono>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace nmpc {

/// Hessian of the QP subproblem.
enum class SqpHessian {
  Exact,        ///< Lagrangian Hessian of the transcription, each stage block made positive definite
  GaussNewton,  ///< the cost Hessian only (constant for a quadratic cost)
};
/// "exact" / "gauss-newton"; throws SetupError for another word.
SqpHessian parse_sqp_hessian(const std::string& word);
const char* to_string(SqpHessian hessian);

/// How a QP step is taken.
enum class SqpGlobalization {
  FilterLineSearch, ///< backtracking on the filter of Waechter and Biegler (IPOPT's): (violation, f) pairs
  MeritLineSearch,  ///< Armijo backtracking on the l1 merit function f + mu ||violation||_1
  FullStep,         ///< alpha = 1 always (fast near a solution, no safeguard far from one)
};
/// "filter-line-search" / "merit-line-search" / "full-step"; throws SetupError for another word.
SqpGlobalization parse_sqp_globalization(const std::string& word);
const char* to_string(SqpGlobalization globalization);

/// The QP solver options the SQP uses by default: RiccatiIpm's, with every tolerance at 1e-10.
/// The QP's residuals become the NLP's residuals at the next iterate, so they must sit below the
/// NLP's tolerances (1e-8). (The warm start's push of 1e-6, RiccatiIpmOptions, was 1e-2 until
/// session 9: the SQP's QPs then took 38% more interior-point iterations on the cart-pole closed
/// loop, 16% on the VdP, 18% on the CSTR, 23% on the chain of masses.)
RiccatiIpmOptions default_sqp_qp_options();

struct SqpOptions {
  // Convergence: the NLP's KKT residuals at (w, lambda, z), absolute max-norms.
  double tol_stationarity = 1e-8;     ///< |grad f + J' lambda + z| (x_0's rows excluded)
  double tol_equality = 1e-8;         ///< |dynamics defects|
  double tol_inequality = 1e-8;       ///< violation of the variable bounds and rate rows
  double tol_complementarity = 1e-8;  ///< |multiplier| x distance to its bound
  /// SQP iterations (QP subproblems) before MaxIterations: IPOPT's budget here (IpoptOptions,
  /// 100). At 50 (until session 14) an unseen rocket's first collocation step failed where IPOPT
  /// took 72 iterations: from its first guess ours converges in 102 (linear at first, then
  /// Newton's), and at 100 the retry from the rollout guess converges in 68. No other closed
  /// loop of the 29 scenarios measured changed.
  int max_iterations = 100;
  /// Wall-time budget of one solve, seconds (infinite: none). Checked before each iteration; the
  /// QP subproblem gets what is left (and the smaller of that and qp.max_time_s). When it runs out
  /// the solve stops with TimeLimit.
  double max_time_s = std::numeric_limits<double>::infinity();

  SqpHessian hessian = SqpHessian::Exact;
  /// With the exact Hessian: when a solve ends with MaxIterations, NumericalFailure or Infeasible,
  /// it is solved again from the same guess with the Gauss-Newton Hessian (the cost's, no
  /// multipliers), with a second max_iterations and what is left of max_time_s. The exact Hessian can stall far from a solution
  /// where the Gauss-Newton one does not (and the other way round): on the Monte Carlo VdP states
  /// with multiple shooting, 17 of the 1226 steps IPOPT solves fail with the exact Hessian alone,
  /// 59 with Gauss-Newton alone. Not in real-time iteration. A first solve that ended
  /// Infeasible keeps its answer (and its point) unless the restart solves the problem.
  bool gauss_newton_restart = true;
  /// Each stage block of the QP Hessian (after the elimination of the collocation states) whose
  /// smallest eigenvalue is below min_eigenvalue is regularized: V D' V' with every eigenvalue
  /// d < min_eigenvalue (negative curvature, or none) replaced by
  /// max(min_eigenvalue, min_eigenvalue_relative x the block's largest |eigenvalue|), the others
  /// kept. A block above the floor is left as it is (a positive definite cost is never touched,
  /// however badly scaled). Applied to both Hessian options.
  double min_eigenvalue = 1e-8;
  double min_eigenvalue_relative = 1e-8;
  /// Near a solution (the last step was full and the l1 violation theta <= this x
  /// max(1, theta_0)), the exact Hessian's QP is first solved with its stage blocks unregularized;
  /// its step is kept when the QP solver's Riccati factors needed no regularization at its answer
  /// (RiccatiIpmResult::final_regularization: the reduced Hessian with the active rows' barrier
  /// terms is positive definite, the step is Newton's), else the QP is rebuilt with the
  /// regularized blocks. Regularizing an indefinite block whose reduced Hessian is positive
  /// makes the convergence linear: an unseen chemostat (examples/chemostat.toml) took 50
  /// iterations (the cap) at each of its first 3 steps, at most 7 with this. 0: off.
  double newton_near_solution = 1e-2;
  /// After a Newton step (unregularized or shifted blocks) taken in full, the next iteration
  /// tries Newton's step again whatever its violation (until a step is not full or the blocks
  /// need clipping).
  bool newton_stays = true;
  /// The filter line search's full step evaluates the derivatives with the values (one model pass,
  /// the numbers of a separate value pass) when the last step was full: accepted, the next
  /// iteration starts from them; refused, the derivatives at the current point are evaluated
  /// again (one pass more). The iterates are the same either way.
  bool trial_derivatives = true;
  /// Where that unregularized QP is not convex on the dynamics' null space, the QP is solved with
  /// every stage block shifted, H + delta I (IPOPT's inertia correction, on the QP's blocks):
  /// delta from hessian_shift_initial (or a third of the last delta that worked in this solve),
  /// times 8 per failed trial, at most hessian_shift_trials trials; the step is kept from the first
  /// QP the Riccati factors solve without regularization, else the clipped blocks above are used.
  /// A uniform shift keeps the blocks' negative curvature that the constraints compensate, which
  /// the clipping drops: an unseen cart-pendulum riding a velocity bound took 60 SQP iterations
  /// (to the cap of 100: a failure) with the clipping alone where IPOPT took 13. 0 trials: off.
  double hessian_shift_initial = 1e-4;
  int hessian_shift_trials = 6;

  SqpGlobalization globalization = SqpGlobalization::FilterLineSearch;
  double armijo = 1e-4;          ///< sufficient decrease: merit(w + a p) <= merit(w) + armijo a D (filter: f's)
  double backtracking = 0.5;     ///< a <- backtracking a while the decrease is not sufficient
  double min_step = 1e-8;        ///< a below this: NumericalFailure (the filter: the merit test first)
  /// The penalty mu of the merit function never decreases during a solve and is kept at least
  /// (1 + penalty_margin) x the largest |multiplier| of the QP, which makes the step a descent
  /// direction of the merit function.
  double penalty_margin = 0.1;

  // Filter line search (Waechter and Biegler 2006, section 2.3; the defaults are IPOPT's). theta is
  // the l1 constraint violation (as the merit's), f the objective. A trial point is acceptable when
  // no filter entry dominates it and it improves on the current point: theta by the factor
  // (1 - filter_gamma_theta) or f by filter_gamma_f theta; near feasibility (theta <= theta_min)
  // with a step that promises a decrease of f dominating theta (the switching condition
  // a (-grad f' p)^filter_s_f > filter_delta theta^filter_s_theta), f must decrease by Armijo's
  // rule instead, and the filter is not augmented.
  double filter_gamma_theta = 1e-5;   ///< required relative decrease of theta
  double filter_gamma_f = 1e-8;       ///< required decrease of f, relative to theta
  double filter_delta = 1.0;          ///< switching condition: the weight of theta
  double filter_s_theta = 1.1;        ///< switching condition: the exponent of theta (> 1)
  double filter_s_f = 2.3;            ///< switching condition: the exponent of the slope (>= 1)
  double filter_theta_max = 1e4;      ///< points with theta > this x max(1, theta_0) are refused
  double filter_theta_min = 1e-4;     ///< the switching rule applies at theta <= this x max(1, theta_0)
  /// Watchdog (Chamberlain et al. 1982; IPOPT's watchdog on its filter; also on the merit line
  /// search): after this many consecutive iterations whose full step the filter (the merit's
  /// Armijo test) refused (0: never), the point is saved and up to watchdog_iterations full steps
  /// are taken without a test. The first that the filter accepts against the saved point (whose
  /// merit, with the saved penalty, lies below the saved point's by Armijo's rule on the saved
  /// step's slope) ends the watchdog; if none does, the solve returns to the
  /// saved point and backtracks along its step, and the next watchdog waits for 10 more refused
  /// full steps (IPOPT's trigger). Far from a solution the linearization's full step can worsen
  /// both f and the violation and still lead to the solution in a few iterations (the cart-pole
  /// swing-up from hanging: 5 full steps to feasibility where backtracking creeps at 1/128).
  int watchdog_trigger = 1;
  int watchdog_iterations = 5;
  /// Second-order correction (Waechter and Biegler's, IPOPT's max_soc and kappa_soc): when
  /// the filter refuses the full step and it raised theta, up to max_soc QPs with the dynamics
  /// rows' constants corrected by their values at the trial point (the same matrices), while
  /// each correction reduces theta by the factor soc_decrease. 0: none.
  int max_soc = 4;
  double soc_decrease = 0.99;

  /// Real-time iteration (acados' SQP-RTI, Diehl et al. 2005): each solve takes exactly one full
  /// QP step from its guess and returns it as Solved, unless the guess already passes the
  /// convergence test (no step) or the QP or the new point fails. Not a converged NLP solution:
  /// it tracks one along the closed loop, which needs the guess of the previous step shifted
  /// (the controller requires initial_guess = "shift", and converges its first step and every
  /// step after a failure: there is no previous solution to track). The result's residuals are
  /// the guess's.
  bool real_time_iteration = false;
  /// A real-time iteration's one QP is solved to max(qp.tol_*, real_time_qp_tolerance): its step
  /// is the step, but its residuals need not reach the converged SQP's. At 1e-8 instead of the
  /// QPs' 1e-10 the RTI feedback took 21-25% less time (VdP 3.7 -> 2.9 us, CSTR 18.8 -> 14.0,
  /// cart-pole 37.5 -> 29.3; session 9) with the closed loops as close to the converged ones
  /// (tests/regression/test_sqp_closed_loop.cpp: the CSTR's inputs 1.8e-6 from the converged
  /// loop, 1.45e-6 at 1e-10). At 1e-6 the CSTR's inputs moved 3.3e-5
  /// from the converged loop instead of 1.5e-6 (lam t <= 1e-6 leaves a slack of 1e-4 on a bound
  /// whose multiplier is 1e-2).
  double real_time_qp_tolerance = 1e-8;

  /// Elastic mode (Gill, Murray and Saunders' SNOPT; Nocedal and Wright 18.3): when the QP of a
  /// linearization has no solution (infeasible, the interior point's iteration cap, which an
  /// infeasible QP often reaches first, or a numerical failure: at the edge of feasibility the
  /// multipliers diverge), the same QP is solved with every inequality row
  /// relaxed by two slacks e+, e- >= 0 costing elastic_penalty (e+ + e-) (+ (e+^2 + e-^2), which
  /// keeps the QP strictly convex): the state bounds, the rate rows, the collocation-state
  /// bounds and the soft, path and terminal rows; the dynamics and the input bounds stay exact,
  /// so that QP always has a solution. Its step, which reduces the linearized violation as far as
  /// the inputs allow, goes to the line search as any other. The penalty is raised to 10 x the
  /// largest multiplier of the iterate when that is larger at a solve's first elastic QP, then
  /// kept, raised 10x only when the last elastic QP left more than a tenth of the violation and
  /// the iterate is not feasible to tol_inequality (docs/formulation.md, "At the edge of
  /// feasibility"). Off: the infeasible QP fails the solve.
  bool elastic_mode = true;
  double elastic_penalty = 1e4;
  /// Local infeasibility: when at two iterations in a row the elastic QP's step would lower the
  /// linearized violation by less than this fraction of the violation (theta - sum of the slacks
  /// <= this x theta, theta above tol_equality), the point is a stationary point of the violation
  /// that is not feasible, and the solve ends Infeasible (IPOPT's "converged to a point of local
  /// infeasibility"). Without the test an infeasible step (a state bound the plant has already
  /// crossed) ran to max_iterations: theta fixed at 2.68e-4, predicted reductions of 1e-14 .. 1e-13,
  /// steps of 6e-5 accepted as rounding noise. 0: off.
  double infeasibility_reduction = 1e-6;

  /// Warm-start RiccatiIpm instead of its cold start, with a zero step guess: each QP after the
  /// first of a solve from the previous QP's multipliers; the first QP, when the multiplier guess
  /// is not all zero (the controller's shift), from those multipliers. Fewer interior-point
  /// iterations on both scenarios.
  bool qp_warm_start = true;
  RiccatiIpmOptions qp = default_sqp_qp_options();  ///< the QP subproblem's solver
  /// Which solver the QP subproblems go to (the elastic QP always to RiccatiIpm): the Riccati
  /// recursion, full condensing, or Auto (the default): condensing when the dense QP has at most
  /// kAutoCondensedVariables = 30 variables (N nu), where it was faster in closed loop (VdP ms/sqp 14%, CSTR 18%;
  /// docs/qp_kernels.md), or up to kAutoActiveSetVariables = 80 when its only rows are input
  /// boxes (the cart-pole: 0.80x the Riccati recursion's instructions; qp_solver.hpp), with the Riccati recursion where a condensed solve fails (the Monte
  /// Carlo VdP starts of tests/regression/test_faults.cpp: the same statuses as Riccati alone).
  QpSolverKind qp_solver = QpSolverKind::Auto;
  /// Inexact QPs far from a solution: with r the iterate's largest KKT residual, each QP's four
  /// tolerances are clamp(qp_tolerance_factor x r^2, qp.tol_*, qp_tolerance_max), so the early
  /// QPs stop after fewer interior-point iterations and those near a solution (r <= 3e-4 with the
  /// defaults) are solved to qp.tol_* (an inexact Newton step; Dembo, Eisenstat and Steihaug).
  /// 0: every QP to qp.tol_*.
  double qp_tolerance_factor = 1e-3;
  double qp_tolerance_max = 1e-6;

  /// 0: silent. 1: one line per iteration on stderr (iteration, f, the l1 violation theta, the
  /// stationarity and complementarity residuals, the QP's interior-point iterations, the step
  /// length and how the step was taken), as IPOPT's print_level. For diagnosis: printing costs time.
  int print_level = 0;

  /// Empty when the options are usable, otherwise a message naming the bad field.
  std::string validate() const;
};

struct SqpResult {
  /// Solved; MaxIterations (the SQP's or a QP's iteration cap; `message` says which);
  /// EvaluationFailed (the model returned a non-finite value at an accepted point); TimeLimit
  /// (max_time_s ran out: w is the last accepted iterate); Infeasible or Unbounded (a QP
  /// subproblem was; Infeasible also when, after an elastic QP, the line search finds no point
  /// that lowers the violation: locally infeasible); NumericalFailure (a QP broke down or the line search failed); Failed (bad
  /// input sizes, or another QP failure).
  SolveStatus status = SolveStatus::Failed;
  const char* message = "";       ///< a static string: solve() allocates nothing
  int iterations = 0;             ///< SQP iterations (QP subproblems solved)
  int qp_iterations = 0;          ///< interior-point iterations over all QPs
  double objective = 0.0;         ///< f at the returned point
  double res_stationarity = 0.0;  ///< final KKT residuals, as in the options' tolerances
  double res_equality = 0.0;
  double res_inequality = 0.0;
  double res_complementarity = 0.0;
  double last_step = 0.0;         ///< the line search's last step length
  /// The l1 constraint violation and the objective at the guess and at the returned point (the
  /// controller keeps an iterate stopped by the time budget when it dominates its guess).
  double initial_violation = 0.0, initial_objective = 0.0, violation = 0.0;
  bool qp_failed = false;         ///< the status is a QP subproblem's (its iteration cap, say)
  int elastic_qps = 0;            ///< QPs solved in elastic mode (SqpOptions::elastic_mode)
  /// The exact Hessian failed and the Gauss-Newton restart ran: this is its result, or the first
  /// solve's Infeasible where the restart did not solve (the counts are both solves').
  bool gauss_newton_restart = false;
};

class SqpSolver {
 public:
  /// Binds the solver to `problem` (kept by reference) and allocates every workspace. Throws
  /// SetupError if options.validate() is not empty or the problem has a row its QP cannot hold
  /// (rate rows other than one per input, in order, before the interval's other rows; a dynamics
  /// block whose unknowns (c_k, x_{k+1}) are not as many as its rows).
  SqpSolver(StageStructuredNlp& problem, const SqpOptions& options);

  /// Solves from the primal guess w and the multiplier guesses lambda (num_constraints) and
  /// z (num_variables); lambda and z are zeroed (allocating, once) when their size is wrong.
  /// On return they hold the last iterate. w must have num_variables() entries (else Failed).
  /// Never throws; allocates nothing when the sizes are right.
  SqpResult solve(Vector& w, Vector& lambda, Vector& z);

  /// Real-time iteration in two phases (acados' rti_phase 1 and 2). The preparation linearizes at
  /// (w, lambda, z), w's x_0 the predicted state, and builds the QP: everything but x_0's
  /// embedding, while the plant moves. The feedback, once the transcription's initial state is
  /// the measured one (Transcription::set_initial_state, the same u_prev as at the preparation),
  /// embeds it (dx_0 = x - predicted x_0), solves the QP and takes its full step from the
  /// prepared w: on return w, lambda, z are the new iterate, as SqpOptions::real_time_iteration's
  /// one solve gives. Solved when the QP is; a feedback without a preparation since the last
  /// feedback is Failed. Neither phase allocates when the sizes are right.
  SqpResult prepare_feedback(const Vector& w, const Vector& lambda, const Vector& z);
  SqpResult feedback(Vector& w, Vector& lambda, Vector& z);

  /// The multipliers of a solved problem shifted by one interval, as Transcription::initial_guess
  /// shifts w: interval k takes interval k+1's, the last interval and x_N keep theirs.
  /// `lambda` and `z` must not be `lambda_prev` and `z_prev`.
  void shift_multipliers(const Vector& lambda_prev, const Vector& z_prev, Vector& lambda, Vector& z) const;

  const SqpOptions& options() const { return options_; }
  /// Switches SqpOptions::real_time_iteration for the next solves (the controller converges its
  /// first step, then iterates in real time).
  void set_real_time_iteration(bool on) { options_.real_time_iteration = on; }
  /// The sizes of the QP subproblem (state [dx_k; du_{k-1}] when there are rate bounds).
  const OcpQpDims& qp_dims() const { return qp_.dims; }

 private:
  /// One SQP run from (w, lambda, z): solve() without the Gauss-Newton restart.
  SqpResult iterate(Vector& w, Vector& lambda, Vector& z, std::chrono::steady_clock::time_point start);
  bool evaluate_point(const Vector& w, double& f);
  /// evaluate_point and, in the same pass, the gradient (into grad_trial_) and the Jacobian blocks
  /// at w; trial_derivatives_ says whether they are there (false: the blocks are from's again,
  /// the current point's, and the values were evaluated alone).
  bool evaluate_point_with_derivatives(const Vector& w, const Vector& from, double& f);
  /// Back from a trial with derivatives: the Jacobian blocks at w (the current point) again.
  void drop_trial_derivatives(const Vector& w);
  /// f and every entry of g finite; the gradient and the Jacobian blocks finite.
  static bool point_finite(double f, const Vector& g);
  bool derivatives_finite() const;
  /// f, g_ and the constraint Jacobians at w (the start of a solve or of a preparation); false
  /// with r's status and message set when the model or its derivatives are not finite there.
  bool linearize(const Vector& w, double& f, bool prepared, SqpResult& r);
  bool evaluate_derivatives(const Vector& w);
  bool evaluate_hessian(const Vector& w, const Vector& lambda);
  void kkt_residuals(const Vector& w, const Vector& lambda, const Vector& z, SqpResult& r);
  double violation_l1(const Vector& w, const Vector& g) const;
  void build_qp(const Vector& w);
  /// H made positive definite in place (eigenvalues below min_eigenvalue raised), V and work
  /// workspaces of H's size; sets blocks_indefinite_ where it had to.
  void clip(Matrix& H, Matrix& V, Matrix& work);
  /// clip()'s cheap test, reading H (n x n, its lower triangle, leading dimension ldh) without
  /// changing it: H - min_eigenvalue I is positive definite. work: n x n scratch.
  bool above_min_eigenvalue(const double* H, Index ldh, Index n, Matrix& work) const;
  /// The stage-k Hessian block of the QP (Q, S, R) from the n x n block H, clipped where clip()
  /// would change it: H is read in place where clip() would leave it as it is (the common case),
  /// else copied into Hc and clipped there.
  const double* qp_hessian_source(const double* H, Index n, Matrix& Hc, Matrix& V, Matrix& work);
  /// qp_hessian_source for stage k's block (k = N: the terminal one), without the test where
  /// `same_blocks` (the problem kept the blocks since the last build) and the block passed it then.
  const double* hessian_source_of_stage(int k, const double* H, Index n, Matrix& Hc, Matrix& V, Matrix& work,
                                        bool same_blocks);
  void expand_step();
  /// The QP's tolerances for the iterate whose KKT residuals r holds (qp_tolerance_factor);
  /// nullptr (the prepared real-time iteration), or a real-time iteration: max(qp.tol_*,
  /// real_time_qp_tolerance).
  void set_qp_tolerances(const SqpResult* r);
  /// Solves qp_ into sol_, from sol_ as the guess when `warm`; a warm start that fails (other
  /// than by the time budget) is retried cold. Adds the QP iterations to r.
  RiccatiIpmResult solve_qp(bool warm, SqpResult& r, bool prepared = false);  // prepared: RTI feedback
  /// An infeasible or capped QP (an inconsistent linearization) in elastic mode: solves the
  /// elastic QP and, if it is solved, replaces qr by its result (true). Counts into r.
  bool elastic_fallback(RiccatiIpmResult& qr, const Vector& lambda, const Vector& z, SqpResult& r);
  void qp_guess_from(const Vector& lambda, const Vector& z);
  /// General rows of interval k's QP stage: its soft-bound and path rows, and for the last
  /// interval the terminal rows.
  int general_rows(int k) const { return ngr_ + (k == N_ - 1 ? nterm_ : 0); }
  /// The NLP row of interval k's general row i.
  Index general_row(int k, int i) const {
    return i < ngr_ ? nlp_.constraint_offset(k) + nd_ + nr_ + i : nlp_.terminal_row_offset() + (i - ngr_);
  }
  /// Calls use(J, first) for each group of interval k's general rows: J their Jacobian over
  /// (y_k, x_{k+1}) from the problem's blocks, `first` the group's first general row (the
  /// interval's rows after the rate rows; for the last interval, then the terminal rows).
  template <class Use>
  void for_each_general_block(int k, Use&& use) const {
    if (ngr_ > 0) use(nlp_.row_jacobian(k).middleRows(nr_, ngr_), 0);
    if (k == N_ - 1 && nterm_ > 0) use(nlp_.terminal_jacobian(), ngr_);
  }

  StageStructuredNlp& nlp_;
  SqpOptions options_;
  int nx_, nu_, N_, nc_, nd_, nr_;
  int nv_;  ///< QP inputs per stage (u_k and the slacks s_k)
  int ngr_, nterm_, ngen_;  ///< general rows per interval (soft-bound, path), terminal rows, their sum
  Index ns_, nb_, nxa_, nz_, nw_, ng_;

  // Derivatives at the current point: the gradient and the constraint values here, the Jacobian
  // and Hessian blocks in the problem (nlp_.dynamics_jacobian(k), row_jacobian(k),
  // terminal_jacobian(), hessian_block(k)), written by its eval_blocks().
  Vector grad_, g_;
  bool gauss_newton_fallback_ = false;  ///< the exact Hessian's restart: the cost's Hessian instead
  Vector w_start_, lambda_start_, z_start_;  ///< the guess, for the restart
  Vector w_first_, lambda_first_, z_first_;  ///< the first solve's point of local infeasibility
  bool regularize_blocks_ = true;   ///< clip() regularizes (off: SqpOptions::newton_near_solution's try)
  bool blocks_indefinite_ = false;  ///< the last build_qp met a block below min_eigenvalue
  /// Multiple shooting's stage blocks that passed the positive-definiteness test, and the
  /// Hessian generation they were tested at: blocks the problem kept (Gauss-Newton) are not
  /// tested again.
  std::vector<char> block_passed_;
  std::uint64_t passed_generation_ = 0;
  double block_shift_ = 0.0;        ///< > 0: clip() adds it to every block's diagonal instead
  double last_shift_ = 0.0;         ///< the last shift whose QP was convex, in this solve
  bool prepared_ = false;       ///< prepare_feedback built qp_ (and the guess sol_ when warm)
  bool prepared_warm_ = false;  ///< the prepared QP starts from the multipliers' guess
  // The general rows linearized in the QP's variables, their constants and multipliers.
  Matrix G_;
  Vector gconst_, gm_;

  // Bounds handled by the QP: finite box components of x_k (k >= 1), of u_k, of c_k.
  std::vector<std::vector<Index>> bx_, bu_, bc_;

  // Elimination per interval: [dc_k; dx_{k+1}] = E_k (dx_k, du_k) + e_k, K_k = [J_c, J_next].
  // How interval k's K_k was inverted at the last build_qp: Explicit (K = -I, multiple shooting:
  // nothing to factor), Collocation (K = [J_cc, 0; J_kc, I], the collocation rows free of
  // x_{k+1} and the continuity rows x_{k+1} - ...: only J_cc factored, in lu_cc_[k]) or General
  // (all of K in lu_[k]).
  enum class Elimination : char { Explicit, Collocation, General };
  std::vector<DenseLu> lu_, lu_cc_;
  std::vector<Elimination> elimination_;
  std::vector<Matrix> T_;   ///< ns x nz: (dx_k, dc_k, du_k) = T_k (dx_k, du_k) + t_k
  std::vector<Vector> t_;   ///< ns
  Matrix K_, E_, Hz_, Hn_;
  Matrix Zc_;  // detail::condense_collocation_cost's workspace
  Vector gz_, zz_, gc_;

  // QP and its solver.
  OcpQp qp_;
  OcpQpSolution sol_;
  OcpQpSolver ipm_;
  Matrix V_z_, V_n_, work_z_, work_n_;

  // Elastic mode: the relaxed QP (stage k's inputs [v_k; e+; e-], one slack pair per general row
  // then per state bound; the state bounds become general rows after the original ones).
  ElasticQp elastic_;  // qp_ with every inequality row relaxed (elastic mode)
  double last_elastic_rho_ = 0.0;   // the last elastic QP's penalty in this solve (0: none yet)
  bool last_elastic_progress_ = false;  // ... and whether it left at most a tenth of the violation

  // Step, new multipliers, KKT and line-search workspaces.
  Vector p_, lambda_qp_, z_qp_, dy_, rc_, stat_, w_trial_, g_trial_, grad_trial_;
  bool trial_derivatives_ = false;  // grad_trial_ and the Jacobian blocks are w_trial_'s
  bool last_step_full_ = true;      // the last accepted step of this solve was full (or none yet)

  // The filter: (theta, f) pairs, capacity max_iterations + 1 (at most one entry per iteration).
  struct FilterEntry {
    double theta, f;
  };
  std::vector<FilterEntry> filter_;
  /// Whether a trial point (theta_trial, f_trial) at step alpha along a step with slope gp of f is
  /// acceptable from the point (theta, f); f_type: by Armijo's rule on f (the filter stays).
  bool filter_accepts(double theta_trial, double f_trial, double theta, double f, double gp, double alpha,
                      double noise_f, double noise_theta, bool& f_type) const;
  enum class Search { Accepted, Failed, FullStepRefused };
  /// Backtracks along p_ from w with the filter; alpha and f_trial on success (w_trial_, g_trial_
  /// hold the point; a theta-type point augments the filter). Failed when alpha fell below
  /// min_step; FullStepRefused (only with full_step_only) when alpha = 1 was not acceptable.
  Search filter_search(const Vector& w, double f, bool full_step_only, double& alpha, double& f_trial, SqpResult& r);
  /// Second-order corrections of a refused full step that raised theta (up to max_soc QPs). On
  /// success p_ and the QP multipliers are the corrected step's and w_trial_ its point; otherwise
  /// they are restored.
  bool second_order_correction(const Vector& w, double f, double theta, double gp, double theta_trial,
                               double& f_trial, SqpResult& r);
  Vector p_save_, lambda_qp_save_, z_qp_save_, g_soc_;
  double theta_max_ = 0.0, theta_min_ = 0.0;
  // The watchdog's saved point and its step.
  Vector w_wd_, lambda_wd_, z_wd_, g_wd_, grad_wd_, p_wd_, lambda_qp_wd_, z_qp_wd_;
  double f_wd_ = 0.0;
  /// The merit line search's watchdog: the saved point's merit, the slope of its step and the
  /// merit's rounding noise, for the penalty mu_wd_ of that step.
  double merit_wd_ = 0.0, slope_wd_ = 0.0, noise_wd_ = 0.0, mu_wd_ = 0.0;
  /// The watchdog's saved point: the iterate, its multipliers, evaluations and QP step (and, for
  /// the merit search, merit_now_, slope_now_, noise_now_ with the penalty mu).
  void save_watchdog_point(const Vector& w, const Vector& lambda, const Vector& z, double f, double mu);
  /// Back to the watchdog's saved point: w, the multipliers, f, the constraints, the gradient, the
  /// step and the QP's multipliers.
  void restore_watchdog_point(Vector& w, Vector& lambda, Vector& z, double& f);
  /// The l1-merit Armijo backtracking along p_ (mu is raised as needed; the merit at w, its slope
  /// along p_ and its noise left in merit_now_, slope_now_, noise_now_). Failed when alpha fell
  /// below min_step; FullStepRefused (only with full_step_only) when alpha = 1 was not acceptable.
  Search merit_search(const Vector& w, double f, double& mu, bool full_step_only, double& alpha, double& f_trial);
  double merit_now_ = 0.0, slope_now_ = 0.0, noise_now_ = 0.0;
  /// The watchdog's full step w + p_ into w_trial_, f_trial: false where the model is not finite
  /// there or (filter) the violation is beyond the filter's bound, which ends the watchdog.
  bool watchdog_full_step(const Vector& w, double& f_trial);
  /// The globalization's test of the watchdog's full step against the saved point: the filter's
  /// (a theta-type point puts the saved one in the filter) or Armijo's on the saved merit.
  bool watchdog_accepts(double f_trial);
  /// One line-search step from w along p_ with the watchdog (filter or merit): alpha, f_trial and
  /// w_trial_, g_trial_ on return true; false with r's failure set. refused and watchdog_left are
  /// the watchdog's state across iterations; step_kind names the step for print_level.
  bool line_search_step(Vector& w, Vector& lambda, Vector& z, double& f, double& mu, int& refused,
                        int& watchdog_left, double& alpha, double& f_trial, const char*& step_kind, SqpResult& r);
  /// The outcome of a failed line search: Infeasible when the solve needed an elastic QP, else
  /// NumericalFailure.
  void line_search_failed(bool after_elastic, double alpha, SqpResult& r) const;
  double rounding_noise_f(double f) const;
  double rounding_noise_theta(const Vector& w) const;
};

namespace detail {
/// H <- V D' V' for symmetric H = V D V' (cyclic Jacobi; exact to rounding for the small stage
/// blocks of an OCP), D' = D with each eigenvalue below `floor` replaced by
/// max(floor, relative x max |D|). V and work are n x n scratch. Allocates nothing.
void clip_eigenvalues(Matrix& H, double floor, Matrix& V, Matrix& work, double relative = 0.0);
}  // namespace detail

}  // namespace nmpc
