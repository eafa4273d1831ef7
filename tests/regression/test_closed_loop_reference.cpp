// The closed loops of issue 2 against independent truth: the authors' CasADi runs of the VdP
// (tests/data/reference) and, for the CSTR, the setpoint, the bounds and the two methods' agreement.
#include "nmpc/report/metrics.hpp"
#include "nmpc/scenario/scenario.hpp"
#include "support/closed_loop_runs.hpp"
#include "support/reference_csv.hpp"
#include "support/tolerances.hpp"

#include <gtest/gtest.h>

namespace nmpc {
namespace {

using test::load_example;
using test::scaled_difference;

ClosedLoopLog run(const Scenario& s, Method method, InitialGuess guess) {
  return test::run_closed_loop(s, method, SolverKind::Ipopt, guess);
}

struct VdpCase {
  Method method;
  InitialGuess guess;
  const char* reference;
};

class VdpReference : public ::testing::TestWithParam<VdpCase> {};

TEST_P(VdpReference, ClosedLoopEqualsTheAuthorsCasadiRun) {
  const VdpCase& c = GetParam();
  const Scenario s = load_example("vdp.toml");
  const ClosedLoopLog log = run(s, c.method, c.guess);
  ASSERT_EQ(log.steps(), 40);
  ASSERT_TRUE(log.termination.empty()) << log.termination;
  for (const auto& st : log.status) EXPECT_EQ(st, "ok");

  const test::CsvTable ref = test::read_csv(std::string(NMPC_TEST_DATA_DIR) + "/reference/" + c.reference);
  ASSERT_EQ(ref.rows, 41u);  // 40 steps and the final state
  for (int i = 0; i < 2; ++i) {
    const std::vector<double> rx = ref.numbers("x" + std::to_string(i + 1));
    std::vector<double> ours(log.X.rows());
    for (Index k = 0; k < log.X.rows(); ++k) ours[k] = log.X(k, i);
    EXPECT_LT(test::scaled_max_difference(rx, ours, 41), test::kReferenceClosedLoop) << "x" << i + 1;
  }
  const std::vector<double> ru = ref.numbers("u1");
  ASSERT_EQ(ru.size(), 40u);
  std::vector<double> ours(40);
  for (int k = 0; k < 40; ++k) ours[k] = log.U(k, 0);
  EXPECT_LT(test::scaled_max_difference(ru, ours, 40), test::kReferenceClosedLoop) << "u1";
}

INSTANTIATE_TEST_SUITE_P(
    MethodsAndGuesses, VdpReference,
    ::testing::Values(VdpCase{Method::MultipleShooting, InitialGuess::Zeros, "vdp_ms.csv"},
                      VdpCase{Method::MultipleShooting, InitialGuess::Shift, "vdp_ms.csv"},
                      VdpCase{Method::Collocation, InitialGuess::Zeros, "vdp_dc.csv"},
                      VdpCase{Method::Collocation, InitialGuess::Shift, "vdp_dc.csv"}),
    [](const auto& param_info) {
      return std::string(param_info.param.method == Method::MultipleShooting ? "ms" : "dc") + "_" +
             to_string(param_info.param.guess);
    });

TEST(CstrClosedLoop, BothMethodsReachTheSetpointWithinBoundsAndAgree) {
  const Scenario s = load_example("cstr.toml");
  std::vector<ClosedLoopLog> logs;
  for (Method m : {Method::MultipleShooting, Method::Collocation}) {
    logs.push_back(run(s, m, InitialGuess::Shift));
    const ClosedLoopLog& log = logs.back();
    ASSERT_EQ(log.steps(), 100);
    for (const auto& st : log.status) EXPECT_EQ(st, "ok");
    const Vector x_last = log.X.row(log.steps() - 1).transpose();
    for (int i = 0; i < 3; ++i)
      EXPECT_LT(std::abs(x_last[i] - s.problem.xs[i]) / std::abs(s.problem.xs[i]), test::kCstrSetpoint)
          << to_string(m) << " state " << i;
    const ClosedLoopMetrics metrics = compute_metrics(s.problem, log);
    EXPECT_LT(metrics.max_constraint_violation, test::kBoundViolation) << to_string(m);
    // The bounds are active on the way (the run is not trivially inside them).
    EXPECT_NEAR(log.U.col(1).minCoeff(), s.problem.u_min[1], 1e-6);  // F starts on its lower bound
  }
  for (int i = 0; i < 3; ++i) {
    const double scale = logs[0].X.col(i).cwiseAbs().maxCoeff();
    EXPECT_LT((logs[0].X.col(i) - logs[1].X.col(i)).cwiseAbs().maxCoeff() / scale, test::kCstrMethodsAgree);
  }
  for (int i = 0; i < 2; ++i) {
    const double scale = logs[0].U.col(i).cwiseAbs().maxCoeff();
    EXPECT_LT((logs[0].U.col(i) - logs[1].U.col(i)).cwiseAbs().maxCoeff() / scale, test::kCstrMethodsAgree);
  }
}

TEST(CstrClosedLoop, ReferenceGuessAndShiftGiveTheSameClosedLoop) {
  Scenario s = load_example("cstr.toml");
  s.steps = 20;
  const ClosedLoopLog a = run(s, Method::MultipleShooting, InitialGuess::Reference);
  const ClosedLoopLog b = run(s, Method::MultipleShooting, InitialGuess::Shift);
  for (int i = 0; i < 2; ++i) {
    const double scale = a.U.col(i).cwiseAbs().maxCoeff();
    EXPECT_LT((a.U.col(i) - b.U.col(i)).cwiseAbs().maxCoeff() / scale, 1e-6);
  }
}

}  // namespace
}  // namespace nmpc

