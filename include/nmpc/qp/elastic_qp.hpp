// ElasticQp: the elastic (L1-relaxed) form of an OcpQp, always feasible, and its solve.
//
// Every general row and state bound of stage k, lb <= g <= ub, becomes
//     lb <= g + e+ - e- <= ub,   e+, e- >= 0,   cost + rho (e+ + e-) + (e+^2 + e-^2)
// (the quadratic term makes the slacks' Hessian positive definite; it is negligible against
// rho). The dynamics and the input bounds stay exact: they are always satisfiable together. With
// rho above the consistent QP's multipliers the elastic QP has the QP's solution (an exact
// penalty); on an infeasible QP it finds the plan that violates the rows least (their slacks'
// sum, weighted against the cost by rho).
//
// Who uses it: the SQP, when a subproblem is infeasible or its interior point fails
// (SqpOptions::elastic_mode), and successive linearization's controller, when its one QP per
// step is (ControllerOptions::qp_elastic_fallback). The slacks are the stage's extra inputs, so
// the elastic QP is an OcpQp of the same horizon and RiccatiIpm solves it.
//
//     ElasticQp elastic(qp_options);
//     elastic.setup(qp.dims);                 // allocates; solve() does not
//     RiccatiIpmResult r = elastic.solve(qp, rho, tolerances, sol);   // sol in qp's layout
//     if (r.status == SolveStatus::Solved) use(sol, elastic.violation_sum(), elastic.max_violation());
#pragma once

#include "nmpc/qp/ocp_qp.hpp"
#include "nmpc/qp/riccati_ipm.hpp"

namespace nmpc {

class ElasticQp {
 public:
  /// `options`: the interior point's (its tolerances are replaced at every solve).
  explicit ElasticQp(const RiccatiIpmOptions& options = {});

  /// Allocates the elastic QP for plain QPs of size `dims`.
  void setup(const OcpQpDims& dims);
  bool is_setup() const { return is_setup_; }

  /// Solves the elastic form of `qp` (dims as in setup()) with penalty `rho` > 0, cold. The
  /// stopping test is `tolerances`' (the plain QP's): its stationarity tolerance, relative in
  /// RiccatiIpm to the largest cost entry (here rho), is rescaled to stay what it is for the
  /// plain QP. On Solved, `solution` (qp's layout) holds the step and the multipliers of the
  /// dynamics, the input bounds and the relaxed rows, and violation_sum() / max_violation() the
  /// slacks. Otherwise `solution` is untouched. Allocates nothing.
  RiccatiIpmResult solve(const OcpQp& qp, double rho, const RiccatiIpmOptions& tolerances, OcpQpSolution& solution);

  /// The last solved elastic QP's slacks: their sum (the linearized violation its step leaves)
  /// and the largest one (in the rows' own units).
  double violation_sum() const { return violation_sum_; }
  double max_violation() const { return max_violation_; }

 private:
  void load(const OcpQp& qp, double rho);

  RiccatiIpmOptions options_;
  bool is_setup_ = false;
  OcpQpDims dims_;  // the plain QP's
  OcpQp eqp_;
  OcpQpSolution esol_;
  RiccatiIpm ipm_;
  double violation_sum_ = 0.0, max_violation_ = 0.0;
};

}  // namespace nmpc
