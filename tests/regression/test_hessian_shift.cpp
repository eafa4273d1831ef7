// The exact Hessian's shifted-block QPs (SqpOptions::hessian_shift_trials): on a plant written for
// none of this code (tests/data/hard_closed_loops/cart_pendulum_velocity_bound.toml), the cart
// rides its speed bound from step 20 on and at step 23 the unregularized QP is not convex on the
// dynamics' null space. Without the shift the clipped blocks' steps creep to the SQP's iteration
// cap (a failed step IPOPT solves in 13 iterations); with it every step IPOPT solves is solved,
// with IPOPT's inputs.
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace nmpc {
namespace {

Scenario velocity_bound_case() {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/cart_pendulum_velocity_bound.toml");
  s.steps = 25;  // through step 24: the bound is reached at step 20, the creeping step is 23
  return s;
}

TEST(HessianShift, TheSqpSolvesTheStepsOfAPlantOnItsSpeedBoundThatIpoptSolves) {
  Scenario s = velocity_bound_case();
  const ClosedLoopLog ipopt = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(sqp.steps(), s.steps);
  // The cart is on its bound (v = -1.2) when step 23 is solved: the case is what it claims.
  EXPECT_NEAR(sqp.X(23, 2), -1.2, 1e-6);
  for (int k = 0; k < s.steps; ++k) {
    ASSERT_EQ(ipopt.status[k], "ok") << "step " << k;
    EXPECT_EQ(sqp.status[k], "ok") << "step " << k;
  }
  // The same closed loop as IPOPT's (measured: 1.5e-8, scaled by each input's largest magnitude).
  const double difference = test::scaled_difference(ipopt.U, sqp.U);
  std::printf("[ shift   ] SQP vs IPOPT inputs over %d steps: %.2e (scaled)\n", s.steps, difference);
  EXPECT_LE(difference, 1e-6);
  // Without the shift, step 23 creeps: at the cap of 50 (the default until session 14) it is
  // max_iterations (the premise of the option); with the default 100 it converges, measured in 60
  // iterations against the shift's 30.
  s.controller.sqp.hessian_shift_trials = 0;
  const ClosedLoopLog creeping = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(creeping.steps(), s.steps);
  std::printf("[ shift   ] step 23: %d iterations with the shift, %d (%s) with the clipped blocks\n", sqp.iterations[23],
              creeping.iterations[23], creeping.status[23].c_str());
  EXPECT_GE(2 * creeping.iterations[23], 3 * sqp.iterations[23]);
  s.controller.sqp.max_iterations = 50;
  const ClosedLoopLog clipped = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(clipped.steps(), s.steps);
  EXPECT_EQ(clipped.status[23], "max_iterations");
  for (int k = 0; k < 23; ++k) EXPECT_EQ(clipped.status[k], "ok") << "step " << k;
}

// SqpOptions::newton_stays on a plant written for none of this code
// (tests/data/hard_closed_loops/incline_pendulum_swing_up.toml, its header says what it found):
// the first collocation step from hanging near the short rail's end. Without it, Newton's step
// near feasibility and the clipped step after it alternate until the iteration cap (a step IPOPT
// solves); with it the step converges, to IPOPT's answer.
TEST(HessianShift, NewtonStepsThatLeaveTheNearSolutionRegionGoOnInsteadOfCycling) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/incline_pendulum_swing_up.toml");
  s.steps = 3;
  const ClosedLoopLog ipopt = test::run_closed_loop(s, Method::Collocation, SolverKind::Ipopt, InitialGuess::Shift);
  ASSERT_TRUE(s.controller.sqp.newton_stays);  // the default
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::Collocation, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(sqp.steps(), s.steps);
  for (int k = 0; k < s.steps; ++k) {
    ASSERT_EQ(ipopt.status[k], "ok") << "step " << k;
    EXPECT_EQ(sqp.status[k], "ok") << "step " << k;
  }
  // The same closed loop as IPOPT's; the first input on its bound (25 N).
  const double difference = test::scaled_difference(ipopt.U, sqp.U);
  EXPECT_LE(difference, 1e-6);
  EXPECT_NEAR(sqp.U(0, 0), 25.0, 1e-6);
  // The premise: without it the first step cycles to the cap (the exact Hessian's 100 SQP
  // iterations and the Gauss-Newton restart's 100, from both guesses: 202 measured).
  s.controller.sqp.newton_stays = false;
  s.steps = 1;
  const ClosedLoopLog cycling = test::run_closed_loop(s, Method::Collocation, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(cycling.steps(), 1);
  EXPECT_EQ(cycling.status[0], "max_iterations");
  std::printf("[ shift   ] first collocation step: %d SQP iterations with newton_stays, %d (%s) without; IPOPT %d; "
              "inputs within %.2e of IPOPT's\n",
              sqp.iterations[0], cycling.iterations[0], cycling.status[0].c_str(), ipopt.iterations[0], difference);
}

}  // namespace
}  // namespace nmpc
