// Faults in the closed loop (issue 5): the model turning non-finite, the solver hitting its limits.
// The controller must never apply a non-finite or out-of-bounds input, must fall back to its
// previous plan (or the reference) clipped to the bounds, must say so in the status, and the run
// must go on.
#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "nmpc/report/metrics.hpp"
#include "nmpc/scenario/scenario.hpp"
#include "support/test_budget.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace nmpc {
namespace {

// Wraps a model and, while `fault` is set, makes every evaluation return NaN.
class FaultInjectingModel final : public Model {
 public:
  FaultInjectingModel(std::shared_ptr<const Model> inner, std::shared_ptr<std::atomic<bool>> fault)
      : Model(inner->info()), inner_(std::move(inner)), fault_(std::move(fault)) {}
  int nx() const override { return inner_->nx(); }
  int nu() const override { return inner_->nu(); }
  bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef y) const override {
    return poison(inner_->eval(x, u, y), y);
  }
  bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef y, MatrixRef J) const override {
    return poison(inner_->jacobian(x, u, y, J), y);
  }
  bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef l, MatrixRef H) const override {
    const bool ok = inner_->hessian(x, u, l, H);
    if (*fault_) H.setConstant(std::nan(""));
    return ok && !*fault_;
  }
  bool rk4(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef y) const override {
    return poison(inner_->rk4(x, u, h, M, y), y);
  }
  bool rk4_jacobian(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef y, MatrixRef J) const override {
    return poison(inner_->rk4_jacobian(x, u, h, M, y, J), y);
  }
  bool rk4_hessian(ConstVectorRef x, ConstVectorRef u, double h, int M, ConstVectorRef l, MatrixRef H) const override {
    const bool ok = inner_->rk4_hessian(x, u, h, M, l, H);
    if (*fault_) H.setConstant(std::nan(""));
    return ok && !*fault_;
  }
  std::unique_ptr<Model> clone() const override { return std::make_unique<FaultInjectingModel>(inner_, fault_); }

 private:
  bool poison(bool ok, VectorRef y) const {
    if (*fault_) y.setConstant(std::nan(""));
    return ok && !*fault_;
  }
  std::shared_ptr<const Model> inner_;
  std::shared_ptr<std::atomic<bool>> fault_;
};

