// A setpoint change tracked by every method x solver (examples/cstr_setpoint_change.toml): the
// final state at the new steady state, our SQP on IPOPT's closed loop, the reference in the log
// and in summary.json, and the closed-loop cost measured against the moving reference.
#include "nmpc/report/metrics.hpp"
#include "nmpc/report/run_output.hpp"
#include "support/closed_loop_runs.hpp"
#include "support/tolerances.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <map>
#include <string>

namespace nmpc {
namespace {

struct Pair {
  Method method;
  SolverKind solver;
};

const Pair kPairs[] = {{Method::MultipleShooting, SolverKind::Ipopt}, {Method::MultipleShooting, SolverKind::Sqp},
                       {Method::Collocation, SolverKind::Ipopt},      {Method::Collocation, SolverKind::Sqp},
                       {Method::SuccessiveLinearization, SolverKind::Qp},
                       {Method::SuccessiveLinearization, SolverKind::Ipopt}};

TEST(ReferenceTracking, CstrSetpointChangeIsTrackedByEveryMethodAndSolver) {
  const Scenario s = test::load_example("cstr_setpoint_change.toml");
  Vector xs_new(3), us_new(2);
  s.problem.reference.evaluate(1e9, xs_new, us_new);
  std::map<Method, ClosedLoopLog> ipopt;
  for (const Pair& c : kPairs) {
    const ClosedLoopLog log = test::run_closed_loop(s, c.method, c.solver, s.controller.initial_guess);
    const std::string name = std::string(to_string(c.method)) + "/" + to_string(c.solver);
    ASSERT_EQ(log.steps(), s.steps) << name;
    const ClosedLoopMetrics m = compute_metrics(s.problem, log);
    EXPECT_EQ(m.failures, 0) << name;
    EXPECT_LT(m.max_constraint_violation, test::kBoundViolation) << name;
    // The final state at the new steady state, relative to it.
    const Vector x_final = log.X.bottomRows(1).transpose();
    EXPECT_LT((x_final - xs_new).cwiseQuotient(xs_new).cwiseAbs().maxCoeff(), test::kSetpointChange)
        << name << ": " << x_final.transpose();
    // The log holds the reference of each step's time: the old setpoint before t = 5, the new after.
    EXPECT_EQ(log.Xref.row(0), s.problem.xs.transpose()) << name;
    EXPECT_EQ(log.Xref.row(19), s.problem.xs.transpose()) << name;
    EXPECT_EQ(log.Xref.row(20), xs_new.transpose()) << name;
    EXPECT_EQ(log.Uref.row(20), us_new.transpose()) << name;
    // Preview: the controller moves the level before the change (h rises from t = 5 - N Ts on).
    EXPECT_GT(log.X(19, 2), s.problem.xs[2] + 0.01) << name;
    // The cost is the stage cost against the moving reference.
    double cost = 0.0;
    for (int k = 0; k < log.steps(); ++k)
      cost += s.problem.stage_cost(log.X.row(k).transpose(), log.U.row(k).transpose(), log.Xref.row(k).transpose(),
                                   log.Uref.row(k).transpose());
    EXPECT_EQ(m.closed_loop_cost, cost) << name;
    if (c.solver == SolverKind::Ipopt) ipopt[c.method] = log;
  }
  // Our SQP on IPOPT's closed loop, method by method (both converge to 1e-8 KKT residuals).
  for (const Method method : {Method::MultipleShooting, Method::Collocation}) {
    const ClosedLoopLog sqp = test::run_closed_loop(s, method, SolverKind::Sqp, s.controller.initial_guess);
    EXPECT_LT(test::scaled_difference(ipopt[method].X, sqp.X), test::kSqpVsIpopt) << to_string(method);
    EXPECT_LT(test::scaled_difference(ipopt[method].U, sqp.U), test::kSqpVsIpopt) << to_string(method);
  }
  // The QP solvers of successive linearization agree likewise.
  const ClosedLoopLog qp = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp,
                                                 s.controller.initial_guess);
  EXPECT_LT(test::scaled_difference(ipopt[Method::SuccessiveLinearization].U, qp.U), test::kSqpVsIpopt);
}

TEST(ReferenceTracking, SummaryCarriesTheReference) {
  Scenario s = test::load_example("cstr_setpoint_change.toml");
  s.steps = 24;
  const ClosedLoopLog log = test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp,
                                                  s.controller.initial_guess);
  const nlohmann::json j = nlohmann::json::parse(
      summary_json({"cstr_setpoint_change", "successive-linearization", "qp"}, s.problem, log,
                   compute_metrics(s.problem, log)));
  const nlohmann::json& ref = j.at("reference");
  EXPECT_EQ(ref.at("kind"), "changes");
  ASSERT_EQ(ref.at("xs").size(), 25u);
  ASSERT_EQ(ref.at("us").size(), 24u);
  EXPECT_EQ(ref.at("t")[20].get<double>(), 5.0);
  EXPECT_EQ(ref.at("xs")[20][2].get<double>(), 0.7);
  EXPECT_EQ(ref.at("us")[19][0].get<double>(), 300.0);
  // A constant reference is written once.
  const Scenario c = test::load_example("cstr.toml");
  const ClosedLoopLog clog = test::run_closed_loop(c, Method::SuccessiveLinearization, SolverKind::Qp,
                                                   c.controller.initial_guess);
  const nlohmann::json cj =
      nlohmann::json::parse(summary_json({"cstr", "successive-linearization", "qp"}, c.problem, clog,
                                         compute_metrics(c.problem, clog)));
  EXPECT_EQ(cj.at("reference").at("kind"), "constant");
  EXPECT_EQ(cj.at("reference").at("xs")[2].get<double>(), 0.659);
}

}  // namespace
}  // namespace nmpc
