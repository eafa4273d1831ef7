// Nonlinear path and terminal constraints ([constraints.path.NAME], [constraints.terminal.NAME])
// in closed loop, through every method and solver: active constraints solved alike by our SQP
// and IPOPT, a bound written as a constraint equal to the bound, soft rows, an inconsistent
// linearization (elastic mode), and infeasible constraints falling back safely.
#include "support/closed_loop_runs.hpp"
#include "nmpc/transcribe/successive_linearization.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>
#include <string>

namespace nmpc {
namespace {

// The paper's Van der Pol scenario (rk4_steps 4, so that the applied trajectory is close to the
// predicted one) with `extra` appended (constraint tables).
std::string vdp_text(const std::string& constraints_keys, const std::string& extra) {
  return R"(name = "vdp_constrained"
model = "van-der-pol"
Ts = 0.25
N = 10
steps = 40
x0 = [0.0, 1.0]
initial_guess = "shift"
[cost]
Q = [1.0, 1.0]
R = [1.0]
[constraints]
u_min = [-0.75]
u_max = [1.0]
)" + constraints_keys + R"(
[multiple_shooting]
rk4_steps = 4
[ipopt]
tolerance = 1e-10
)" + extra;
}

// x1 >= -0.4 + 0.5 (x2 - 0.7)^2: convex, and the unconstrained closed loop crosses it (x1 reaches
// -0.48 near x2 = 0.67), so it is active for several steps.
const char* kActivePath = R"(
[constraints.path.left_wall]
expr = "x1 - 0.5*(x2 - 0.7)^2"
min = -0.4
)";

struct Pair {
  Method method;
  SolverKind reference, other;
};

std::string label(const Pair& p) {
  return std::string(to_string(p.method)) + " " + to_string(p.other) + " vs " + to_string(p.reference);
}

double path_value_min(const Scenario& s, const ClosedLoopLog& log) {
  double lowest = kInf;
  Vector y(s.problem.path.size());
  for (int k = 0; k < log.steps(); ++k) {
    EXPECT_TRUE(s.problem.path.function->eval(log.X.row(k).transpose(), log.U.row(k).transpose(), y));
    lowest = std::min(lowest, y[0]);
  }
  return lowest;
}

TEST(NonlinearConstraints, AnActivePathConstraintIsSolvedAlikeByEveryMethodAndSolver) {
  const Scenario s = parse_scenario(vdp_text("", kActivePath), "active.toml");
  ASSERT_EQ(s.problem.path.size(), 1);
  // Our SQP (both Hessians) against IPOPT on the same NLP; our QP solver against IPOPT on the
  // same QP.
  const Pair pairs[] = {{Method::MultipleShooting, SolverKind::Ipopt, SolverKind::Sqp},
                        {Method::Collocation, SolverKind::Ipopt, SolverKind::Sqp},
                        {Method::SuccessiveLinearization, SolverKind::Ipopt, SolverKind::Qp}};
  for (const Pair& pair : pairs) {
    for (const SqpHessian hessian : {SqpHessian::Exact, SqpHessian::GaussNewton}) {
      if (pair.other != SolverKind::Sqp && hessian == SqpHessian::GaussNewton) continue;
      Scenario t = s;
      t.controller.sqp.hessian = hessian;
      const ClosedLoopLog ref = test::run_closed_loop(t, pair.method, pair.reference, InitialGuess::Shift);
      const ClosedLoopLog got = test::run_closed_loop(t, pair.method, pair.other, InitialGuess::Shift);
      SCOPED_TRACE(label(pair) + " " + to_string(hessian));
      for (int k = 0; k < ref.steps(); ++k) ASSERT_EQ(ref.status[k], "ok") << "reference step " << k;
      for (int k = 0; k < got.steps(); ++k) ASSERT_EQ(got.status[k], "ok") << "step " << k;
      // Both solvers stop at KKT tolerances of 1e-8. Successive linearization's QPs, warm-started
      // 1e-6 inside the bounds (RiccatiIpmOptions::warm_start_push), end 1.1e-6 from IPOPT's on
      // the inputs (1.4e-7 with the former push of 1e-2); the SQP pairs 2e-8 to 8e-8.
      const double agree = pair.method == Method::SuccessiveLinearization ? 3e-6 : 1e-6;
      EXPECT_LT(test::scaled_difference(ref.X, got.X), agree);
      EXPECT_LT(test::scaled_difference(ref.U, got.U), agree);
      const double lowest = path_value_min(t, got);
      if (pair.method == Method::SuccessiveLinearization) {
        // Imposed on the linearized prediction: the plant's states miss it by the linearization
        // error (0.0116 measured), which the other methods do not have.
        EXPECT_GT(lowest, -0.4 - 0.02);
      } else {
        // Active (the constraint holds the trajectory) and respected by the applied trajectory.
        EXPECT_LT(lowest, -0.4 + 1e-4);
        EXPECT_GT(lowest, -0.4 - 1e-6);
      }
    }
  }
}

