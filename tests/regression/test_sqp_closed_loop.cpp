// Closed loops with our SQP (solver `sqp`) against independent truth: the authors' CasADi/IPOPT
// runs of the VdP (tests/data/reference, both initial guesses), and for the CSTR the setpoint,
// every bound, and agreement with our IPOPT closed loops of the same method to 1e-5, each column
// scaled by its largest magnitude. Every step must be solved.
#include "nmpc/report/metrics.hpp"
#include "nmpc/scenario/scenario.hpp"
#include "support/closed_loop_runs.hpp"
#include "support/reference_csv.hpp"
#include "support/tolerances.hpp"

#include <gtest/gtest.h>

#include <cstdio>

namespace nmpc {
namespace {

/// SQP against IPOPT closed loops of the CSTR (both converged to 1e-8 KKT tolerances).
constexpr double kSqpIpoptClosedLoop = 1e-5;

Scenario scenario(const std::string& file) { return test::load_example(file); }
using test::run_closed_loop;

struct VdpCase {
  Method method;
  InitialGuess guess;
  const char* reference;
};

class VdpSqp : public ::testing::TestWithParam<VdpCase> {};

TEST_P(VdpSqp, ClosedLoopEqualsTheAuthorsRun) {
  const VdpCase& c = GetParam();
  const Scenario s = scenario("vdp.toml");
  const ClosedLoopLog log = run_closed_loop(s, c.method, SolverKind::Sqp, c.guess);
  ASSERT_EQ(log.steps(), 40);
  ASSERT_TRUE(log.termination.empty()) << log.termination;
  for (const auto& st : log.status) EXPECT_EQ(st, "ok");
  for (int it : log.iterations) EXPECT_GE(it, 1);
  const test::CsvTable ref = test::read_csv(std::string(NMPC_TEST_DATA_DIR) + "/reference/" + c.reference);
  ASSERT_EQ(ref.rows, 41u);
  for (int i = 0; i < 2; ++i) {
    std::vector<double> ours(41);
    for (int k = 0; k <= 40; ++k) ours[k] = log.X(k, i);
    EXPECT_LT(test::scaled_max_difference(ref.numbers("x" + std::to_string(i + 1)), ours, 41),
              test::kReferenceClosedLoop)
        << "x" << i + 1;
  }
  std::vector<double> u(40);
  for (int k = 0; k < 40; ++k) u[k] = log.U(k, 0);
  EXPECT_LT(test::scaled_max_difference(ref.numbers("u1"), u, 40), test::kReferenceClosedLoop) << "u1";
}

INSTANTIATE_TEST_SUITE_P(
    MethodsAndGuesses, VdpSqp,
    ::testing::Values(VdpCase{Method::MultipleShooting, InitialGuess::Zeros, "vdp_ms.csv"},
                      VdpCase{Method::MultipleShooting, InitialGuess::Shift, "vdp_ms.csv"},
                      VdpCase{Method::Collocation, InitialGuess::Zeros, "vdp_dc.csv"},
                      VdpCase{Method::Collocation, InitialGuess::Shift, "vdp_dc.csv"}),
    [](const auto& param_info) {
      return std::string(param_info.param.method == Method::MultipleShooting ? "ms" : "dc") + "_" +
             to_string(param_info.param.guess);
    });

TEST(CstrSqp, ReachesTheSetpointWithinEveryBoundAndAgreesWithIpopt) {
  const Scenario s = scenario("cstr.toml");
  for (Method m : {Method::MultipleShooting, Method::Collocation}) {
    SCOPED_TRACE(to_string(m));
    const ClosedLoopLog log = run_closed_loop(s, m, SolverKind::Sqp, InitialGuess::Shift);
    ASSERT_EQ(log.steps(), 100);
    for (const auto& st : log.status) EXPECT_EQ(st, "ok");
    const Vector x_last = log.X.row(log.steps() - 1).transpose();
    for (int i = 0; i < 3; ++i)
      EXPECT_LT(std::abs(x_last[i] - s.problem.xs[i]) / std::abs(s.problem.xs[i]), test::kCstrSetpoint) << i;
    EXPECT_LT(compute_metrics(s.problem, log).max_constraint_violation, test::kBoundViolation);
    EXPECT_NEAR(log.U.col(1).minCoeff(), s.problem.u_min[1], 1e-6);  // F starts on its lower bound
    const ClosedLoopLog ipopt = run_closed_loop(s, m, SolverKind::Ipopt, InitialGuess::Shift);
    EXPECT_LT(test::scaled_difference(ipopt.U, log.U), kSqpIpoptClosedLoop);
    EXPECT_LT(test::scaled_difference(ipopt.X, log.X), kSqpIpoptClosedLoop);
  }
}

// Real-time iteration: one QP step per MPC step after a converged first step, in the closed loop's
// two phases (prepare after the input is applied, feedback at the measurement). It tracks the
// converged closed loop (same method, Hessian and shift guess) instead of reproducing it; with
// the exact Hessian a step is a Newton step and tracks closer than a Gauss-Newton one. The
// preparation linearizes at the predicted state, the feedback embeds the measured one. Measured
// here (largest scaled input difference, ms / dc): VdP exact 7.1e-4 / 7.1e-4; CSTR exact
// 1.5e-6 / 6.1e-9, Gauss-Newton (its scenario's choice) 1.2e-4 / 4.7e-7 (one-phase steps, which
// linearized at the measured state: CSTR 5.4e-7 and 5.1e-5 with ms). Issue 11 asks for 1e-3.
TEST(SqpRealTimeIteration, TracksTheConvergedClosedLoop) {
  struct Case {
    const char* file;
    SqpHessian hessian;
    double agree;
  };
  for (const Case& c : {Case{"vdp.toml", SqpHessian::Exact, 2e-3}, Case{"cstr.toml", SqpHessian::Exact, 5e-6},
                        Case{"cstr.toml", SqpHessian::GaussNewton, 4e-4}}) {
    Scenario converged_scenario = scenario(c.file);
    converged_scenario.controller.sqp.hessian = c.hessian;
    Scenario rti = converged_scenario;
    rti.controller.sqp.real_time_iteration = true;
    for (Method m : {Method::MultipleShooting, Method::Collocation}) {
      SCOPED_TRACE(std::string(c.file) + " " + to_string(m) + " " + to_string(c.hessian));
      const ClosedLoopLog log = run_closed_loop(rti, m, SolverKind::Sqp, InitialGuess::Shift);
      const ClosedLoopLog converged = run_closed_loop(converged_scenario, m, SolverKind::Sqp, InitialGuess::Shift);
      ASSERT_EQ(log.steps(), converged.steps());
      for (const auto& st : log.status) EXPECT_EQ(st, "ok");
      EXPECT_GT(log.iterations[0], 1) << "the first step converges";
      for (int k = 1; k < log.steps(); ++k) EXPECT_EQ(log.iterations[k], 1) << "step " << k;
      const double du = test::scaled_difference(converged.U, log.U), dx = test::scaled_difference(converged.X, log.X);
      std::printf("real-time iteration (prepare + feedback) %s %s %s: input %.2e, state %.2e from the converged loop\n",
                  c.file, to_string(m), to_string(c.hessian), du, dx);
      EXPECT_LT(du, c.agree);
      EXPECT_LT(dx, c.agree);
      EXPECT_LT(compute_metrics(rti.problem, log).max_constraint_violation, test::kBoundViolation);
    }
  }
}

}  // namespace
}  // namespace nmpc
