// The two acados closed loops shipped as text scenarios (issue 11's bench rows):
// examples/cartpole.toml (the getting-started swing-up) and examples/chain_of_masses.toml. They
// are loaded from the files as a user would run them (their own options: Gauss-Newton SQP,
// IPOPT's iteration cap, the chain's soft wall). IPOPT's closed loop of each method is the truth:
// our SQP must solve every step IPOPT solves, with inputs within kSqpVsIpopt of IPOPT's (each
// input scaled by its largest magnitude).
#include "nmpc/report/comparison_report.hpp"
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
TEST(AcadosExamples, CartPoleSwingsUpWithOurSqpAsWithIpopt) {
  const Scenario s = test::load_example("cartpole.toml");
  ASSERT_EQ(s.controller.sqp.hessian, SqpHessian::GaussNewton);
  constexpr Index kTheta = 1;
  ASSERT_NEAR(s.x0[kTheta], M_PI, 1e-15) << "starts hanging";
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const Pair p = expect_sqp_is_ipopts(s, method);
    ASSERT_EQ(p.ipopt.steps(), s.steps);
    EXPECT_EQ(solved(p.ipopt), s.steps) << to_string(method) << ": the truth solves every step";
    EXPECT_LT(std::abs(p.ipopt.X(s.steps, kTheta)), 1e-2) << to_string(method) << " IPOPT: the pole is up";
    if (p.sqp.steps() == s.steps) {
      EXPECT_LT(std::abs(p.sqp.X(s.steps, kTheta)), 1e-2) << to_string(method) << " SQP: the pole is up";
    }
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
