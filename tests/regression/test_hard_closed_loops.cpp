// A battery of hard closed loops (issue 14): plants and starts that the paper's two scenarios do
// not exercise. For each, IPOPT's closed loop is the independent truth, and our SQP (multiple
// shooting and collocation, both Hessians, converged and real-time iteration) must fail no step
// that IPOPT solves; the converged SQP's closed loop must be IPOPT's.
#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "nmpc/problems/cstr.hpp"
#include "nmpc/report/metrics.hpp"
#include "support/cart_pole.hpp"
#include "support/closed_loop_runs.hpp"
#include "support/scaled_model.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <numeric>
#include <string>
#include <vector>

namespace nmpc {
namespace {

// Every closed loop here starts each step from the previous solution shifted (the default guess,
// and the one the real-time iteration needs).
ClosedLoopLog run(const OcpProblem& p, ControllerOptions o, const Vector& x0, int steps) {
  o.initial_guess = InitialGuess::Shift;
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

// IPOPT's closed loop of `method` (its iteration cap raised: the truth must not be cut short).
ClosedLoopLog ipopt_truth(const OcpProblem& p, const ControllerOptions& base, Method method, const Vector& x0,
                          int steps) {
  ControllerOptions o = base;
  o.method = method;
  o.solver = SolverKind::Ipopt;
  o.ipopt.max_iterations = 3000;
  return run(p, o, x0, steps);
}

// Every SQP variant on `method` against IPOPT's closed loop `truth`: no step that IPOPT solves
// may fail, and the converged SQP's closed loop is IPOPT's to `tolerance` (each state scaled by
// its largest magnitude). Returns the SQP logs (the order of kSqpVariants).
std::vector<ClosedLoopLog> expect_sqp_matches(const std::string& plant, const OcpProblem& p,
                                              const ControllerOptions& base, Method method, const Vector& x0,
                                              const ClosedLoopLog& truth, double tolerance) {
  const int steps = truth.steps();
  std::vector<ClosedLoopLog> logs;
  for (const SqpVariant& v : kSqpVariants) {
    ControllerOptions sqp = base;
    sqp.method = method;
    sqp.solver = SolverKind::Sqp;
    sqp.sqp.hessian = v.hessian;
    sqp.sqp.real_time_iteration = v.real_time_iteration;
    logs.push_back(run(p, sqp, x0, steps));
    const ClosedLoopLog& log = logs.back();
    const std::string name = plant + " " + describe(method, v);
    EXPECT_EQ(log.steps(), steps) << name;
    if (log.steps() != steps) continue;
    for (int k = 0; k < steps; ++k) {
      if (truth.status[k] == "ok") {
        EXPECT_EQ(log.status[k], "ok") << name << " step " << k;
      }
    }
    const int total = std::accumulate(log.iterations.begin(), log.iterations.end(), 0);
    const int most = *std::max_element(log.iterations.begin(), log.iterations.end());
    std::printf("%s: %d/%d steps solved (IPOPT %d), SQP iterations mean %.2f max %d\n", name.c_str(), solved(log),
                steps, solved(truth), static_cast<double>(total) / steps, most);
    if (!v.real_time_iteration) {
      EXPECT_LT(test::scaled_difference(truth.X, log.X), tolerance) << name;
    }
  }
  return logs;
}

// Our QP solver on successive linearization fails no step that IPOPT solves on the same QPs.
void expect_qp_matches(const std::string& plant, const OcpProblem& p, const ControllerOptions& base,
                       const Vector& x0, int steps) {
  ControllerOptions o = base;
  o.method = Method::SuccessiveLinearization;
  o.solver = SolverKind::Ipopt;
  const ClosedLoopLog truth = run(p, o, x0, steps);
  o.solver = SolverKind::Qp;
  const ClosedLoopLog log = run(p, o, x0, steps);
  ASSERT_EQ(log.steps(), truth.steps()) << plant;
  for (int k = 0; k < log.steps(); ++k) {
    if (truth.status[k] == "ok") {
      EXPECT_EQ(log.status[k], "ok") << plant << " successive linearization, step " << k;
    }
  }
  std::printf("%s successive-linearization: qp %d/%d steps solved, IPOPT %d\n", plant.c_str(), solved(log),
              log.steps(), solved(truth));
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
    const ClosedLoopLog truth = ipopt_truth(p, {}, method, x0, steps);  // its first step: about 200 iterations
    ASSERT_EQ(solved(truth), steps) << to_string(method) << ": IPOPT must solve every step to be the truth";
    EXPECT_LT(std::abs(truth.X(steps, 1)), 1e-2) << "the pole is up";
    for (const ClosedLoopLog& log : expect_sqp_matches("cart-pole", p, {}, method, x0, truth, 1e-5))
      EXPECT_LT(std::abs(log.X(log.steps(), 1)), 1e-2) << "the pole is up";
  }
  expect_qp_matches("cart-pole", p, {}, x0, steps);
}

// The same swing-up with the l1-merit line search instead of the filter: with the watchdog (full
// steps on trial, accepted when the merit falls below the saved point's) it solves every step as
// the filter does; without it, it failed every step (the pole stayed down, until session 7).
TEST(HardClosedLoops, CartPoleSwingUpWithTheMeritLineSearch) {
  const OcpProblem p = test::cart_pole_swing_up();
  const Vector x0 = test::cart_pole_hanging();
  constexpr int steps = 100;
  ControllerOptions merit;
  merit.sqp.globalization = SqpGlobalization::MeritLineSearch;
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const ClosedLoopLog truth = ipopt_truth(p, {}, method, x0, steps);
    ASSERT_EQ(solved(truth), steps) << to_string(method);
    for (const ClosedLoopLog& log : expect_sqp_matches("cart-pole, merit", p, merit, method, x0, truth, 1e-5))
      EXPECT_LT(std::abs(log.X(log.steps(), 1)), 1e-2) << "the pole is up";
  }
}

// The paper's VdP with a hard bound x1 >= -0.2 that the unconstrained closed loop crosses (its x1
// reaches about -0.65): the bound is active during the transient. (With the zeros guess of
// vdp.toml instead of the shift, the second step's first linearization, at x = 0, is inconsistent
// with the bound and the multiple-shooting SQP reports its QP infeasible where IPOPT solves the
// step: an elastic QP mode would be needed; not done.)
TEST(HardClosedLoops, VanDerPolWithAStateBoundActiveDuringTheTransient) {
  Scenario s = test::load_example("vdp.toml");
  s.problem.x_min << -0.2, -kInf;
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const ClosedLoopLog truth = ipopt_truth(s.problem, s.controller, method, s.x0, s.steps);
    ASSERT_EQ(solved(truth), s.steps) << to_string(method);
    EXPECT_NEAR(truth.X.col(0).minCoeff(), -0.2, 1e-3) << "the bound is reached";
    // IPOPT relaxes its bounds by 1e-8 (bound_relax_factor): the closed loops differ at 3e-5.
    expect_sqp_matches("vdp x1 >= -0.2", s.problem, s.controller, method, s.x0, truth, 1e-4);
  }
  expect_qp_matches("vdp x1 >= -0.2", s.problem, s.controller, s.x0, s.steps);
}