TEST(NonlinearConstraints, ABoundWrittenAsPathAndTerminalConstraintsGivesTheBoundsClosedLoop) {
  // x1 >= -0.4 as a state bound (stages 1..N) and as a path row (stages 1..N-1: at stage 0 it does
  // not depend on u) plus a terminal row (x_N).
  const Scenario bound = parse_scenario(vdp_text("x_min = [-0.4, -inf]\n", ""), "bound.toml");
  const Scenario rows = parse_scenario(vdp_text("", R"(
[constraints.path.x1_min]
expr = "x1"
min = -0.4
[constraints.terminal.x1_min]
expr = "x1"
min = -0.4
)"),
                                       "rows.toml");
  for (const Method method : {Method::MultipleShooting, Method::Collocation, Method::SuccessiveLinearization}) {
    for (const SolverKind solver : {SolverKind::Ipopt, method == Method::SuccessiveLinearization ? SolverKind::Qp
                                                                                                 : SolverKind::Sqp}) {
      SCOPED_TRACE(std::string(to_string(method)) + "/" + to_string(solver));
      const ClosedLoopLog a = test::run_closed_loop(bound, method, solver, InitialGuess::Shift);
      const ClosedLoopLog b = test::run_closed_loop(rows, method, solver, InitialGuess::Shift);
      for (int k = 0; k < a.steps(); ++k) ASSERT_EQ(a.status[k], "ok") << "bound, step " << k;
      for (int k = 0; k < b.steps(); ++k) ASSERT_EQ(b.status[k], "ok") << "rows, step " << k;
      EXPECT_LT(test::scaled_difference(a.X, b.X), 1e-6);
      EXPECT_LT(test::scaled_difference(a.U, b.U), 1e-6);
      EXPECT_LT(a.X.col(0).minCoeff(), -0.4 + 1e-3) << "the bound is not active: the test proves nothing";
    }
  }
}

TEST(NonlinearConstraints, ATerminalConstraintHoldsAtTheEndOfEveryPrediction) {
  const Scenario s = parse_scenario(vdp_text("", R"(
[constraints.terminal.near_origin]
expr = "x1^2 + x2^2"
max = 0.01
)"),
                                    "terminal.toml");
  for (const Method method : {Method::MultipleShooting, Method::Collocation}) {
    ControlStep step[2];
    Matrix X[2], U[2];
    const SolverKind solvers[2] = {SolverKind::Ipopt, SolverKind::Sqp};
    for (int i = 0; i < 2; ++i) {
      ControllerOptions options = s.controller;
      options.method = method;
      options.solver = solvers[i];
      auto controller = make_controller(s.problem, options);
      Vector u(1);
      step[i] = controller->step(s.x0, s.problem.us, u);
      controller->prediction(X[i], U[i]);
      ASSERT_EQ(step[i].status_word, "ok") << to_string(method) << "/" << to_string(solvers[i]);
      const double h = X[i].row(s.problem.N).squaredNorm();
      // Active at the first step (the unconstrained x_N lies farther out) and satisfied.
      EXPECT_GT(h, 0.01 - 1e-6);
      EXPECT_LT(h, 0.01 + 1e-7);
    }
    EXPECT_LT(test::scaled_difference(X[0], X[1]), 1e-6) << to_string(method);
    EXPECT_LT(test::scaled_difference(U[0], U[1]), 1e-6) << to_string(method);
  }
  // Without the terminal row the first prediction ends outside the disk.
  const Scenario free = parse_scenario(vdp_text("", ""), "free.toml");
  auto controller = make_controller(free.problem, free.controller);
  Vector u(1);
  ASSERT_EQ(controller->step(free.x0, free.problem.us, u).status_word, "ok");
  Matrix X, U;
  controller->prediction(X, U);
  EXPECT_GT(X.row(free.problem.N).squaredNorm(), 0.011);
}