namespace nmpc {
namespace {

Scenario with_update(const std::string& file, LinearizationUpdate update) {
  Scenario s = test::load_example(file);
  s.controller.successive_linearization.update = update;
  return s;
}

ClosedLoopLog run_sl(const Scenario& s, SolverKind solver) {
  return test::run_closed_loop(s, Method::SuccessiveLinearization, solver, s.controller.initial_guess);
}

struct SlCase {
  LinearizationUpdate update;
  SolverKind solver;
  const char* reference;
};

class VdpSuccessiveLinearization : public ::testing::TestWithParam<SlCase> {};

TEST_P(VdpSuccessiveLinearization, ClosedLoopEqualsTheAuthorsRun) {
  const SlCase& c = GetParam();
  const Scenario s = with_update("vdp.toml", c.update);
  const ClosedLoopLog log = run_sl(s, c.solver);
  ASSERT_EQ(log.steps(), 40);
  for (const auto& st : log.status) EXPECT_EQ(st, "ok");
  const test::CsvTable ref = test::read_csv(std::string(NMPC_TEST_DATA_DIR) + "/reference/" + c.reference);
  for (int i = 0; i < 2; ++i) {
    std::vector<double> ours(41);
    for (int k = 0; k <= 40; ++k) ours[k] = log.X(k, i);
    EXPECT_LT(test::scaled_max_difference(ref.numbers("x" + std::to_string(i + 1)), ours, 41),
              test::kReferenceClosedLoop);
  }
  std::vector<double> u(40);
  for (int k = 0; k < 40; ++k) u[k] = log.U(k, 0);
  EXPECT_LT(test::scaled_max_difference(ref.numbers("u1"), u, 40), test::kReferenceClosedLoop);
}

INSTANTIATE_TEST_SUITE_P(
    UpdatesAndSolvers, VdpSuccessiveLinearization,
    ::testing::Values(SlCase{LinearizationUpdate::Shift, SolverKind::Qp, "vdp_ltv_shift.csv"},
                      SlCase{LinearizationUpdate::Full, SolverKind::Qp, "vdp_ltv_full.csv"},
                      SlCase{LinearizationUpdate::Shift, SolverKind::Ipopt, "vdp_ltv_shift_ipopt.csv"},
                      SlCase{LinearizationUpdate::Full, SolverKind::Ipopt, "vdp_ltv_full_ipopt.csv"}),
    [](const auto& param_info) {
      return std::string(to_string(param_info.param.update)) + "_" + to_string(param_info.param.solver);
    });

// Our QP solver and IPOPT on the same QPs: the closed loops agree to 1e-6, scaled.
TEST(SuccessiveLinearization, QpAndIpoptAgreeOnBothScenarios) {
  for (const char* file : {"vdp.toml", "cstr.toml"}) {
    Scenario s = test::load_example(file);
    if (std::string(file) == "cstr.toml") s.steps = 40;
    const ClosedLoopLog a = run_sl(s, SolverKind::Qp), b = run_sl(s, SolverKind::Ipopt);
    EXPECT_LT(scaled_difference(a.U, b.U), 1e-6) << file;
    EXPECT_LT(scaled_difference(a.X, b.X), 1e-6) << file;
  }
}

TEST(SuccessiveLinearization, CstrFullReachesTheSetpointWithinEveryBound) {
  const Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/cstr.toml");
  ASSERT_EQ(s.controller.successive_linearization.update, LinearizationUpdate::Full);
  const ClosedLoopLog log = run_sl(s, SolverKind::Qp);
  ASSERT_EQ(log.steps(), 100);
  for (const auto& st : log.status) EXPECT_EQ(st, "ok");
  const Vector x_last = log.X.row(log.steps() - 1).transpose();
  for (int i = 0; i < 3; ++i)
    EXPECT_LT(std::abs(x_last[i] - s.problem.xs[i]) / std::abs(s.problem.xs[i]), test::kCstrSetpoint);
  EXPECT_LT(compute_metrics(s.problem, log).max_constraint_violation, test::kBoundViolation);
}

}  // namespace
}  // namespace nmpc