Scenario vdp() { return load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/vdp.toml"); }

void expect_inputs_admissible(const OcpProblem& p, const ClosedLoopLog& log) {
  Vector u_prev = p.us;
  for (int k = 0; k < log.steps(); ++k) {
    for (Index i = 0; i < log.U.cols(); ++i) {
      const double u = log.U(k, i);
      ASSERT_TRUE(std::isfinite(u)) << "step " << k;
      EXPECT_GE(u, p.u_min[i] - 1e-9) << "step " << k;
      EXPECT_LE(u, p.u_max[i] + 1e-9) << "step " << k;
      EXPECT_GE(u - u_prev[i], p.du_min[i] - 1e-9) << "step " << k;
      EXPECT_LE(u - u_prev[i], p.du_max[i] + 1e-9) << "step " << k;
    }
    u_prev = log.U.row(k).transpose();
  }
}

class Faults : public ::testing::TestWithParam<Method> {};

TEST_P(Faults, NonFiniteModelFallsBackToThePreviousPlanShifted) {
  Scenario s = vdp();
  s.steps = 12;
  auto fault = std::make_shared<std::atomic<bool>>(false);
  const auto healthy = s.problem.model;
  OcpProblem faulty = s.problem;
  faulty.model = std::make_shared<FaultInjectingModel>(healthy, fault);
  ControllerOptions options = s.controller;
  options.method = GetParam();
  auto controller = make_controller(faulty, options);

  // Drive the loop by hand to switch the fault on for steps 4..6 and to compare with the plan.
  CvodesIntegrator plant(*healthy, s.plant);
  Vector x = s.x0, u(1), u_prev = s.problem.us, x_next(2);
  Matrix X_plan, U_plan;
  for (int k = 0; k < s.steps; ++k) {
    *fault = (k >= 4 && k <= 6);
    if (k == 4) controller->prediction(X_plan, U_plan);  // the last good plan, from step 3
    const ControlStep st = controller->step(x, u_prev, u);
    ASSERT_TRUE(u.allFinite());
    if (*fault) {
      EXPECT_TRUE(st.fallback) << "step " << k;
      EXPECT_NE(st.status_word, "ok") << "step " << k;
      // Step 4 applies the plan's input 1, step 5 its input 2, ... (clipped to the bounds).
      const double planned = U_plan(k - 3, 0);
      EXPECT_NEAR(u[0], std::clamp(planned, s.problem.u_min[0], s.problem.u_max[0]), 1e-12) << "step " << k;
    } else {
      EXPECT_EQ(st.status_word, "ok") << "step " << k;
      EXPECT_FALSE(st.fallback);
    }
    ASSERT_TRUE(plant.integrate(x, u, s.problem.Ts, x_next).ok);
    x = x_next;
    u_prev = u;
  }
  // After the fault the controller recovers and drives the state towards the origin.
  EXPECT_LT(x.norm(), 0.5);
}

TEST_P(Faults, NoPlanYetFallsBackToTheReferenceClippedToRateBounds) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/cstr.toml");
  auto fault = std::make_shared<std::atomic<bool>>(true);
  OcpProblem faulty = s.problem;
  faulty.model = std::make_shared<FaultInjectingModel>(s.problem.model, fault);
  ControllerOptions options = s.controller;
  options.method = GetParam();
  auto controller = make_controller(faulty, options);
  Vector u(2), u_prev(2);
  u_prev << 310.0, 0.1;  // the reference Tc = 300 is 10 K away: the rate bound allows 3 K
  const ControlStep st = controller->step(s.x0, u_prev, u);
  EXPECT_TRUE(st.fallback);
  EXPECT_NE(st.status_word, "ok");
  EXPECT_DOUBLE_EQ(u[0], 307.0);
  EXPECT_DOUBLE_EQ(u[1], 0.1);
}

TEST_P(Faults, IterationLimitIsReportedAndTheRunGoesOn) {
  Scenario s = vdp();
  s.steps = 10;
  ControllerOptions options = s.controller;
  options.method = GetParam();
  options.ipopt.max_iterations = 2;
  auto controller = make_controller(s.problem, options);
  CvodesIntegrator plant(*s.problem.model, s.plant);
  const ClosedLoopLog log = simulate_closed_loop(s.problem, *controller, plant, s.x0, s.steps);
  ASSERT_EQ(log.steps(), 10);
  int limited = 0;
  for (const auto& st : log.status) limited += st == "max_iterations";
  EXPECT_GT(limited, 0);
  EXPECT_EQ(compute_metrics(s.problem, log).failures, limited);
  expect_inputs_admissible(s.problem, log);
}

INSTANTIATE_TEST_SUITE_P(NlpMethods, Faults, ::testing::Values(Method::MultipleShooting, Method::Collocation),
                         [](const auto& param_info) {
                           return param_info.param == Method::MultipleShooting ? "ms" : "dc";
                         });