// Starts far from the setpoint on the paper's plants.
TEST(HardClosedLoops, FarStartsOnThePapersPlants) {
  struct Start {
    const char* file;
    std::vector<double> x0;
  };
  const Start starts[] = {{"vdp.toml", {2.5, -2.0}}, {"cstr.toml", {0.2, 360.0, 0.5}}, {"cstr.toml", {0.99, 300.0, 0.9}}};
  for (const Start& start : starts) {
    const Scenario s = test::load_example(start.file);
    const Vector x0 = Eigen::Map<const Vector>(start.x0.data(), static_cast<Index>(start.x0.size()));
    const std::string plant = std::string(start.file) + " from a far start";
    for (Method method : {Method::MultipleShooting, Method::Collocation}) {
      const ClosedLoopLog truth = ipopt_truth(s.problem, s.controller, method, x0, s.steps);
      ASSERT_EQ(solved(truth), s.steps) << plant << " " << to_string(method);
      expect_sqp_matches(plant, s.problem, s.controller, method, x0, truth, 1e-5);
    }
    expect_qp_matches(plant, s.problem, s.controller, x0, s.steps);
  }
}

// The paper's CSTR (physical units: T and Tc near 300 K, c near 1, weights down to 4.7e-6) and its
// well-scaled twin (every state and input divided by its reference, weights 0.5 and 2): the same
// OCP in other units. Both closed loops must solve every step and map onto each other; the
// iteration counts of both are printed. Issue 14 also asks that the physical units cost no more
// iterations than the twin: not reached yet with the exact Hessian (SQP iterations over the run,
// shift guess: multiple shooting 147 against 132, collocation 149 against 130; Gauss-Newton 164
// against 174 and 159 against 164) nor by our QP solver (successive linearization, 418 against
// 316 interior-point iterations) without scaling; with ControllerOptions::scaling automatic the
// physical problem is solved in the twin's units, with the twin's iteration counts.
TEST(HardClosedLoops, CstrInPhysicalUnitsAndItsWellScaledTwinAgree) {
  const Scenario s = test::load_example("cstr.toml");
  const Vector dx = s.problem.xs.cwiseInverse(), du = s.problem.us.cwiseInverse();
  const OcpProblem twin = test::scaled_problem<problems::Cstr>(s.problem, dx, du);
  const Vector x0 = dx.cwiseProduct(s.x0);
  for (Method method : {Method::MultipleShooting, Method::Collocation, Method::SuccessiveLinearization}) {
    for (SqpHessian hessian : {SqpHessian::Exact, SqpHessian::GaussNewton}) {
      ControllerOptions o = s.controller;
      o.method = method;
      o.solver = method == Method::SuccessiveLinearization ? SolverKind::Qp : SolverKind::Sqp;
      o.sqp.hessian = hessian;
      const ClosedLoopLog physical = run(s.problem, o, s.x0, s.steps);
      const ClosedLoopLog scaled = run(twin, o, x0, s.steps);
      ControllerOptions automatic = o;
      automatic.scaling.mode = ScalingMode::Automatic;  // physical units in and out, scaled inside
      const ClosedLoopLog rescaled = run(s.problem, automatic, s.x0, s.steps);
      const std::string name = std::string(to_string(method)) + "/" + to_string(o.solver) +
                               (method == Method::SuccessiveLinearization ? "" : std::string("/") + to_string(hessian));
      ASSERT_EQ(physical.steps(), s.steps) << name;
      ASSERT_EQ(scaled.steps(), s.steps) << name;
      EXPECT_EQ(solved(physical), s.steps) << name;
      EXPECT_EQ(solved(scaled), s.steps) << name;
      double worst = 0.0;  // in the twin's units: states of order 1
      for (int k = 0; k <= s.steps; ++k)
        for (Index i = 0; i < dx.size(); ++i) worst = std::max(worst, std::abs(physical.X(k, i) * dx[i] - scaled.X(k, i)));
      EXPECT_LT(worst, 1e-5) << name;
      EXPECT_EQ(solved(rescaled), s.steps) << name << " (automatic scaling)";
      EXPECT_LT(test::scaled_difference(physical.X, rescaled.X), 1e-5) << name << " (automatic scaling)";
      EXPECT_LT(test::scaled_difference(physical.U, rescaled.U), 1e-5) << name << " (automatic scaling)";
      const int it_physical = std::accumulate(physical.iterations.begin(), physical.iterations.end(), 0);
      const int it_scaled = std::accumulate(scaled.iterations.begin(), scaled.iterations.end(), 0);
      const int it_auto = std::accumulate(rescaled.iterations.begin(), rescaled.iterations.end(), 0);
      std::printf("cstr %s: %d iterations in physical units, %d in the well-scaled twin, %d with automatic scaling\n",
                  name.c_str(), it_physical, it_scaled, it_auto);
      // Automatic scaling (each variable divided by its reference's magnitude: the twin's units)
      // costs no more iterations than the twin. Measured: equal in all five cases (SQP 132, 174,
      // 130, 164; our QP solver 316 against 418 in physical units).
      EXPECT_LE(it_auto, it_scaled) << name;
      if (method == Method::SuccessiveLinearization) break;
    }
  }
}

