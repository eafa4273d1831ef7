// OcpQpSolver: the OCP QP solver a method uses, chosen by name: RiccatiIpm (the default: linear in
// N) or CondensedIpm (full condensing: faster for short horizons with few inputs, and for many
// states; docs/qp_kernels.md has the crossover, measured). Both solve the same problem with the
// same options, statuses and multipliers, so a caller cannot tell them apart but by the time.
//
//     OcpQpSolver qp_solver(QpSolverKind::Condensed, options);
//     qp_solver.setup(qp.dims);                        // SetupError if the kind cannot hold dims
//     RiccatiIpmResult r = qp_solver.solve(qp, sol);   // allocates nothing
//
// Held by value (copyable, as RiccatiIpm): the kind not chosen is never set up and owns nothing.
#pragma once

#include "nmpc/qp/condensed_ipm.hpp"
#include "nmpc/qp/ocp_qp.hpp"
#include "nmpc/qp/riccati_ipm.hpp"
#include "nmpc/qp/stage_active_set.hpp"

#include <string>
#include <utility>

namespace nmpc {

enum class QpSolverKind {
  Riccati,    ///< RiccatiIpm: the stage-wise Riccati recursion
  Condensed,  ///< CondensedIpm: the states eliminated, a dense interior point (x_0 fixed only)
  /// Chosen at setup from the sizes: Condensed when x_0 is fixed and the dense QP has at most
  /// kAutoCondensedVariables variables (sum of nu), or at most kAutoActiveSetVariables when its
  /// only rows are input boxes and the active set is on, or, past kAutoSmallStates states, where
  /// estimate_qp_work counts fewer operations condensed; else Riccati (docs/qp_kernels.md).
  /// Where it condenses, a solve that ends without an answer or a certificate (MaxIterations,
  /// NumericalFailure, Failed: a dense QP made ill-conditioned by condensing an unstable
  /// linearization) is solved again, cold, by the Riccati recursion, set up beside it; and above
  /// kAutoCondensedVariables by the size rule, while the active set rests (CondensedIpm::
  /// active_set_resting: many active bounds), the solves go to the Riccati recursion instead of
  /// the dense interior point, which is slower than Riccati's there (not where the count chose).
  Auto,
};
/// Auto's bound on the condensed QP's variables: measured in closed loop, condensing was faster
/// at 10 (VdP) and 30 (CSTR) and slower at 40 (cart-pole) and 45 (chain of masses) with the dense
/// interior point alone. With its active set (RiccatiIpmOptions::condensed_active_set), at 40
/// the cart-pole took the same time per converged SQP step, 4x less per real-time feedback
/// (53 -> 13 us) and 0.48 -> 0.26 ms per successive-linearization step, but two swing-ups with
/// many active bounds (tests/data/open_problems) 2-3x more per successive-linearization step
/// (0.10 -> 0.22 and 0.10 -> 0.31 ms: the dense interior point, which takes over there, is slower
/// than Riccati's at 40). Kept at 30 (2026-12-21).
constexpr Index kAutoCondensedVariables = 30;
/// Auto's bound for a QP with input boxes only and the active set on; above
/// kAutoCondensedVariables the dense interior point is replaced by Riccati's while the active set
/// rests. Measured (session 12, controller instructions of one closed loop, Riccati -> condensed
/// at 40 variables): the cart-pole converged SQP 0.80x, real-time iteration 0.96x, successive
/// linearization 0.83x. With state bounds or general rows the same bound lost on 6 of 10 plants
/// (the cart-pendulum on its speed bound 2.9x, Van de Vusse at 80 1.2-1.6x): those keep 30.
constexpr Index kAutoActiveSetVariables = 80;
/// Auto's rule above was measured on stages of at most kAutoSmallStates states (the compile-time
/// kernels' sizes); past them it also condenses where the operation count below says the
/// condensed QP costs less than the Riccati recursion (docs/qp_kernels.md, "Auto by operation
/// count").
constexpr Index kAutoSmallStates = 6;

/// Floating-point operations of one QP solve in the SQP, estimated from the sizes alone (the
/// crossover of docs/qp_kernels.md, "Auto by operation count"): the Riccati recursion's
/// kAutoRiccatiIterations interior-point iterations, each 2 nx^2 (nx + nu) + 2 nx (nx + nu)^2 +
/// nu^3 / 3 + ng (nx + nu)^2 per stage, against the condensing (per stage 4 nx^3 + 4 nx^2 nu + 2
/// (nx + nu + ng) nx o_k, o_k the inputs before stage k) and kAutoCondensedFactors dense factors
/// (n^3 / 3 + m n^2, n = sum of nu, m the rows that become dense: state boxes past x_0 and general rows).
struct QpWorkEstimate {
  double riccati = 0.0;
  double condensed = 0.0;
};
/// Interior-point iterations of a warm-started Riccati solve, and dense factors of a warm-started
/// condensed one (its active set: one factor and updates), as counted in the SQP's closed loops.
constexpr double kAutoRiccatiIterations = 8.0;
constexpr double kAutoCondensedFactors = 1.0;
QpWorkEstimate estimate_qp_work(const OcpQpDims& dims);

/// "riccati" / "condensed" / "auto"; throws SetupError naming the word otherwise.
QpSolverKind parse_qp_solver(const std::string& word);
const char* to_string(QpSolverKind kind);

class OcpQpSolver {
 public:
  /// Throws SetupError if options.validate() is not empty.
  explicit OcpQpSolver(QpSolverKind kind = QpSolverKind::Riccati, const RiccatiIpmOptions& options = {});

