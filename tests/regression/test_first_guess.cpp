// The first step's guess. With `shift`, a step without a previous solution starts from the
// reference; where that guess is far from the plant's dynamics the NLP can fail from it (our SQP
// and IPOPT both), and a failed step leaves nothing to shift, so every later step starts from the
// same guess and fails the same way. ControllerOptions::retry_from_rollout runs such a failed
// solve once more from the rollout guess. Two unseen plants (tests/data/first_guess/, written
// after the failure was seen, with the measured outcomes in their headers): without the retry the
// first step fails; with it every step of the closed loop is solved, and where IPOPT and our SQP
// reach the same local solution their closed loops agree.
#include "support/closed_loop_runs.hpp"
#include "support/test_budget.hpp"

#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

namespace nmpc {
namespace {

Scenario first_guess_case(const std::string& name, int steps) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/first_guess/" + name);
  s.steps = steps;
  return s;
}

struct Pair {
  Method method;
  SolverKind solver;
  bool fails_without_retry;
};

std::string describe(const Pair& p) { return std::string(to_string(p.method)) + "/" + to_string(p.solver); }

void expect_the_retry_rescues(const Scenario& s, const std::vector<Pair>& pairs) {
  for (const Pair& pair : pairs) {
    SCOPED_TRACE(s.name + " " + describe(pair));
    Scenario without = s;
    without.steps = 1;
    without.controller.retry_from_rollout = false;
    const ClosedLoopLog first = test::run_closed_loop(without, pair.method, pair.solver, InitialGuess::Shift);
    ASSERT_EQ(first.steps(), 1);
    EXPECT_EQ(first.status[0] != "ok", pair.fails_without_retry) << first.status[0];
    const ClosedLoopLog with = test::run_closed_loop(s, pair.method, pair.solver, InitialGuess::Shift);
    ASSERT_EQ(with.steps(), s.steps);
    for (int k = 0; k < s.steps; ++k) EXPECT_EQ(with.status[k], "ok") << "step " << k;
    // The retried step reports both solves' iterations, and the log counts it.
    EXPECT_EQ(first.retried_steps, 0);
    if (pair.fails_without_retry) {
      EXPECT_GT(with.iterations[0], first.iterations[0]);
      EXPECT_GE(with.retried_steps, 1);
    } else {
      EXPECT_EQ(with.retried_steps, 0);
    }
  }
}

TEST(FirstGuess, ARolloutRetrySolvesThePendulumWhoseUprightReferenceGuessFails) {
  // Swing-up from hanging, the upright reference as the first guess: IPOPT's multiple shooting
  // solves it, the three other NLP pairs did not (the linearized first QP is infeasible).
  const Scenario s = first_guess_case("pendulum_reference_first_guess.toml", 4);
  expect_the_retry_rescues(s, {{Method::MultipleShooting, SolverKind::Ipopt, false},
                               {Method::MultipleShooting, SolverKind::Sqp, true},
                               {Method::Collocation, SolverKind::Ipopt, true},
                               {Method::Collocation, SolverKind::Sqp, true}});
  // IPOPT (from the reference) and our SQP (from the rollout) reach the same closed loop.
  for (const Method method : {Method::MultipleShooting, Method::Collocation}) {
    const ClosedLoopLog ipopt = test::run_closed_loop(s, method, SolverKind::Ipopt, InitialGuess::Shift);
    const ClosedLoopLog sqp = test::run_closed_loop(s, method, SolverKind::Sqp, InitialGuess::Shift);
    EXPECT_LT(test::scaled_difference(ipopt.X, sqp.X), 1e-6) << to_string(method);
  }
}

TEST(FirstGuess, ARolloutRetrySolvesTheDoubleWellThatNoPairSolvedFromTheReference) {
  // Pumped from one well into the other: from the reference guess every NLP pair failed.
  const Scenario s = first_guess_case("duffing_double_well_pumping.toml", 4);
  expect_the_retry_rescues(s, {{Method::MultipleShooting, SolverKind::Ipopt, true},
                               {Method::MultipleShooting, SolverKind::Sqp, true},
                               {Method::Collocation, SolverKind::Ipopt, true},
                               {Method::Collocation, SolverKind::Sqp, true}});
}

TEST(FirstGuess, OnTheShortHorizonCartPoleTheSqpFailsNoStepIpoptSolves) {
  // Without the retry our SQP failed all 80 steps (max_iterations from the reference guess), where
  // IPOPT fails 3 of 80 with multiple shooting (steps 15-17) and none with collocation.
  Scenario s = first_guess_case("cartpole_short_horizon.toml", 3);
  expect_the_retry_rescues(s, {{Method::MultipleShooting, SolverKind::Sqp, true},
                               {Method::Collocation, SolverKind::Sqp, true}});
  s.steps = test::scaled_count(20, 4);  // a fifth under the sanitizers (IPOPT's collocation: 20 ms a step)
  for (const Method method : {Method::MultipleShooting, Method::Collocation}) {
    SCOPED_TRACE(to_string(method));
    const ClosedLoopLog ipopt = test::run_closed_loop(s, method, SolverKind::Ipopt, InitialGuess::Shift);
    const ClosedLoopLog sqp = test::run_closed_loop(s, method, SolverKind::Sqp, InitialGuess::Shift);
    ASSERT_EQ(ipopt.steps(), s.steps);
    ASSERT_EQ(sqp.steps(), s.steps);
    int ipopt_solved = 0;
    for (int k = 0; k < s.steps; ++k) {
      if (ipopt.status[k] != "ok") continue;
      ++ipopt_solved;
      EXPECT_EQ(sqp.status[k], "ok") << "step " << k;
    }
    EXPECT_GE(ipopt_solved, s.steps - 3);
  }
}

}  // namespace
}  // namespace nmpc