// A plant written after the battery (examples/chemostat.toml: Haldane growth, a substrate
// overload): the exact Hessian's stage blocks are indefinite at the solution while its reduced
// Hessian is positive definite. Every method x solver fails no step that IPOPT solves; the exact
// Hessian converges like Newton's method (at most 15 iterations a step; with the blocks always
// regularized, newton_near_solution = 0 below, the first three steps reach the cap of 50: the
// convergence is linear).
TEST(HardClosedLoops, ChemostatWithIndefiniteStageBlocksAtTheSolution) {
  const Scenario s = test::load_example("chemostat.toml");
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const ClosedLoopLog truth = ipopt_truth(s.problem, s.controller, method, s.x0, s.steps);
    ASSERT_EQ(solved(truth), s.steps);
    const auto logs = expect_sqp_matches("chemostat", s.problem, s.controller, method, s.x0, truth, 1e-6);
    const ClosedLoopLog& exact = logs[0];
    EXPECT_LE(*std::max_element(exact.iterations.begin(), exact.iterations.end()), 15) << to_string(method);
    ControllerOptions regularized = s.controller;
    regularized.method = method;
    regularized.solver = SolverKind::Sqp;
    regularized.sqp.newton_near_solution = 0.0;
    regularized.sqp.gauss_newton_restart = false;
    const ClosedLoopLog slow = run(s.problem, regularized, s.x0, 5);
    std::printf("chemostat %s, regularized blocks only: iterations", to_string(method));
    for (int it : slow.iterations) std::printf(" %d", it);
    std::printf(" (statuses:");
    for (const auto& st : slow.status) std::printf(" %s", st.c_str());
    std::printf(")\n");
    EXPECT_GT(*std::max_element(slow.iterations.begin(), slow.iterations.end()), 15) << "the option must matter";
  }
  expect_qp_matches("chemostat", s.problem, s.controller, s.x0, s.steps);
}