TEST(NonlinearConstraints, ASoftRowEqualsTheHardRowWhenFeasibleAndYieldsWhenNot) {
  // Feasible: the exact L1 penalty (soft_l1 = 1e3 above the row's multiplier) gives the hard
  // row's closed loop.
  std::string soft_path = kActivePath;
  soft_path += "soft = true\n";
  const Scenario hard = parse_scenario(vdp_text("", kActivePath), "hard.toml");
  const Scenario soft = parse_scenario(vdp_text("", soft_path), "soft.toml");
  EXPECT_TRUE(soft.problem.path.is_soft(0));
  for (const Method method : {Method::MultipleShooting, Method::Collocation}) {
    for (const SolverKind solver : {SolverKind::Ipopt, SolverKind::Sqp}) {
      SCOPED_TRACE(std::string(to_string(method)) + "/" + to_string(solver));
      const ClosedLoopLog a = test::run_closed_loop(hard, method, solver, InitialGuess::Shift);
      const ClosedLoopLog b = test::run_closed_loop(soft, method, solver, InitialGuess::Shift);
      EXPECT_LT(test::scaled_difference(a.X, b.X), 1e-6);
      EXPECT_LT(test::scaled_difference(a.U, b.U), 1e-6);
    }
  }
  // Infeasible when hard (x2 <= 0.6 cannot be reached from x2 = 1 in one sample with |u| <= 1):
  // soft, every step is solved and the violation shrinks to zero.
  const char* tight = R"(
[constraints.path.x2_cap]
expr = "x2"
max = 0.6
soft = true
)";
  const Scenario yielding = parse_scenario(vdp_text("", tight), "yielding.toml");
  for (const Method method : {Method::MultipleShooting, Method::Collocation, Method::SuccessiveLinearization}) {
    for (const SolverKind solver : {SolverKind::Ipopt, method == Method::SuccessiveLinearization ? SolverKind::Qp
                                                                                                 : SolverKind::Sqp}) {
      SCOPED_TRACE(std::string(to_string(method)) + "/" + to_string(solver));
      const ClosedLoopLog log = test::run_closed_loop(yielding, method, solver, InitialGuess::Shift);
      for (int k = 0; k < log.steps(); ++k) ASSERT_EQ(log.status[k], "ok") << "step " << k;
      EXPECT_GT(log.X(1, 1), 0.6 + 0.1);  // the first samples violate it: no input can help
      EXPECT_LT(log.X.col(1).tail(20).maxCoeff(), 0.6 + 1e-6);
    }
  }
}

TEST(NonlinearConstraints, InfeasibleHardConstraintsFallBackWithinTheInputBounds) {
  // The same cap, hard: the first steps have no feasible plan. Every method x solver reports a
  // failure there and applies the fallback, a finite input inside its bounds; none throws.
  const char* tight = R"(
[constraints.path.x2_cap]
expr = "x2"
max = 0.6
)";
  const Scenario s = parse_scenario(vdp_text("", tight), "infeasible.toml");
  const std::pair<Method, SolverKind> runs[] = {
      {Method::MultipleShooting, SolverKind::Ipopt}, {Method::MultipleShooting, SolverKind::Sqp},
      {Method::Collocation, SolverKind::Ipopt},      {Method::Collocation, SolverKind::Sqp},
      {Method::SuccessiveLinearization, SolverKind::Qp}, {Method::SuccessiveLinearization, SolverKind::Ipopt}};
  for (const auto& [method, solver] : runs) {
    SCOPED_TRACE(std::string(to_string(method)) + "/" + to_string(solver));
    Scenario t = s;
    t.steps = 6;
    const ClosedLoopLog log = test::run_closed_loop(t, method, solver, InitialGuess::Shift);
    ASSERT_EQ(log.steps(), 6);
    EXPECT_NE(log.status[0], "ok");
    for (int k = 0; k < log.steps(); ++k) {
      ASSERT_TRUE(std::isfinite(log.U(k, 0)));
      EXPECT_GE(log.U(k, 0), -0.75);
      EXPECT_LE(log.U(k, 0), 1.0);
    }
  }
}

