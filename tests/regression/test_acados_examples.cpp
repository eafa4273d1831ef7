// The two acados closed loops shipped as text scenarios (issue 11's bench rows):
// examples/cartpole.toml (the getting-started swing-up) and examples/chain_of_masses.toml. They
// are loaded from the files as a user would run them (their own options: Gauss-Newton SQP,
// IPOPT's iteration cap, the chain's soft wall). IPOPT's closed loop of each method is the truth:
// our SQP must solve every step IPOPT solves, with inputs within kSqpVsIpopt of IPOPT's (each
// input scaled by its largest magnitude).
#include "nmpc/report/comparison_report.hpp"
#include "nmpc/report/metrics.hpp"
#include "support/closed_loop_runs.hpp"
#include "support/tolerances.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

namespace nmpc {
namespace {

int solved(const ClosedLoopLog& log) {
  return static_cast<int>(std::count(log.status.begin(), log.status.end(), std::string("ok")));
}

RunRecord record(const ClosedLoopLog& log) {
  RunRecord r;
  r.log = log;
  return r;
}

struct Pair {
  ClosedLoopLog ipopt, sqp;
};

// The scenario's closed loop with IPOPT and with our SQP on `method`; every step IPOPT solves is
// solved by the SQP, and their inputs agree.
Pair expect_sqp_is_ipopts(const Scenario& s, Method method) {
  Pair p;
  p.ipopt = test::run_closed_loop(s, method, SolverKind::Ipopt, s.controller.initial_guess);
  p.sqp = test::run_closed_loop(s, method, SolverKind::Sqp, s.controller.initial_guess);
  const std::string name = s.name + " " + to_string(method);
  EXPECT_EQ(p.ipopt.steps(), s.steps) << name;
  EXPECT_EQ(p.sqp.steps(), s.steps) << name;
  if (p.ipopt.steps() != s.steps || p.sqp.steps() != s.steps) return p;
  for (int k = 0; k < s.steps; ++k) {
    if (p.ipopt.status[k] == "ok") {
      EXPECT_EQ(p.sqp.status[k], "ok") << name << " step " << k;
    }
  }
  const double diff = max_scaled_input_difference({record(p.ipopt), record(p.sqp)});
  EXPECT_LT(diff, test::kSqpVsIpopt) << name;
  double iterations = 0.0;
  for (int it : p.sqp.iterations) iterations += it;
  std::printf("%s: IPOPT solved %d/%d steps, SQP %d/%d (%.2f iterations a step); inputs within %.2e scaled\n",
              name.c_str(), solved(p.ipopt), s.steps, solved(p.sqp), s.steps, iterations / s.steps, diff);
  return p;
}

// The swing-up from hanging, its 100 steps (2 s): IPOPT needs about 200 iterations at the first
// step (the scenario raises its cap to 1000; at the default 100 it fails every step and the pole
// stays down). The pole is upright at the end.
void expect_swing_up(const Scenario& s, Method method, const Pair& p) {
  constexpr Index kTheta = 1;
  ASSERT_EQ(p.ipopt.steps(), s.steps);
  EXPECT_EQ(solved(p.ipopt), s.steps) << to_string(method) << ": the truth solves every step";
  EXPECT_LT(std::abs(p.ipopt.X(s.steps, kTheta)), 1e-2) << to_string(method) << " IPOPT: the pole is up";
  if (p.sqp.steps() == s.steps) {
    EXPECT_LT(std::abs(p.sqp.X(s.steps, kTheta)), 1e-2) << to_string(method) << " SQP: the pole is up";
  }
}

// acados' OCP (stage weights scaled by Ts, as its default cost_scaling): multiple shooting's
// closed loop is IPOPT's. With collocation IPOPT's first steps end in another local minimum of the
// swing-up (closed-loop cost 3759 where multiple shooting, with either solver, and our SQP on
// collocation reach 2047): there the check is that our SQP solves every step, swings the pole up
// and does not end worse than IPOPT.
TEST(AcadosExamples, CartPoleSwingsUpWithOurSqpAsWithIpopt) {
  const Scenario s = test::load_example("cartpole.toml");
  ASSERT_EQ(s.controller.sqp.hessian, SqpHessian::GaussNewton);
  ASSERT_NEAR(s.x0[1], M_PI, 1e-15) << "starts hanging";
  ASSERT_LT(s.problem.Q(0, 0), s.problem.QN(0, 0)) << "the stage weights carry acados' Ts";
  const Pair ms = expect_sqp_is_ipopts(s, Method::MultipleShooting);
  expect_swing_up(s, Method::MultipleShooting, ms);

  Pair dc;
  dc.ipopt = test::run_closed_loop(s, Method::Collocation, SolverKind::Ipopt, s.controller.initial_guess);
  dc.sqp = test::run_closed_loop(s, Method::Collocation, SolverKind::Sqp, s.controller.initial_guess);
  ASSERT_EQ(dc.sqp.steps(), s.steps);
  EXPECT_EQ(solved(dc.sqp), s.steps);
  expect_swing_up(s, Method::Collocation, dc);
  const double ours = compute_metrics(s.problem, dc.sqp).closed_loop_cost;
  const double theirs = compute_metrics(s.problem, dc.ipopt).closed_loop_cost;
  const double ms_cost = compute_metrics(s.problem, ms.ipopt).closed_loop_cost;
  std::printf("cartpole collocation: closed-loop cost SQP %.6f, IPOPT %.6f (multiple shooting, IPOPT: %.6f)\n",
              ours, theirs, ms_cost);
  EXPECT_LE(ours, theirs * (1.0 + 1e-6));
  EXPECT_NEAR(ours, ms_cost, 1e-3 * ms_cost) << "the collocation SQP reaches multiple shooting's minimum";
}

// The same swing-up with the stage weights equal to the terminal ones (50 times acados'; this
// file's weights until session 7): a harder problem (5.9 SQP iterations a step instead of 4.0),
// on which both methods' closed loops are IPOPT's.
TEST(AcadosExamples, CartPoleWithTerminalWeightsOnEveryStageAsWithIpopt) {
  Scenario s = test::load_example("cartpole.toml");
  s.problem.Q = s.problem.QN;
  s.problem.R *= 50.0;
  ASSERT_NEAR(s.problem.R(0, 0), 1e-2, 1e-15);
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const Pair p = expect_sqp_is_ipopts(s, method);
    expect_swing_up(s, method, p);
  }
}

// The chain's first 20 steps (5 s of its 10; IPOPT's collocation steps cost about 0.2 s each):
// the masses swing back from the disturbed start and meet the wall y >= -0.05 (steps 4 and 10),
// so the soft bound is active in the compared stretch.
TEST(AcadosExamples, ChainOfMassesWithOurSqpAsWithIpopt) {
  Scenario s = test::load_example("chain_of_masses.toml");
  ASSERT_EQ(s.controller.sqp.hessian, SqpHessian::GaussNewton);
  ASSERT_EQ(s.problem.model->nx(), 21);
  s.steps = 20;
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const Pair p = expect_sqp_is_ipopts(s, method);
    ASSERT_EQ(p.ipopt.steps(), s.steps);
    EXPECT_EQ(solved(p.ipopt), s.steps) << to_string(method) << ": the truth solves every step";
    double lowest = kInf;  // the lowest y of any moving mass over the run
    for (Index i = 1; i < 12; i += 3) lowest = std::min(lowest, p.ipopt.X.col(i).minCoeff());
    EXPECT_LT(lowest, -0.04) << to_string(method) << ": the wall (y >= -0.05) is reached";
  }
}

}  // namespace
}  // namespace nmpc
