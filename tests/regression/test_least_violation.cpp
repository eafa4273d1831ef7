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

// Successive linearization with IPOPT applies its point of local infeasibility as ours applies
// the elastic QP's plan (tests/data/hard_closed_loops/maglev_low_start.toml, its header says what it
// found): the first QP, linearized at the reference input, has no feasible plan; with the fallback
// the reference voltage is applied at every step and the ball falls away from the magnet.
TEST(LeastViolation, SuccessiveLinearizationWithIpoptAppliesItsLeastViolationPlan) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/maglev_low_start.toml");
  s.steps = 40;  // the ball is caught by step 6 (z at most 14.22 mm) and rises towards 10 mm
  const ClosedLoopLog applied = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog qp = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp, InitialGuess::Shift);
  Scenario without = s;
  without.steps = 8;  // every step fails (300 of 300 measured), each slow: a few suffice
  without.controller.apply_least_violation = false;
  const ClosedLoopLog fallback = test::run_closed_loop(without, Method::SuccessiveLinearization, SolverKind::Ipopt, InitialGuess::Shift);
  ASSERT_EQ(applied.steps(), s.steps);
  ASSERT_EQ(qp.steps(), s.steps);
  ASSERT_EQ(fallback.steps(), without.steps);
  // The premise: the first QP is infeasible for both solvers.
  ASSERT_EQ(applied.status[0], "infeasible");
  ASSERT_EQ(qp.status[0], "infeasible");
  // The fallback holds the reference voltage (2.8014 V) and the ball leaves its 15 mm stop.
  EXPECT_EQ(failures(fallback), without.steps);
  EXPECT_NEAR(fallback.U(0, 0), 2.8014, 1e-12);
  EXPECT_GT(fallback.X(without.steps, 0), 15.0);
  // The least-violation plan ramps the voltage up its rate bound (2 V per step), as our QP's
  // elastic plan does (measured: both 4.8014 V at step 0), and the ball is held above its stop.
  EXPECT_NEAR(applied.U(0, 0), 4.8014, 1e-6);
  EXPECT_NEAR(applied.U(0, 0), qp.U(0, 0), 1e-6);
  EXPECT_LT(applied.X.col(0).maxCoeff(), 15.0);
  EXPECT_LT(failures(applied), 4);  // measured: steps 0 and 4, as with our QP
  EXPECT_LT(applied.X(s.steps, 0), 12.0);  // on its way to the 10 mm set point
  std::printf("[ least   ] successive linearization with IPOPT: %d failed steps, z at most %.3f mm (fallback: %d of %d, "
              "z %.1f mm after them)\n",
              failures(applied), applied.X.col(0).maxCoeff(), failures(fallback), without.steps, fallback.X(without.steps, 0));
}

}  // namespace
}  // namespace nmpc