// Seeded random VdP initial states, many far outside what the input bound can recover from, in
// closed loop with every method x solver: no crash, no non-finite or inadmissible input, every
// failure reported and counted. Our solvers see 1000 states each; IPOPT, 100 times slower per
// step, 500 each (1000 over its two methods). On the states both see, our SQP must solve at least
// 99.5% of the steps that IPOPT solves, with either method (below).
TEST(MonteCarlo, RandomVanDerPolInitialStatesNeverCrashOrMislead) {
  Scenario s = vdp();
  s.steps = 3;
  struct Pair {
    Method method;
    SolverKind solver;
    int trials;
  };
  // Under the sanitizers a fraction of the trials (the first ones, the same states): there every
  // code path is what is tested; the 99.5% below is asserted on the full counts only.
  const bool full = test::test_fraction() == 1.0;
  const int ipopt_trials = test::scaled_count(500, 10), our_trials = test::scaled_count(1000, 20);
  const Pair pairs[] = {{Method::MultipleShooting, SolverKind::Ipopt, ipopt_trials},
                        {Method::Collocation, SolverKind::Ipopt, ipopt_trials},
                        {Method::MultipleShooting, SolverKind::Sqp, our_trials},
                        {Method::Collocation, SolverKind::Sqp, our_trials},
                        {Method::SuccessiveLinearization, SolverKind::Qp, our_trials}};
  // Per pair, per trial: each step's status word.
  std::map<std::pair<Method, SolverKind>, std::vector<std::vector<std::string>>> runs;
  for (const Pair& pair : pairs) {
    std::mt19937 rng(2026);  // the same states for every pair
    std::uniform_real_distribution<double> U(-6.0, 6.0);
    std::map<std::string, int> statuses;
    ControllerOptions options = s.controller;
    options.method = pair.method;
    options.solver = pair.solver;
    options.initial_guess = InitialGuess::Shift;
    options.ipopt.max_iterations = 30;  // hopeless states then fail fast; the statuses are what is tested
    CvodesIntegrator plant(*s.problem.model, s.plant);
    for (int trial = 0; trial < pair.trials; ++trial) {
      Vector x0(2);
      x0 << U(rng), U(rng);
      auto fresh = make_controller(s.problem, options);  // no warm start across trials
      const ClosedLoopLog log = simulate_closed_loop(s.problem, *fresh, plant, x0, s.steps);
      ASSERT_EQ(log.status.size(), static_cast<size_t>(log.steps()));
      expect_inputs_admissible(s.problem, log);
      for (const auto& st : log.status) {
        EXPECT_FALSE(st.empty());
        ++statuses[st];
      }
      runs[{pair.method, pair.solver}].push_back(log.status);
      EXPECT_EQ(compute_metrics(s.problem, log).failures,
                std::count_if(log.status.begin(), log.status.end(), [](const auto& st) { return st != "ok"; }));
      if (!log.termination.empty()) {
        EXPECT_LT(log.steps(), s.steps);
      }
    }
    std::printf("Monte Carlo %s/%s, %d runs of 3 steps:", to_string(pair.method), to_string(pair.solver),
                pair.trials);
    for (const auto& [st, n] : statuses) std::printf(" %s %d", st.c_str(), n);
    std::printf("\n");
    EXPECT_GT(statuses["ok"], 0);
  }
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    const auto& truth = runs[{method, SolverKind::Ipopt}];
    const auto& ours = runs[{method, SolverKind::Sqp}];
    ASSERT_LE(truth.size(), ours.size());
    int ipopt_ok = 0, both_ok = 0;
    for (std::size_t trial = 0; trial < truth.size(); ++trial) {
      // A closed loop ends early only on a plant failure; compare the steps both ran.
      const std::size_t steps = std::min(truth[trial].size(), ours[trial].size());
      for (std::size_t k = 0; k < steps; ++k) {
        if (truth[trial][k] != "ok") continue;
        ++ipopt_ok;
        if (ours[trial][k] == "ok") ++both_ok;
      }
    }
    std::printf("Monte Carlo %s: the SQP solves %d of the %d steps IPOPT solves (%.2f%%)\n", to_string(method), both_ok,
                ipopt_ok, 100.0 * both_ok / std::max(ipopt_ok, 1));
    EXPECT_GT(ipopt_ok, 0);
    // Issue 14's bar: 99.5%. Multiple shooting reached 98.6% (1209 of 1226) with the exact Hessian
    // alone: far starts (x2 near +-4.5), where one RK4 step of Ts = 0.25 is unstable in the fast
    // mode (h lambda near -5), stalled at a violation near 2.7 with steps cut to 1e-3. The restart
    // with the Gauss-Newton Hessian (SqpOptions::gauss_newton_restart) solves 12 of those 17.
    const double required = 0.995;
    if (full) {
      EXPECT_GE(both_ok, required * ipopt_ok) << to_string(method);
    }
  }
}

}  // namespace
}  // namespace nmpc

