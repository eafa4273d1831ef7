// A plant written for none of this code (tests/data/hard_closed_loops/motor_pendulum_speed_bound.toml,
// its header says what it found): at step 2 the plant has crossed the speed bound between samples
// and the step's NLP is infeasible, which IPOPT reports; our SQP must report it too, in a few
// iterations rather than at its cap. And successive linearization with our QP must solve every
// step that IPOPT solves there, which needed the warm start's cold restart.
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace nmpc {
namespace {

Scenario motor_pendulum(int steps) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/motor_pendulum_speed_bound.toml");
  s.steps = steps;
  return s;
}

TEST(MotorPendulum, TheSqpReportsTheInfeasibleStepThatIpoptReports) {
  Scenario s = motor_pendulum(3);
  const ClosedLoopLog ipopt = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), 3);
  ASSERT_EQ(sqp.steps(), 3);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(ipopt.status[k], "ok") << "step " << k;
    EXPECT_EQ(sqp.status[k], "ok") << "step " << k;
  }
  ASSERT_EQ(ipopt.status[2], "infeasible");  // the premise: the step has no feasible plan
  EXPECT_EQ(sqp.status[2], "infeasible");
  // Measured: 6 iterations reported for the step (IPOPT: 26); without the test, 32 (below).
  std::printf("[ infeas  ] step 2: SQP %d iterations, IPOPT %d\n", sqp.iterations[2], ipopt.iterations[2]);
  EXPECT_LE(sqp.iterations[2], 40);
  s.controller.sqp.infeasibility_reduction = 0.0;  // without the test
  const ClosedLoopLog untested = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(untested.steps(), 3);
  std::printf("[ infeas  ] step 2 without the test: %s after %d iterations\n", untested.status[2].c_str(),
              untested.iterations[2]);
  // Measured: infeasible after 32 iterations, the line search's failure after the elastic QPs
  // (until session 13, when the complementarity of a violated side counted m x violation and
  // rose with the penalty, the iteration cap).
  EXPECT_EQ(untested.status[2], "infeasible");
  EXPECT_GT(untested.iterations[2], sqp.iterations[2]);
}

TEST(MotorPendulum, SuccessiveLinearizationWithOurQpSolvesWhatIpoptSolves) {
  Scenario s = motor_pendulum(20);
  const ClosedLoopLog ipopt =
      test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog qp = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(qp.steps(), s.steps);
  for (int k = 0; k < s.steps; ++k) {
    ASSERT_EQ(ipopt.status[k], "ok") << "step " << k;
    EXPECT_EQ(qp.status[k], "ok") << "step " << k;
  }
  // The same QPs, so the same closed loop (to the QP tolerance, scaled by each input's largest).
  const double difference = test::scaled_difference(ipopt.U, qp.U);
  std::printf("[ sl      ] our QP vs IPOPT inputs over %d steps: %.2e (scaled)\n", s.steps, difference);
  EXPECT_LE(difference, 1e-5);
  // Without the cold restart and the shift (the defaults before), steps 1 and 3 are the cap
  // (without the elastic fallback, which would solve them again cold).
  s.controller.qp.warm_start_restart_after = 0;
  s.controller.qp_warm_start_shift = false;
  s.controller.qp_elastic_fallback = false;
  const ClosedLoopLog capped = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp, InitialGuess::Shift);
  ASSERT_EQ(capped.steps(), s.steps);
  EXPECT_EQ(capped.status[1], "max_iterations");
  EXPECT_EQ(capped.status[3], "max_iterations");
}

}  // namespace
}  // namespace nmpc
