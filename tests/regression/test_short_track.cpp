// A plant written for none of this code (tests/data/hard_closed_loops/short_track_swing_up.toml,
// its header says what it found): a cart-pole swung up on a short track, the cart braking at full
// force to stop at the track's end. The plant lands at the edge of the states from which that is
// possible, where the QPs are borderline infeasible (by 1.5e-9) and their multipliers diverge.
// Collocation with IPOPT solves every step; our SQP on the same transcription must too, and swing
// the pole up as IPOPT's closed loop does.
#include "nmpc/report/metrics.hpp"
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace nmpc {
namespace {

Scenario short_track() {
  return load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/short_track_swing_up.toml");
}

// The pole upright and the cart near the middle at the end: |p| and |th| (mod 2 pi) small.
bool upright_at_end(const ClosedLoopLog& log) {
  const Index last = log.X.rows() - 1;
  const double th = std::remainder(log.X(last, 1), 2.0 * M_PI);
  return std::abs(log.X(last, 0)) < 0.05 && std::abs(th) < 0.05;
}

TEST(ShortTrack, TheCollocationSqpSolvesEveryStepIpoptSolves) {
  const Scenario s = short_track();
  const ClosedLoopLog ipopt = test::run_closed_loop(s, Method::Collocation, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::Collocation, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(sqp.steps(), s.steps);
  for (int k = 0; k < s.steps; ++k) {
    ASSERT_EQ(ipopt.status[k], "ok") << "step " << k;  // the premise
    EXPECT_EQ(sqp.status[k], "ok") << "step " << k;
  }
  ASSERT_TRUE(upright_at_end(ipopt));
  EXPECT_TRUE(upright_at_end(sqp));
  // The two closed loops part at step 3 (two local minima of the same NLP, objectives 1907.4 and
  // 1931.8), so they are compared by their cost: measured 2190.1 (ours) and 2168.3 (IPOPT's);
  // before session 13, 7779.7 with 17 failed steps.
  const double ours = compute_metrics(s.problem, sqp).closed_loop_cost;
  const double theirs = compute_metrics(s.problem, ipopt).closed_loop_cost;
  std::printf("[ track   ] closed-loop cost: our SQP %.1f, IPOPT %.1f\n", ours, theirs);
  EXPECT_LT(ours, 1.05 * theirs);
  // The track holds at every sample (the bound is a constraint at the mesh and collocation points).
  EXPECT_LE(sqp.X.col(0).cwiseAbs().maxCoeff(), 0.6 + 1e-6);
}

// Multiple shooting bounds the track only at the shooting nodes, and there the plant does land
// where no plan can stop the cart in time: both solvers report steps 15-17 infeasible. Applying
// the plan that violates the track least (ControllerOptions::apply_least_violation) instead of the
// stale plan's next input is what lets the swing-up finish: measured 9 failed steps, all of them
// infeasible, cost 2187.5, upright; with the fallback 20 failed steps, 7470.6, never upright.
TEST(ShortTrack, MultipleShootingSwingsUpThroughItsInfeasibleSteps) {
  Scenario s = short_track();
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(sqp.steps(), s.steps);
  int failed = 0;
  for (int k = 0; k < s.steps; ++k) {
    if (sqp.status[k] == "ok") continue;
    ++failed;
    EXPECT_EQ(sqp.status[k], "infeasible") << "step " << k;
  }
  EXPECT_TRUE(upright_at_end(sqp));
  EXPECT_LE(failed, 12);
  s.controller.apply_least_violation = false;
  const ClosedLoopLog stale = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(stale.steps(), s.steps);
  EXPECT_FALSE(upright_at_end(stale));
  std::printf("[ track   ] multiple shooting: %d failed steps, cost %.1f (with the fallback: cost %.1f)\n", failed,
              compute_metrics(s.problem, sqp).closed_loop_cost, compute_metrics(s.problem, stale).closed_loop_cost);
}

}  // namespace
}  // namespace nmpc
