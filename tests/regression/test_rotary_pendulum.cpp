// A plant written for none of this code (tests/data/hard_closed_loops/rotary_pendulum_arm_bound.toml,
// its header says what it found): the arm reaches its angle bound during the swing-up, and the
// successive-linearization QPs of the next steps are infeasible at the rounding level (2.5e-8),
// where our interior point's multipliers diverge and IPOPT, with its looser feasibility test,
// answers. Successive linearization with our QP must solve every step IPOPT solves there, which
// needs the elastic fallback, and keep the plant within the bound.
#include "nmpc/report/metrics.hpp"
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace nmpc {
namespace {

Scenario rotary_pendulum() {
  return load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/rotary_pendulum_arm_bound.toml");
}

// Steps whose status is not "ok" (ClosedLoopMetrics::failures).
int failures(const Scenario& s, const ClosedLoopLog& log) { return compute_metrics(s.problem, log).failures; }

TEST(RotaryPendulum, SuccessiveLinearizationWithOurQpSolvesEveryStepIpoptSolves) {
  Scenario s = rotary_pendulum();
  const ClosedLoopLog ipopt =
      test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog qp = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(qp.steps(), s.steps);
  EXPECT_EQ(failures(s, ipopt), 0);  // the premise: IPOPT answers every step
  for (int k = 0; k < s.steps; ++k) EXPECT_EQ(qp.status[k], "ok") << "step " << k;
  // The plant keeps the arm within its bound, to the QP's relaxed feasibility.
  const double arm = qp.X.col(0).cwiseAbs().maxCoeff();
  std::printf("[ elastic ] successive linearization, our QP: %d failures, largest |arm angle| %.9f\n", failures(s, qp), arm);
  EXPECT_LE(arm, 1.0 + 1e-6);
  // Without the elastic fallback the steps after the arm reached its bound fail (measured:
  // steps 40 and 41, numerical_failure, the iterates diverging).
  s.controller.qp_elastic_fallback = false;
  const ClosedLoopLog plain = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp, InitialGuess::Shift);
  ASSERT_EQ(plain.steps(), s.steps);
  std::printf("[ elastic ] without the fallback: %d failures\n", failures(s, plain));
  EXPECT_GE(failures(s, plain), 1);
  EXPECT_EQ(plain.status[40], "numerical_failure");
}

// At step 34 the arm moves into its bound faster than the torque can stop it: no plan is feasible,
// which IPOPT reports. Our SQP's exact Hessian found that point of local infeasibility in 6
// iterations, and its Gauss-Newton restart zig-zagged to the iteration cap, whose status replaced
// the first's: no least-violation input, and the pole never came up (7877.6). The first solve's
// Infeasible is now kept where the restart does not solve.
TEST(RotaryPendulum, MultipleShootingWithOurSqpReportsTheInfeasibleStepIpoptReports) {
  const Scenario s = rotary_pendulum();
  const ClosedLoopLog ipopt = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(sqp.steps(), s.steps);
  ASSERT_EQ(ipopt.status[34], "infeasible");  // the premise
  EXPECT_EQ(sqp.status[34], "infeasible");
  EXPECT_LE(failures(s, sqp), failures(s, ipopt));
  const ClosedLoopMetrics mi = compute_metrics(s.problem, ipopt), ms = compute_metrics(s.problem, sqp);
  std::printf("[ infeas  ] multiple shooting: SQP %d failures, cost %.2f; IPOPT %d, %.2f\n", failures(s, sqp), ms.closed_loop_cost,
              failures(s, ipopt), mi.closed_loop_cost);
  // Both swing the pole up (theta near 0 at the end) along nearly the same closed loop.
  EXPECT_LT(std::abs(sqp.X(s.steps, 1)), 0.3);
  EXPECT_NEAR(ms.closed_loop_cost, mi.closed_loop_cost, 0.01 * mi.closed_loop_cost);
}

}  // namespace
}  // namespace nmpc