namespace nmpc {
namespace {

// The VdP with a state bound x1 >= -0.2 and an initial state x1 = -0.8 outside it: no input can
// bring x1 back within one sample, so every QP with hard bounds is infeasible.
Scenario vdp_outside_state_bound(bool soft) {
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/vdp.toml");
  s.steps = 30;
  s.x0 << -0.8, 1.0;
  s.problem.x_min << -0.2, -kInf;
  s.problem.soft_state_bounds = soft;
  s.controller.method = Method::SuccessiveLinearization;
  s.controller.solver = SolverKind::Qp;
  // Relinearize every stage: the shift rule reuses models linearized along the predicted
  // trajectory, which an infeasible start leaves far behind.
  s.controller.successive_linearization.update = LinearizationUpdate::Full;
  return s;
}

ClosedLoopLog run(const Scenario& s) {
  auto controller = make_controller(s.problem, s.controller);
  CvodesIntegrator plant(*s.problem.model, s.plant);
  return simulate_closed_loop(s.problem, *controller, plant, s.x0, s.steps);
}

TEST(Faults, InfeasibleQpIsReportedAndItsLeastViolationPlanApplied) {
  // Successive linearization's elastic QP (ControllerOptions::qp_elastic_fallback): the steps
  // whose QP is infeasible say so, and apply the plan that violates the bound least, which pushes
  // x1 up as hard as the input bound allows (what the soft bounds below do too).
  const Scenario s = vdp_outside_state_bound(false);
  const ClosedLoopLog log = run(s);
  ASSERT_EQ(log.steps(), 30);  // the run goes on
  EXPECT_EQ(log.status[0], "infeasible");
  EXPECT_NEAR(log.U(0, 0), s.problem.u_max[0], 1e-6);
  const ClosedLoopMetrics m = compute_metrics(s.problem, log);
  EXPECT_GT(m.failures, 0);
  EXPECT_EQ(m.failures, std::count_if(log.status.begin(), log.status.end(), [](const auto& st) { return st != "ok"; }));
  std::printf("[ elastic ] infeasible start, hard bound: %d failed steps, x1 at step 30 %.4f\n", m.failures, log.X(30, 0));
  for (Index k = 15; k <= 30; ++k) EXPECT_GE(log.X(k, 0), -0.2 - 1e-3) << "step " << k;  // back inside
  expect_inputs_admissible(s.problem, log);
}

TEST(Faults, InfeasibleQpWithoutTheElasticFallbackFallsBackToTheReference) {
  Scenario s = vdp_outside_state_bound(false);
  s.controller.qp_elastic_fallback = false;
  const ClosedLoopLog log = run(s);
  ASSERT_EQ(log.steps(), 30);
  EXPECT_EQ(log.status[0], "infeasible");
  EXPECT_EQ(log.U(0, 0), 0.0);  // no plan yet: the reference us = 0, inside the input bounds
  expect_inputs_admissible(s.problem, log);
}

TEST(Faults, SoftStateBoundsSteerAnInfeasibleStartBack) {
  const Scenario s = vdp_outside_state_bound(true);
  const ClosedLoopLog log = run(s);
  ASSERT_EQ(log.steps(), 30);
  for (const auto& st : log.status) EXPECT_EQ(st, "ok");
  // The controller pushes x1 up as hard as the input bound allows, then settles inside the bound.
  EXPECT_NEAR(log.U(0, 0), s.problem.u_max[0], 1e-6);
  for (Index k = 15; k <= 30; ++k) EXPECT_GE(log.X(k, 0), -0.2 - 1e-3) << "step " << k;
  expect_inputs_admissible(s.problem, log);
}

TEST(Faults, SoftBoundsRecoverTheHardSolutionWhenItIsFeasible) {
  // Feasible start: the exact (L1) penalty gives the same closed loop as hard bounds.
  Scenario hard = vdp_outside_state_bound(false), soft = vdp_outside_state_bound(true);
  hard.x0 << 0.0, 1.0;
  soft.x0 << 0.0, 1.0;
  hard.steps = soft.steps = 15;
  const ClosedLoopLog a = run(hard), b = run(soft);
  for (const auto& st : a.status) EXPECT_EQ(st, "ok");
  EXPECT_LT((a.U - b.U).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT(a.X.col(0).minCoeff(), -0.21);  // the bound is active (x1 rides along -0.2)
  EXPECT_LT(a.X.col(0).minCoeff(), -0.19);
}

// Multiple shooting and collocation, with IPOPT and with our SQP: the same soft bounds.
struct NlpRun {
  Method method;
  SolverKind solver;
};
constexpr NlpRun kNlpRuns[] = {{Method::MultipleShooting, SolverKind::Ipopt},
                               {Method::MultipleShooting, SolverKind::Sqp},
                               {Method::Collocation, SolverKind::Ipopt},
                               {Method::Collocation, SolverKind::Sqp}};

Scenario with(Scenario s, const NlpRun& r) {
  s.controller.method = r.method;
  s.controller.solver = r.solver;
  return s;
}

TEST(Faults, SoftStateBoundsSteerAnInfeasibleStartBackWithEveryNlpMethod) {
  std::vector<ClosedLoopLog> logs;
  for (const NlpRun& r : kNlpRuns) {
    const Scenario s = with(vdp_outside_state_bound(true), r);
    SCOPED_TRACE(std::string(to_string(r.method)) + "/" + to_string(r.solver));
    logs.push_back(run(s));
    const ClosedLoopLog& log = logs.back();
    ASSERT_EQ(log.steps(), 30);
    for (const auto& st : log.status) EXPECT_EQ(st, "ok");
    EXPECT_NEAR(log.U(0, 0), s.problem.u_max[0], 1e-6);
    for (Index k = 15; k <= 30; ++k) EXPECT_GE(log.X(k, 0), -0.2 - 1e-3) << "step " << k;
    expect_inputs_admissible(s.problem, log);
  }
  // The two solvers solve the same NLPs: the same closed loops.
  EXPECT_LT((logs[0].U - logs[1].U).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_LT((logs[2].U - logs[3].U).cwiseAbs().maxCoeff(), 1e-5);
}

// The first step's NLP has no feasible point. Its failure is reported either way; the input is
// the least-violation plan's (ControllerOptions::apply_least_violation: u_max, the input the soft
// bounds' closed loop above starts with too), or with that off the fallback's (no plan yet: the
// reference input 0).
TEST(Faults, HardStateBoundsFromAnInfeasibleStartFailWithEveryNlpMethod) {
  for (const NlpRun& r : kNlpRuns) {
    for (bool least_violation : {true, false}) {
      Scenario s = with(vdp_outside_state_bound(false), r);
      s.steps = 3;
      s.controller.apply_least_violation = least_violation;
      SCOPED_TRACE(std::string(to_string(r.method)) + "/" + to_string(r.solver) +
                   (least_violation ? " least violation" : " fallback"));
      const ClosedLoopLog log = run(s);
      ASSERT_EQ(log.steps(), 3);
      EXPECT_EQ(log.status[0], "infeasible");
      EXPECT_NEAR(log.U(0, 0), least_violation ? s.problem.u_max[0] : 0.0, 1e-6);
      expect_inputs_admissible(s.problem, log);
    }
  }
}

TEST(Faults, SoftBoundsRecoverTheHardClosedLoopWithEveryNlpMethod) {
  // From a feasible start, with x1 riding its bound -0.2: the hard-bound closed loop solved by
  // IPOPT (whose restoration phase copes with the plant drifting 1e-6 outside the bound) against
  // the soft-bound loops of both solvers.
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    Scenario hard = with(vdp_outside_state_bound(false), {method, SolverKind::Ipopt});
    hard.x0 << 0.0, 1.0;
    hard.steps = 15;
    const ClosedLoopLog reference = run(hard);
    for (const auto& st : reference.status) EXPECT_EQ(st, "ok");
    EXPECT_LT(reference.X.col(0).minCoeff(), -0.19);  // the bound is active
    for (SolverKind solver : {SolverKind::Ipopt, SolverKind::Sqp}) {
      Scenario soft = with(vdp_outside_state_bound(true), {method, solver});
      soft.x0 = hard.x0;
      soft.steps = hard.steps;
      const ClosedLoopLog log = run(soft);
      for (const auto& st : log.status) EXPECT_EQ(st, "ok");
      // Multiple shooting bounds x_1 onwards: the same loop to solver accuracy. Collocation also
      // bounds the first collocation point, Ts/9 after a measured x1 that is up to 1e-6 below
      // -0.2: hard bounds must pull it back within that instant, soft ones pay 1e3 per unit
      // instead, so the loops differ by a few 1e-5 (the single-NLP test in
      // test_sqp_vs_ipopt.cpp shows them equal to 1e-6 from a state inside the bound).
      const double agree = method == Method::MultipleShooting ? 1e-6 : 1e-4;
      EXPECT_LT((log.U - reference.U).cwiseAbs().maxCoeff(), agree) << to_string(method) << "/" << to_string(solver);
      EXPECT_GT(log.X.col(0).minCoeff(), -0.2 - 1e-5);
    }
  }
}

TEST(Faults, TimeBudgetStopsTheSolverWithAStatusThatSaysSo) {
  for (SolverKind solver : {SolverKind::Qp, SolverKind::Ipopt}) {
    // IPOPT on the chain of masses (22 ms per step here): on VdP (1.5 ms) a loaded machine saw
    // the CPU-time limit at only 1 of 10 steps, the kernel accounting CPU time in ticks.
    Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) +
                               (solver == SolverKind::Ipopt ? "/examples/chain_of_masses.toml" : "/examples/vdp.toml"));
    s.steps = 5;
    s.controller.method = Method::SuccessiveLinearization;
    s.controller.solver = solver;
    s.controller.qp.max_time_s = 1e-9;
    s.controller.ipopt.max_cpu_time = 1e-9;
    const ClosedLoopLog log = run(s);
    ASSERT_EQ(log.steps(), s.steps);
    if (solver == SolverKind::Qp) {
      for (const auto& st : log.status) EXPECT_EQ(st, "time_limit");
    } else {
      // IPOPT measures CPU time, which the kernel may account in whole scheduler ticks: a QP that
      // IPOPT solves within one tick can finish before any time is seen to pass. Such a step is
      // solved, not wrong; most steps see the limit.
      int limited = 0;
      for (const auto& st : log.status) {
        EXPECT_TRUE(st == "time_limit" || st == "ok") << st;
        limited += st == "time_limit" ? 1 : 0;
      }
      EXPECT_GE(limited, s.steps / 2) << "IPOPT stopped by its time limit at " << limited << " of " << s.steps;
    }
    expect_inputs_admissible(s.problem, log);
  }
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/vdp.toml");
    s.steps = 5;
    s.controller.method = method;
    s.controller.solver = SolverKind::Sqp;
    s.controller.sqp.max_time_s = 1e-9;  // the budget of the whole SQP solve, not of one QP
    const ClosedLoopLog log = run(s);
    ASSERT_EQ(log.steps(), 5);
    for (const auto& st : log.status) EXPECT_EQ(st, "time_limit") << to_string(method);
    expect_inputs_admissible(s.problem, log);
  }
}

}  // namespace
}  // namespace nmpc

namespace nmpc {
namespace {

// IPOPT stopped at its acceptable level (an unreachable tolerance, one acceptable iterate needed)
// is reported as such, not as a generic failure, and the controller falls back.
TEST(Faults, IpoptAcceptableIsAStatusOfItsOwn) {
  EXPECT_STREQ(to_string(SolveStatus::Acceptable), "acceptable");
  Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/vdp.toml");
  s.steps = 3;
  s.controller.method = Method::MultipleShooting;
  s.controller.solver = SolverKind::Ipopt;
  s.controller.ipopt.tolerance = 1e-30;
  s.controller.ipopt.acceptable_iterations = 1;
  auto controller = make_controller(s.problem, s.controller);
  Vector u(1);
  const ControlStep step = controller->step(s.x0, s.problem.us, u);
  EXPECT_EQ(step.status, SolveStatus::Acceptable);
  EXPECT_EQ(step.status_word, "acceptable");
  EXPECT_TRUE(step.fallback);
  EXPECT_TRUE(std::isfinite(u[0]));
  IpoptOptions bad;
  bad.acceptable_iterations = -1;
  EXPECT_NE(bad.validate().find("acceptable_iterations"), std::string::npos);
}

}  // namespace
}  // namespace nmpc
