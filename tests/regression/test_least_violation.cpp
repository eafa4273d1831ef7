// ControllerOptions::apply_least_violation on a plant written for none of this code
// (tests/data/hard_closed_loops/ball_beam_rolling_off.toml, its header says what it found): the
// ball starts rolling off the beam faster than the beam can tilt, so the first steps' NLPs are
// infeasible for both solvers. The fallback has no plan to walk along and applies the reference
// torque 0 at every step; the least-violation plan's input tilts the beam and brings the ball back.
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace nmpc {
namespace {

Scenario rolling_off() {
  return load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/ball_beam_rolling_off.toml");
}

int failures(const ClosedLoopLog& log) {
  int n = 0;
  for (const std::string& s : log.status) n += s == "ok" ? 0 : 1;
  return n;
}

TEST(LeastViolation, AnInfeasibleStartIsSteeredBackInsteadOfLeftToTheFallback) {
  for (SolverKind solver : {SolverKind::Sqp, SolverKind::Ipopt}) {
    Scenario s = rolling_off();
    s.steps = 100;  // the ball is back inside by step 44 and at the centre by step 90
    const ClosedLoopLog applied = test::run_closed_loop(s, Method::MultipleShooting, solver, InitialGuess::Shift);
    Scenario without = s;
    without.steps = 10;  // every step infeasible (120 of 120 measured), each slow: a few suffice
    without.controller.apply_least_violation = false;
    const ClosedLoopLog fallback = test::run_closed_loop(without, Method::MultipleShooting, solver, InitialGuess::Shift);
    const std::string name = to_string(solver);
    ASSERT_EQ(applied.steps(), s.steps) << name;
    ASSERT_EQ(fallback.steps(), without.steps) << name;
    // The premise: the first step has no feasible plan, whichever input follows.
    ASSERT_EQ(applied.status[0], "infeasible") << name;
    ASSERT_EQ(fallback.status[0], "infeasible") << name;
    // The fallback applies the reference torque (0) at every step; the ball never comes back.
    EXPECT_EQ(fallback.U.cwiseAbs().maxCoeff(), 0.0) << name;
    EXPECT_EQ(failures(fallback), without.steps) << name;
    EXPECT_GT(fallback.X(without.steps, 0), 1.0) << name;  // past the beam's end
    // The least-violation input tilts the beam at once (the torque up its rate bound) ...
    EXPECT_GT(applied.U(0, 0), 0.0) << name;
    // ... and the ball is back at the centre, every later step solved (measured: 40 failures with
    // our SQP, 41 with IPOPT, the last at step 43 and 44; r 4e-3 at step 90).
    const Index last = applied.X.rows() - 1;
    EXPECT_LT(std::abs(applied.X(last, 0)), 0.01) << name;
    EXPECT_LT(failures(applied), 50) << name;
    for (int k = 50; k < s.steps; ++k) EXPECT_EQ(applied.status[k], "ok") << name << " step " << k;
    std::printf("[ least   ] %s: %d failed steps, final r %.2e (fallback: %d of %d, r %.3g after them)\n", name.c_str(),
                failures(applied), applied.X(last, 0), failures(fallback), without.steps, fallback.X(without.steps, 0));
  }
}

}  // namespace
}  // namespace nmpc