// examples/fishing.toml (Lotka-Volterra with a fishing effort, unseen while the inexact QPs
// were written): the effort ends near its bound u >= 0 with a multiplier near 1e-4, where a QP
// solved to lam t <= 1e-9 leaves the bound's slack at 1e-5. The SQP's closed loop with its
// default inexact QPs must stay within 1e-6 of IPOPT's solved to 1e-12 (IPOPT at its default
// 1e-8 is 1.4e-5 off there; a forcing term linear in the residual was 1.6e-5 off).
TEST(HardClosedLoops, InexactQpsKeepTheConvergedPointAtAWeaklyActiveBound) {
  Scenario s = test::load_example("fishing.toml");
  ControllerOptions tight = s.controller;
  tight.ipopt.tolerance = 1e-12;
  tight.ipopt.max_iterations = 500;
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const ClosedLoopLog truth = ipopt_truth(s.problem, tight, method, s.x0, s.steps);
    ASSERT_EQ(solved(truth), s.steps) << to_string(method);
    const auto logs = expect_sqp_matches("fishing", s.problem, s.controller, method, s.x0, truth, 1e-6);
    const double du = test::scaled_difference(truth.U, logs[0].U);  // the exact Hessian's inputs
    std::printf("fishing %s: exact-Hessian SQP inputs within %.2e of IPOPT's at 1e-12\n", to_string(method), du);
    EXPECT_LT(du, 1e-6) << to_string(method);
  }
}

