// The QP solver is an option ([qp] solver, [sqp.qp] solver): RiccatiIpm or CondensedIpm solve the
// same QPs, so a closed loop must not depend on the choice beyond the QPs' tolerances. Each
// scenario runs successive linearization (qp) and both NLP methods (sqp) with either solver; every
// step is solved by both, with inputs within 1e-6 (successive linearization) / 5e-8 (SQP) scaled. (The allocation tests of both kinds:
// tests/unit/nlp/test_sqp_solver.cpp and tests/unit/transcribe/test_successive_linearization.cpp.)
#include "nmpc/qp/qp_solver.hpp"
#include "nmpc/report/comparison_report.hpp"
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <random>
#include <string>

namespace nmpc {
namespace {

ClosedLoopLog run(const Scenario& s, Method method, QpSolverKind kind) {
  Scenario t = s;
  t.controller.qp_solver = kind;
  t.controller.sqp.qp_solver = kind;
  const SolverKind solver = method == Method::SuccessiveLinearization ? SolverKind::Qp : SolverKind::Sqp;
  return test::run_closed_loop(t, method, solver, t.controller.initial_guess);
}

RunRecord record(const ClosedLoopLog& log) {
  RunRecord r;
  r.log = log;
  return r;
}

TEST(QpSolverChoice, CondensedAndRiccatiGiveTheSameClosedLoops) {
  for (const char* file : {"vdp.toml", "cstr.toml", "vdp_keep_out.toml", "chain_of_masses.toml"}) {
    Scenario s = test::load_example(file);
    if (s.steps > 10 && std::string(file) == "chain_of_masses.toml") s.steps = 10;
    for (Method method : {Method::SuccessiveLinearization, Method::MultipleShooting, Method::Collocation}) {
      const std::string name = std::string(file) + " " + to_string(method);
      const ClosedLoopLog riccati = run(s, method, QpSolverKind::Riccati);
      const ClosedLoopLog condensed = run(s, method, QpSolverKind::Condensed);
      ASSERT_EQ(riccati.steps(), s.steps) << name;
      ASSERT_EQ(condensed.steps(), s.steps) << name;
      for (int k = 0; k < s.steps; ++k) {
        EXPECT_EQ(condensed.status[k], riccati.status[k]) << name << " step " << k;
      }
      const double diff = max_scaled_input_difference({record(riccati), record(condensed)});
      // Successive linearization's QPs are solved to 1e-8 ([qp] tolerance); the SQP stops at a
      // stationarity of 1e-8, so two of its solutions may differ by a few times that (measured,
      // with the condensed solver's active set, exact where the interior point stops at 1e-10:
      // 1.7e-8 at most, vdp_keep_out with collocation; 1.5e-9 with the interior point alone).
      EXPECT_LT(diff, method == Method::SuccessiveLinearization ? 1e-6 : 5e-8) << name;
      std::printf("%s: condensed vs riccati inputs within %.2e scaled\n", name.c_str(), diff);
    }
  }
}

// The real-time iteration with the condensed solver condenses its QP in the preparation phase and
// only the x0-dependent vectors in the feedback (CondensedIpm::prepare / solve_prepared): the
// closed loop must be the Riccati one's, whose feedback solves the whole QP.
TEST(QpSolverChoice, RealTimeIterationCondensedInThePreparationMatchesRiccati) {
  for (const char* file : {"vdp.toml", "cstr.toml", "vdp_keep_out.toml"}) {
    Scenario s = test::load_example(file);
    s.controller.sqp.real_time_iteration = true;
    s.controller.initial_guess = InitialGuess::Shift;
    for (Method method : {Method::MultipleShooting, Method::Collocation}) {
      const std::string name = std::string(file) + " " + to_string(method) + " rti";
      const ClosedLoopLog riccati = run(s, method, QpSolverKind::Riccati);
      const ClosedLoopLog condensed = run(s, method, QpSolverKind::Condensed);
      ASSERT_EQ(riccati.steps(), s.steps) << name;
      ASSERT_EQ(condensed.steps(), s.steps) << name;
      int ok = 0;
      for (int k = 0; k < s.steps; ++k) {
        EXPECT_EQ(condensed.status[k], riccati.status[k]) << name << " step " << k;
        ok += riccati.status[k] == "ok" ? 1 : 0;
      }
      EXPECT_EQ(ok, s.steps) << name;
      const double diff = max_scaled_input_difference({record(riccati), record(condensed)});
      // The real-time iteration's QP is solved to 1e-8 (SqpOptions::real_time_qp_tolerance):
      // measured 1.0e-7 at most (vdp_keep_out, multiple shooting), 1e-12 elsewhere.
      EXPECT_LT(diff, 1e-6) << name;
      std::printf("%s: condensed vs riccati inputs within %.2e scaled\n", name.c_str(), diff);
    }
  }
}

// Condensing an unstable linearization can leave a dense QP that the condensed interior point does
// not solve in its iteration cap, where the Riccati recursion does: the Monte Carlo VdP start 143
// (tests/regression/test_faults.cpp, x0 = (1.55, -5.09)) fails its first step with condensing
// alone. Auto, which condenses here (N nu = 10), falls back to the Riccati recursion on such a QP:
// its closed loop solves every step, as Riccati's does, with the same inputs up to the SQP's
// tolerance.
TEST(QpSolverChoice, AutoFallsBackToRiccatiWhereACondensedQpFails) {
  Scenario s = test::load_example("vdp.toml");
  s.steps = 3;
  s.controller.initial_guess = InitialGuess::Shift;
  std::mt19937 rng(2026);  // the Monte Carlo's draws, up to its trial 143
  std::uniform_real_distribution<double> U(-6.0, 6.0);
  for (int trial = 0; trial <= 143; ++trial) {
    const double x1 = U(rng), x2 = U(rng);
    s.x0 << x1, x2;
  }
  const ClosedLoopLog riccati = run(s, Method::MultipleShooting, QpSolverKind::Riccati);
  // The premise without the SQP's own rescue (the elastic QP, tried on a QP's numerical failure
  // since session 13, goes to the Riccati recursion and solves the step too).
  Scenario plain = s;
  plain.controller.sqp.elastic_mode = false;
  const ClosedLoopLog condensed = run(plain, Method::MultipleShooting, QpSolverKind::Condensed);
  const ClosedLoopLog automatic = run(s, Method::MultipleShooting, QpSolverKind::Auto);
  ASSERT_EQ(riccati.steps(), s.steps);
  ASSERT_EQ(automatic.steps(), s.steps);
  ASSERT_FALSE(condensed.status.empty());
  EXPECT_NE(condensed.status[0], "ok");  // the QP that needs the fallback is still there
  for (int k = 0; k < s.steps; ++k) {
    EXPECT_EQ(riccati.status[k], "ok") << "step " << k;
    EXPECT_EQ(automatic.status[k], "ok") << "step " << k;
  }
  const double diff = max_scaled_input_difference({record(riccati), record(automatic)});
  EXPECT_LT(diff, 1e-9);
  std::printf("far VdP start: auto vs riccati inputs within %.2e scaled; condensed alone: %s\n", diff,
              condensed.status[0].c_str());
}

// Auto decides at setup from the dense QP's size (x_0 fixed, sum of nu <= 30, or <= 80 with input
// boxes as its only rows); words are checked.
TEST(QpSolverChoice, AutoPicksBySizeAndWordsAreChecked) {
  auto chosen = [](Index N, Index nu, bool x0_fixed, bool state_bound = false) {
    OcpQpSolver solver(QpSolverKind::Auto);
    EXPECT_EQ(solver.kind(), QpSolverKind::Auto);
    OcpQpDims dims = OcpQpDims::uniform(N, 2, nu, x0_fixed);
    if (state_bound) dims.nbx[1] = 1;
    solver.setup(dims);
    // Auto's condensing keeps the Riccati recursion as its fallback; a chosen Riccati needs none.
    EXPECT_EQ(solver.riccati_fallback(), solver.kind() == QpSolverKind::Condensed);
    return solver.kind();
  };
  EXPECT_EQ(chosen(10, 1, true), QpSolverKind::Condensed);        // VdP
  EXPECT_EQ(chosen(15, 2, true, true), QpSolverKind::Condensed);  // the CSTR's 30
  EXPECT_EQ(chosen(40, 1, true), QpSolverKind::Condensed);        // the cart-pole's 40, input boxes only
  EXPECT_EQ(chosen(40, 1, true, true), QpSolverKind::Riccati);    // 40 with a state bound
  EXPECT_EQ(chosen(15, 3, true, true), QpSolverKind::Riccati);    // the chain of masses' 45, bounded
  EXPECT_EQ(chosen(40, 2, true), QpSolverKind::Condensed);        // 80, input boxes only
  EXPECT_EQ(chosen(41, 2, true), QpSolverKind::Riccati);          // 82
  EXPECT_EQ(chosen(10, 1, false), QpSolverKind::Riccati);         // x_0 free: no condensing
  EXPECT_EQ(parse_qp_solver("auto"), QpSolverKind::Auto);
  EXPECT_EQ(parse_qp_solver(to_string(QpSolverKind::Condensed)), QpSolverKind::Condensed);
  EXPECT_THROW(parse_qp_solver("dense"), SetupError);
  OcpQpSolver condensed(QpSolverKind::Condensed);
  condensed.setup(OcpQpDims::uniform(10, 2, 1, true));
  EXPECT_FALSE(condensed.riccati_fallback());  // condensing by request: no fallback
  EXPECT_THROW(condensed.setup(OcpQpDims::uniform(10, 2, 1, false)), SetupError);
}

// Past the small stages (nx > kAutoSmallStates) Auto also condenses where estimate_qp_work counts
// fewer operations for the condensed QP, measured in closed loop (docs/qp_kernels.md, "Auto by
// operation count"); at nx <= 6 the size rule alone decides, as it was measured there.
TEST(QpSolverChoice, PastTheSmallStagesAutoCondensesWhereTheOperationCountSaysSo) {
  auto stages = [](Index N, Index nx, Index nu, Index nbx, Index ng) {
    OcpQpDims dims = OcpQpDims::uniform(N, nx, nu, true);
    for (Index k = 1; k <= N; ++k) {
      dims.nbx[k] = nbx;
      dims.ng[k] = ng;
    }
    return dims;
  };
  auto chosen = [](const OcpQpDims& dims) {
    OcpQpSolver solver(QpSolverKind::Auto);
    solver.setup(dims);
    EXPECT_EQ(solver.riccati_fallback(), solver.kind() == QpSolverKind::Condensed);
    return solver.kind();
  };
  auto cheaper_condensed = [](const OcpQpDims& dims) {
    const QpWorkEstimate w = estimate_qp_work(dims);
    return w.condensed < w.riccati;
  };
  // The chain of masses with its soft wall: nx 21, 3 inputs and 4 slacks, 4 rows per stage; 105
  // and 210 dense variables, both faster condensed in closed loop.
  EXPECT_EQ(chosen(stages(15, 21, 7, 0, 4)), QpSolverKind::Condensed);
  EXPECT_EQ(chosen(stages(30, 21, 7, 0, 4)), QpSolverKind::Condensed);
  // Four carts on springs (nx 8, nu 2, one state bound): 30 and 60 dense variables.
  EXPECT_EQ(chosen(stages(15, 8, 2, 1, 0)), QpSolverKind::Condensed);
  EXPECT_EQ(chosen(stages(30, 8, 2, 1, 0)), QpSolverKind::Condensed);
  // A 3D quadrotor (nx 12, nu 4, three state bounds) at N 40: 160 dense variables, Riccati.
  EXPECT_EQ(chosen(stages(40, 12, 4, 3, 0)), QpSolverKind::Riccati);
  EXPECT_FALSE(cheaper_condensed(stages(40, 12, 4, 3, 0)));
  // Long horizons go to Riccati at any nx: the condensed work grows as N^3 nu^3, Riccati's as N.
  EXPECT_EQ(chosen(stages(200, 21, 3, 0, 0)), QpSolverKind::Riccati);
  const QpWorkEstimate n10 = estimate_qp_work(stages(10, 12, 2, 0, 0));
  const QpWorkEstimate n20 = estimate_qp_work(stages(20, 12, 2, 0, 0));
  EXPECT_NEAR(n20.riccati / n10.riccati, 21.0 / 11.0, 0.05);  // stages 0..N, the last without inputs
  EXPECT_GT(n20.condensed / n10.condensed, 2.5);
  // At nx <= 6 the size rule decides even where the count favours condensing (the planar
  // quadrotor: nx 6, 60 dense variables, a state bound).
  EXPECT_TRUE(cheaper_condensed(stages(30, 6, 2, 1, 0)));
  EXPECT_EQ(chosen(stages(30, 6, 2, 1, 0)), QpSolverKind::Riccati);
  // x_0 free: never condensed.
  OcpQpDims free_start = stages(15, 21, 7, 0, 4);
  free_start.x0_fixed = false;
  EXPECT_EQ(chosen(free_start), QpSolverKind::Riccati);
}

}  // namespace
}  // namespace nmpc