  /// Throws SetupError on invalid dims, or dims the kind cannot solve (Condensed: x_0 free).
  /// Auto picks its solver here; kind() then names it.
  void setup(const OcpQpDims& dims);
  RiccatiIpmResult solve(const OcpQp& qp, OcpQpSolution& solution) {
    if (kind_ == QpSolverKind::Riccati || riccati_while_resting()) return riccati_.solve(qp, solution);
    return or_riccati(condensed_.solve(qp, solution), qp, solution);
  }
  /// Warm solves try the guess's active set on the stage QP first (RiccatiIpmOptions::
  /// stage_active_set).
  RiccatiIpmResult solve_warm(const OcpQp& qp, OcpQpSolution& solution) {
    RiccatiIpmResult shortcut;
    if (stage_active_set(qp, solution, shortcut)) return shortcut;
    if (kind_ == QpSolverKind::Riccati || riccati_while_resting()) return riccati_.solve_warm(qp, solution);
    return or_riccati(condensed_.solve_warm(qp, solution), qp, solution);
  }
  /// The real-time iteration's preparation, with the guess the feedback will start from (nullptr:
  /// a cold feedback): the stage active set's factor where the guess allows it
  /// (StageActiveSet::prepare), else the condensing of what does not depend on x0
  /// (CondensedIpm::prepare; nothing for Riccati, whose factors depend on the interior point's
  /// iterates, nor while the feedback will go to Riccati: Auto above kAutoCondensedVariables,
  /// the active set resting).
  void prepare(const OcpQp& qp, const OcpQpSolution* guess = nullptr) {
    stage_prepared_ = guess != nullptr && stage_active_set_.is_setup() && stage_active_set_.prepare(qp, *guess);
    condensed_prepared_ = false;
    const bool resting = resting_to_riccati_ && condensed_.active_set_resting();
    if (!stage_prepared_ && kind_ == QpSolverKind::Condensed && !resting)
      condensed_prepared_ = condensed_.prepare(qp);
  }
  /// The feedback: solve (warm or cold) the QP whose matrices prepare() saw, for its current
  /// x0 and vectors: the stage active set's prepared answer, else the solver's (condensed: its
  /// prepared matrices, or all of them condensed now where prepare() left them; Riccati:
  /// solve() / solve_warm()).
  RiccatiIpmResult solve_prepared(const OcpQp& qp, OcpQpSolution& solution, bool warm) {
    RiccatiIpmResult r;
    const bool stage = std::exchange(stage_prepared_, false);
    if (stage && warm && stage_active_set_.solve_prepared(qp, solution, r)) return r;
    if (kind_ == QpSolverKind::Condensed && !riccati_while_resting())
      return or_riccati(run_condensed(qp, solution, warm, true), qp, solution);
    if (!warm) return riccati_.solve(qp, solution);
    if (!stage && stage_active_set(qp, solution, r)) return r;
    return riccati_.solve_warm(qp, solution);
  }
  /// A warm solve (solve_prepared(qp, solution, true) when `prepared`, else solve_warm) and, when
  /// it ends without an answer or the time limit (a warm start far from the new QP's central path
  /// can stall), a cold one; where Auto condenses, its Riccati fallback comes once, after both.
  /// The iterations of every solve add up.
  RiccatiIpmResult solve_warm_then_cold(const OcpQp& qp, OcpQpSolution& solution, bool prepared) {
    RiccatiIpmResult shortcut;
    const bool stage = prepared && std::exchange(stage_prepared_, false);
    if (stage ? stage_active_set_.solve_prepared(qp, solution, shortcut) : stage_active_set(qp, solution, shortcut))
      return shortcut;
    const bool condensed = kind_ == QpSolverKind::Condensed && !riccati_while_resting();
    const auto run = [&](bool warm) {
      if (!condensed) return warm ? riccati_.solve_warm(qp, solution) : riccati_.solve(qp, solution);
      return run_condensed(qp, solution, warm, prepared);
    };
    RiccatiIpmResult r = run(true);
    if (r.status != SolveStatus::Solved && r.status != SolveStatus::TimeLimit) {
      const int warm_iterations = r.iterations;
      r = run(false);
      r.iterations += warm_iterations;
    }
    return condensed ? or_riccati(r, qp, solution) : r;
  }
  void set_time_limit(double seconds) {
    riccati_.set_time_limit(seconds);
    condensed_.set_time_limit(seconds);
  }
  void set_tolerances(double stationarity, double equality, double inequality, double complementarity) {
    riccati_.set_tolerances(stationarity, equality, inequality, complementarity);
    condensed_.set_tolerances(stationarity, equality, inequality, complementarity);
    stage_active_set_.set_tolerances(stationarity, equality, inequality, complementarity);
  }
  /// The solver in use (Auto before setup()).
  QpSolverKind kind() const { return kind_; }
  /// Whether Auto sent the last solve to the Riccati recursion because the active set rested.
  bool routed_to_riccati() const { return routed_; }
  /// Whether Auto condensed with the Riccati recursion as its fallback.
  bool riccati_fallback() const { return fallback_; }
  const RiccatiIpmOptions& options() const { return riccati_.options(); }
  /// The stage active set's record: warm solves it tried, and answered.
  long stage_active_set_tried() const { return stage_active_set_.tried(); }
  long stage_active_set_answered() const { return stage_active_set_.answered(); }