TEST(NonlinearConstraints, TheSqpTakesTheElasticStepOfAnInconsistentLinearization) {
  // A keep-out disk the unconstrained path runs into: linearized at the first step's reference
  // guess (the origin), the rows and the input bounds have no common point, so the first QP is
  // infeasible. Without elastic mode the SQP fails those steps; with it, it solves every one.
  const Scenario s = parse_scenario(vdp_text("", R"(
[constraints.path.keep_out]
expr = "(x1 + 0.45)^2 + (x2 - 0.6)^2"
min = 0.0225
)"),
                                    "keep_out.toml");
  for (const Method method : {Method::MultipleShooting, Method::Collocation}) {
    SCOPED_TRACE(to_string(method));
    Scenario rigid = s;
    rigid.controller.sqp.elastic_mode = false;
    rigid.controller.retry_from_rollout = false;  // the rollout guess would rescue the step: not what is tested
    const ClosedLoopLog without = test::run_closed_loop(rigid, method, SolverKind::Sqp, InitialGuess::Shift);
    EXPECT_EQ(without.status[0], "infeasible");
    const ClosedLoopLog with = test::run_closed_loop(s, method, SolverKind::Sqp, InitialGuess::Shift);
    for (int k = 0; k < with.steps(); ++k) ASSERT_EQ(with.status[k], "ok") << "step " << k;
    Vector y(1);
    for (int k = 0; k <= with.steps(); ++k) {
      ASSERT_TRUE(s.problem.path.function->eval(with.X.row(k).transpose(), Vector::Zero(1), y));
      EXPECT_GT(y[0], 0.0225 - 1e-6) << "state " << k;
    }
  }
}

TEST(NonlinearConstraints, ARowWithNoDerivativeAtTheOriginDoesNotBreakSuccessiveLinearizationsSetup) {
  // The quadruple tank with a row on its outflows (square roots of the levels): the QP structure
  // that successive linearization with IPOPT is set up from was linearized at x = 0, where the
  // row's Jacobian is infinite, and setup threw "C[0] has a non-finite entry" (found on a scenario
  // written after the feature). Now it is linearized at the reference, and a row that is not
  // finite at a point is left out of that step's QP, which is reported unusable.
  std::ifstream f(std::string(NMPC_SOURCE_DIR) + "/examples/quadruple_tank.toml");
  std::stringstream text;
  text << f.rdbuf() << R"(
[constraints.path.outflow]
expr = "q1 + q2"
max = 14.0
soft = true
)";
  Scenario s = parse_scenario(text.str(), "outflow.toml");
  s.steps = 10;
  for (const SolverKind solver : {SolverKind::Ipopt, SolverKind::Qp}) {
    const ClosedLoopLog log = test::run_closed_loop(s, Method::SuccessiveLinearization, solver, InitialGuess::Shift);
    ASSERT_EQ(log.steps(), 10) << to_string(solver);
    EXPECT_EQ(log.status[0], "ok") << to_string(solver);
  }
  // The row's linearization where it has no derivative (h1 = h2 = 0): no numbers in the QP.
  SuccessiveLinearization sl(s.problem, {});
  OcpQp qp(sl.dims());
  EXPECT_FALSE(sl.prepare(Vector::Zero(4), s.problem.us, qp));
  for (int k = 0; k <= s.problem.N; ++k) {
    EXPECT_TRUE(qp.C[k].allFinite()) << "stage " << k;
    EXPECT_TRUE(qp.D[k].allFinite()) << "stage " << k;
  }
}

TEST(NonlinearConstraints, BadConstraintTablesAreRefusedWithTheirKey) {
  const auto message = [](const std::string& tables) {
    try {
      parse_scenario(vdp_text("", tables), "bad.toml");
    } catch (const ScenarioError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message("[constraints.path.a]\nexpr = \"x1\"\n").find("constraints.path.a: needs min, max or both"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path.a]\nmin = 0\n").find("constraints.path.a.expr: missing required key"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path.a]\nexpr = \"x1\"\nmin = 1\nmax = 0\n").find("constraints.path.a.min: exceeds max"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path.a]\nexpr = \"x1\"\nmin = 0\nsofty = true\n").find("did you mean 'soft'"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path.a]\nexpr = \"x3 + 1\"\nmin = 0\n").find("constraints.path.a.expr"),
            std::string::npos);
  EXPECT_NE(message("[constraints.terminal.a]\nexpr = \"x1 + u\"\nmax = 0\n").find("terminal constraint depends on the state only"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path]\nexpr = \"x1\"\n").find("constraints.path.expr: must be a table"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path.\"a b\"]\nexpr = \"x1\"\nmin = 0\n").find("a constraint's name"),
            std::string::npos);
  EXPECT_NE(message("[constraints.path.a]\nexpr = \"x1\"\nmin = nan\n").find("is NaN"), std::string::npos);
}

}  // namespace
}  // namespace nmpc
