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

#include <string>

namespace nmpc {

enum class QpSolverKind {
  Riccati,    ///< RiccatiIpm: the stage-wise Riccati recursion
  Condensed,  ///< CondensedIpm: the states eliminated, a dense interior point (x_0 fixed only)
  /// Chosen at setup from the sizes: Condensed when x_0 is fixed and the dense QP has at most
  /// kAutoCondensedVariables variables (sum of nu), else Riccati (docs/qp_kernels.md). Where it
  /// condenses, a solve that ends without an answer or a certificate (MaxIterations,
  /// NumericalFailure, Failed: a dense QP made ill-conditioned by condensing an unstable
  /// linearization) is solved again, cold, by the Riccati recursion, set up beside it.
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
    if (kind_ == QpSolverKind::Riccati) return riccati_.solve(qp, solution);
    return or_riccati(condensed_.solve(qp, solution), qp, solution);
  }
  RiccatiIpmResult solve_warm(const OcpQp& qp, OcpQpSolution& solution) {
    if (kind_ == QpSolverKind::Riccati) return riccati_.solve_warm(qp, solution);
    return or_riccati(condensed_.solve_warm(qp, solution), qp, solution);
  }
  /// The real-time iteration's preparation: condenses what does not depend on x0 (CondensedIpm::
  /// prepare); nothing for Riccati, whose factors depend on the interior point's iterates.
  void prepare(const OcpQp& qp) {
    if (kind_ == QpSolverKind::Condensed) (void)condensed_.prepare(qp);
  }
  /// The feedback: solve (warm or cold) the QP whose matrices prepare() saw, for its current
  /// x0 and vectors. Riccati: solve() / solve_warm().
  RiccatiIpmResult solve_prepared(const OcpQp& qp, OcpQpSolution& solution, bool warm) {
    if (kind_ == QpSolverKind::Condensed) return or_riccati(condensed_.solve_prepared(qp, solution, warm), qp, solution);
    return warm ? riccati_.solve_warm(qp, solution) : riccati_.solve(qp, solution);
  }
  /// A warm solve (solve_prepared(qp, solution, true) when `prepared`, else solve_warm) and, when
  /// it ends without an answer or the time limit (a warm start far from the new QP's central path
  /// can stall), a cold one; where Auto condenses, its Riccati fallback comes once, after both.
  /// The iterations of every solve add up.
  RiccatiIpmResult solve_warm_then_cold(const OcpQp& qp, OcpQpSolution& solution, bool prepared) {
    const bool condensed = kind_ == QpSolverKind::Condensed;
    const auto run = [&](bool warm) {
      if (!condensed) return warm ? riccati_.solve_warm(qp, solution) : riccati_.solve(qp, solution);
      if (prepared) return condensed_.solve_prepared(qp, solution, warm);
      return warm ? condensed_.solve_warm(qp, solution) : condensed_.solve(qp, solution);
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
  }
  /// The solver in use (Auto before setup()).
  QpSolverKind kind() const { return kind_; }
  /// Whether Auto condensed with the Riccati recursion as its fallback.
  bool riccati_fallback() const { return fallback_; }
  const RiccatiIpmOptions& options() const { return riccati_.options(); }

 private:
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
  QpSolverKind kind_;
  bool fallback_ = false;
  RiccatiIpm riccati_;
  CondensedIpm condensed_;
};

}  // namespace nmpc