// The badly scaled reactor: the Van de Vusse CSTR in mol/m3, K and kJ/h
// (examples/van_de_vusse.toml, automatic scaling on). Every method x solver, both SQP Hessians
// and real-time iteration, fails no step that IPOPT solves, with and without the scaling; our SQP
// in the physical units (no scaling) costs no more iterations than in the scaled ones (the
// well-scaled twin).
TEST(HardClosedLoops, BadlyScaledReactorWithAutomaticScaling) {
  const Scenario s = test::load_example("van_de_vusse.toml");
  ASSERT_EQ(s.controller.scaling.mode, ScalingMode::Automatic);
  for (Method method : {Method::MultipleShooting, Method::Collocation, Method::SuccessiveLinearization}) {
    ControllerOptions base = s.controller;
    const ClosedLoopLog truth = ipopt_truth(s.problem, base, method, s.x0, s.steps);
    ASSERT_EQ(truth.steps(), s.steps);
    if (method == Method::SuccessiveLinearization) {
      base.method = method;
      base.solver = SolverKind::Qp;
      const ClosedLoopLog log = run(s.problem, base, s.x0, s.steps);
      // In physical units too: our QP solver's cold start lies 1e2..1e3 outside the temperature
      // bounds there, where its centrality rule once refused every step (72 of 72 failed).
      ControllerOptions physical_units = base;
      physical_units.scaling.mode = ScalingMode::None;
      const ClosedLoopLog physical = run(s.problem, physical_units, s.x0, s.steps);
      for (int k = 0; k < s.steps; ++k) {
        if (truth.status[k] == "ok") {
          EXPECT_EQ(log.status[k], "ok") << "successive linearization, step " << k;
          EXPECT_EQ(physical.status[k], "ok") << "successive linearization (physical units), step " << k;
        }
      }
      EXPECT_LT(test::scaled_difference(truth.X, log.X), 1e-5);
      EXPECT_LT(test::scaled_difference(truth.X, physical.X), 1e-5);
      std::printf("van de vusse successive-linearization/qp: %d/%d steps solved scaled, %d in physical units (IPOPT %d)\n",
                  solved(log), s.steps, solved(physical), solved(truth));
      continue;
    }
    for (const SqpVariant& v : kSqpVariants) {
      ControllerOptions o = base;
      o.method = method;
      o.solver = SolverKind::Sqp;
      o.sqp.hessian = v.hessian;
      o.sqp.real_time_iteration = v.real_time_iteration;
      const ClosedLoopLog scaled = run(s.problem, o, s.x0, s.steps);
      o.scaling.mode = ScalingMode::None;
      const ClosedLoopLog physical = run(s.problem, o, s.x0, s.steps);
      const std::string name = std::string(to_string(method)) + "/" + to_string(v.hessian) +
                               (v.real_time_iteration ? "/rti" : "");
      for (int k = 0; k < s.steps; ++k) {
        if (truth.status[k] != "ok") continue;
        EXPECT_EQ(scaled.status[k], "ok") << name << " (scaled), step " << k;
        EXPECT_EQ(physical.status[k], "ok") << name << " (physical units), step " << k;
      }
      const int it_scaled = std::accumulate(scaled.iterations.begin(), scaled.iterations.end(), 0);
      const int it_physical = std::accumulate(physical.iterations.begin(), physical.iterations.end(), 0);
      std::printf("van de vusse %s: SQP iterations %d scaled, %d in physical units\n", name.c_str(), it_scaled,
                  it_physical);
      if (!v.real_time_iteration) {
        EXPECT_LT(test::scaled_difference(truth.X, scaled.X), 1e-5) << name;
        EXPECT_LE(it_physical, it_scaled) << name;
      }
    }
  }
}

// A rocket landing under a glide slope (tests/data/hard_closed_loops/rocket_glide_slope.toml):
// the exact Hessian's stage blocks are indefinite, and the unregularized QP's Riccati factors need
// a shift at early interior-point iterates but none at its answer, which is then a minimizer of
// the QP and its step Newton's. Refusing it (the clipped blocks instead) made the first steps
// converge linearly, to the iteration cap (50, then the Gauss-Newton restart's 50).
TEST(HardClosedLoops, RocketUnderAGlideSlopeWithMultipleShooting) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/tests/data/hard_closed_loops/rocket_glide_slope.toml");
  s.steps = 5;
  const ClosedLoopLog ipopt = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Ipopt, InitialGuess::Shift);
  const ClosedLoopLog sqp = test::run_closed_loop(s, Method::MultipleShooting, SolverKind::Sqp, InitialGuess::Shift);
  ASSERT_EQ(ipopt.steps(), s.steps);
  ASSERT_EQ(sqp.steps(), s.steps);
  for (int k = 0; k < s.steps; ++k) {
    ASSERT_EQ(ipopt.status[k], "ok") << "step " << k;  // the premise
    EXPECT_EQ(sqp.status[k], "ok") << "step " << k;
  }
  std::printf("[ rocket  ] step 0: SQP %d iterations, IPOPT %d\n", sqp.iterations[0], ipopt.iterations[0]);
  EXPECT_LE(sqp.iterations[0], 30);  // measured 10 (IPOPT 35); the cap of 200 before
  // A nonconvex NLP: the SQP's local solution at step 0 is 1478.415 where IPOPT's is 1478.270
  // (measured: the thrust the same to 5e-13 of its range, the torque 0.07 of its range apart), so
  // the closed loops are compared by their cost.
  const double cost_ipopt = compute_metrics(s.problem, ipopt).closed_loop_cost;
  const double cost_sqp = compute_metrics(s.problem, sqp).closed_loop_cost;
  std::printf("[ rocket  ] closed-loop cost over %d steps: SQP %.4f, IPOPT %.4f\n", s.steps, cost_sqp, cost_ipopt);
  EXPECT_NEAR(cost_sqp, cost_ipopt, 0.01 * cost_ipopt);
  EXPECT_LE((ipopt.U.col(0) - sqp.U.col(0)).cwiseAbs().maxCoeff(), 1e-6);  // the thrust
}

}  // namespace
}  // namespace nmpc
