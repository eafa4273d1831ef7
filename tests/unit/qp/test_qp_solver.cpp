// OcpQpSolver::solve_warm_then_cold, the SQP's QP call: a warm start that ends without an answer
// is followed by a cold solve, whose answer is returned with both solves' iterations.
#include "nmpc/qp/qp_solver.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <random>
#include <string>
#include <vector>

namespace nmpc {
namespace {

// A warm start nowhere near the QP's solution: every multiplier 1e8, every state and input 1e3.
void spoil(OcpQpSolution& s) {
  for (auto* v : {&s.x, &s.u})
    for (Vector& e : *v) e.setConstant(1e3);
  for (auto* v : {&s.lam_lbx, &s.lam_ubx, &s.lam_lbu, &s.lam_ubu, &s.lam_lg, &s.lam_ug})
    for (Vector& e : *v) e.setConstant(1e8);
}

TEST(OcpQpSolver, AWarmStartThatFailsIsSolvedAgainColdWithBothSolvesIterations) {
  std::mt19937 rng(91);
  for (const QpSolverKind kind : {QpSolverKind::Riccati, QpSolverKind::Condensed}) {
    int rescued = 0;
    for (int n = 0; n < 20; ++n) {
      SCOPED_TRACE(std::string(to_string(kind)) + " instance " + std::to_string(n));
      test::RandomQpSpec sp;
      sp.N = 12;
      sp.nx_min = sp.nx_max = 3;
      sp.ng_max = 1;
      const OcpQp qp = test::random_feasible_qp(rng, sp);
      OcpQpSolution cold(qp.dims);
      // The interior point's warm start is the mechanism (the condensed active set starts cold).
      RiccatiIpmOptions ipm_only;
      ipm_only.condensed_active_set = false;
      OcpQpSolver reference(kind, ipm_only);
      reference.setup(qp.dims);
      const RiccatiIpmResult c = reference.solve(qp, cold);
      ASSERT_EQ(c.status, SolveStatus::Solved);
      // A cap the cold solve meets and the spoiled warm start does not.
      RiccatiIpmOptions o = ipm_only;
      o.max_iterations = c.iterations + 1;
      OcpQpSolver solver(kind, o);
      solver.setup(qp.dims);
      OcpQpSolution warm(qp.dims);
      spoil(warm);
      const RiccatiIpmResult w = solver.solve_warm(qp, warm);
      if (w.status == SolveStatus::Solved) continue;  // the spoiled start was good enough here
      ASSERT_EQ(w.status, SolveStatus::MaxIterations);
      OcpQpSolution s(qp.dims);
      spoil(s);
      const RiccatiIpmResult r = solver.solve_warm_then_cold(qp, s, false);
      EXPECT_EQ(r.status, SolveStatus::Solved);
      EXPECT_EQ(r.iterations, w.iterations + c.iterations);
      EXPECT_LT(test::primal_difference(s, cold), 1e-12 * std::max(1.0, test::primal_scale(cold)));
      ++rescued;
    }
    std::printf("%s: %d of 20 spoiled warm starts failed and were solved cold\n", to_string(kind), rescued);
    EXPECT_GE(rescued, 5) << to_string(kind);  // the case is exercised
  }
}

// Auto between kAutoCondensedVariables and kAutoActiveSetVariables: condensed, and while the
// active set rests (a solve over its budget: many active input bounds) the solves go to the
// Riccati recursion instead of the dense interior point; the answers are the same.
TEST(OcpQpSolver, AutoAboveTheDenseInteriorPointsSizeRestsOnRiccati) {
  const Index N = 40;  // 40 dense variables: above 30, at most 80
  static_assert(N > kAutoCondensedVariables && N <= kAutoActiveSetVariables);
  const OcpQp qp = test::tight_input_lq(N);  // most input bounds active
  const OcpQpDims& dims = qp.dims;
  RiccatiIpmOptions o;
  o.active_set_retry_after = 2;
  OcpQpSolver solver(QpSolverKind::Auto, o);
  solver.setup(dims);
  ASSERT_EQ(solver.kind(), QpSolverKind::Condensed);
  OcpQpSolver riccati(QpSolverKind::Riccati, o);
  riccati.setup(dims);
  OcpQpSolution reference(dims);
  ASSERT_EQ(riccati.solve(qp, reference).status, SolveStatus::Solved);
  std::vector<bool> routed;
  for (int i = 0; i < 5; ++i) {
    OcpQpSolution sol(dims);
    const RiccatiIpmResult r = solver.solve(qp, sol);
    ASSERT_EQ(r.status, SolveStatus::Solved) << r.message;
    routed.push_back(solver.routed_to_riccati());
    EXPECT_LE(test::primal_difference(sol, reference), 1e-6 * test::primal_scale(reference)) << "solve " << i;
  }
  // The first solve's active set exceeds its budget (max(10, 40 / 3) changes): two solves rest on
  // Riccati, then the active set is tried again, and rests again.
  EXPECT_EQ(routed, (std::vector<bool>{false, true, true, false, true}));
  // With a state bound (a dense row once condensed), or the active set off, Auto keeps the dense
  // interior point's bound: Riccati at 40.
  OcpQpDims bounded = dims;
  bounded.nbx[N / 2] = 1;
  OcpQpSolver with_state_bound(QpSolverKind::Auto, o);
  with_state_bound.setup(bounded);
  EXPECT_EQ(with_state_bound.kind(), QpSolverKind::Riccati);
  RiccatiIpmOptions off = o;
  off.condensed_active_set = false;
  OcpQpSolver without(QpSolverKind::Auto, off);
  without.setup(dims);
  EXPECT_EQ(without.kind(), QpSolverKind::Riccati);
}

}  // namespace
}  // namespace nmpc