 private:
  bool stage_active_set(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result) {
    return stage_active_set_.is_setup() && stage_active_set_.solve(qp, solution, result);
  }
  /// The condensed solve of a feedback (`prepared`: on the matrices prepare() condensed, where it
  /// did) or of an unprepared QP.
  RiccatiIpmResult run_condensed(const OcpQp& qp, OcpQpSolution& solution, bool warm, bool prepared) {
    if (prepared && condensed_prepared_) return condensed_.solve_prepared(qp, solution, warm);
    return warm ? condensed_.solve_warm(qp, solution) : condensed_.solve(qp, solution);
  }
  /// Auto's fallback: the Riccati recursion's cold solve where the condensed one ended short of
  /// an answer, a certificate or the time limit; its iterations are added to the condensed ones.
  RiccatiIpmResult or_riccati(const RiccatiIpmResult& condensed, const OcpQp& qp, OcpQpSolution& solution) {
    if (!fallback_ || (condensed.status != SolveStatus::MaxIterations &&
                       condensed.status != SolveStatus::NumericalFailure && condensed.status != SolveStatus::Failed))
      return condensed;
    RiccatiIpmResult r = riccati_.solve(qp, solution);
    r.iterations += condensed.iterations;
    return r;
  }
  /// Auto above kAutoCondensedVariables: while the active set rests, this solve is Riccati's
  /// (and counts against the rest, so that the active set is tried again after it).
  bool riccati_while_resting() {
    routed_ = resting_to_riccati_ && condensed_.active_set_resting();
    if (routed_) condensed_.count_solve_elsewhere();
    return routed_;
  }
  QpSolverKind kind_;
  bool fallback_ = false;
  bool resting_to_riccati_ = false;
  bool routed_ = false;
  bool stage_prepared_ = false;      // prepare() factored the stage active set
  bool condensed_prepared_ = false;  // prepare() condensed
  RiccatiIpm riccati_;
  CondensedIpm condensed_;
  StageActiveSet stage_active_set_;
};

}  // namespace nmpc
