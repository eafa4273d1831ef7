// A battery of hard closed loops (issue 14): plants and starts that the paper's two scenarios do
// not exercise. For each, IPOPT's closed loop is the independent truth, and our SQP (multiple
// shooting and collocation, both Hessians, converged and real-time iteration) must fail no step
// that IPOPT solves; the converged SQP's closed loop must be IPOPT's.
#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "support/cart_pole.hpp"
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <numeric>

namespace nmpc {
namespace {

ClosedLoopLog run(const OcpProblem& p, const ControllerOptions& o, const Vector& x0, int steps) {
  auto controller = make_controller(p, o);
  CvodesIntegrator plant(*p.model);
  return simulate_closed_loop(p, *controller, plant, x0, steps);
}

struct SqpVariant {
  SqpHessian hessian;
  bool real_time_iteration;
};
constexpr SqpVariant kSqpVariants[] = {
    {SqpHessian::Exact, false}, {SqpHessian::GaussNewton, false}, {SqpHessian::Exact, true}, {SqpHessian::GaussNewton, true}};

std::string describe(Method m, const SqpVariant& v) {
  return std::string(to_string(m)) + "/" + to_string(v.hessian) + (v.real_time_iteration ? "/rti" : "");
}

int solved(const ClosedLoopLog& log) {
  return static_cast<int>(std::count(log.status.begin(), log.status.end(), std::string("ok")));
}

// acados' getting-started closed loop: the cart-pole swung up from hanging, 100 steps. From the
// first step's guess (upright everywhere but x0) the linearization's full steps worsen both the
// cost and the violation for four iterations before they reach feasibility; backtracking creeps
// at steps of 1/128 and the old l1-merit search reached its cap at every step.
TEST(HardClosedLoops, CartPoleSwingUpFromHanging) {
  const OcpProblem p = test::cart_pole_swing_up();
  const Vector x0 = test::cart_pole_hanging();
  constexpr int steps = 100;
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    ControllerOptions ipopt;
    ipopt.method = method;
    ipopt.solver = SolverKind::Ipopt;
    ipopt.ipopt.max_iterations = 3000;  // its first step takes about 200 iterations
    const ClosedLoopLog truth = run(p, ipopt, x0, steps);
    ASSERT_EQ(solved(truth), steps) << to_string(method) << ": IPOPT must solve every step to be the truth";
    EXPECT_LT(std::abs(truth.X(steps, 1)), 1e-2) << "the pole is up";
    for (const SqpVariant& v : kSqpVariants) {
      ControllerOptions sqp;
      sqp.method = method;
      sqp.solver = SolverKind::Sqp;
      sqp.sqp.hessian = v.hessian;
      sqp.sqp.real_time_iteration = v.real_time_iteration;
      const ClosedLoopLog log = run(p, sqp, x0, steps);
      const std::string name = describe(method, v);
      ASSERT_EQ(log.steps(), steps) << name;
      for (int k = 0; k < steps; ++k) {
        if (truth.status[k] == "ok") {
          EXPECT_EQ(log.status[k], "ok") << name << " step " << k;
        }
      }
      const int total = std::accumulate(log.iterations.begin(), log.iterations.end(), 0);
      const int most = *std::max_element(log.iterations.begin(), log.iterations.end());
      std::printf("cart-pole %s: %d/%d steps solved, SQP iterations mean %.2f max %d (IPOPT %d/%d)\n", name.c_str(),
                  solved(log), steps, static_cast<double>(total) / steps, most, solved(truth), steps);
      EXPECT_LT(std::abs(log.X(steps, 1)), 1e-2) << name << ": the pole is up";
      if (!v.real_time_iteration) {
        EXPECT_LT(test::scaled_difference(truth.X, log.X), 1e-5) << name;
      }
    }
  }
}

}  // namespace
}  // namespace nmpc
