// SqpSolver and the SQP controller: options, the eigenvalue clipping, convergence to the NLP's KKT
// tolerances (checked independently of the solver's own residuals, from the NlpProblem interface),
// both Hessian options and both globalizations, the multiplier shift, the allocation-free solve
// and controller step, and the failure paths (MaxIterations, EvaluationFailed, Infeasible) with
// the controller's fallback.
#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/nlp/ipopt_solver.hpp"
#include "nmpc/nlp/sqp_solver.hpp"
#include "nmpc/scenario/scenario.hpp"
#include "support/no_alloc_guard.hpp"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/QR>

#include <algorithm>
#include <functional>
#include <memory>
#include <random>

namespace nmpc {
namespace {

Scenario scenario(const std::string& file) {
  return load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/" + file);
}

enum class Kind { Ms, DcMesh, DcQuadrature };

std::unique_ptr<Transcription> transcription(const Scenario& s, Kind kind) {
  if (kind == Kind::Ms) return std::make_unique<MultipleShooting>(s.problem, s.controller.multiple_shooting);
  DirectCollocationOptions o = s.controller.collocation;
  o.cost = kind == Kind::DcMesh ? CollocationCost::MeshPoints : CollocationCost::Quadrature;
  return std::make_unique<DirectCollocation>(s.problem, o);
}

const char* name(Kind kind) {
  return kind == Kind::Ms ? "ms" : (kind == Kind::DcMesh ? "dc-mesh" : "dc-quadrature");
}

struct Kkt {
  double stationarity = 0, equality = 0, inequality = 0, complementarity = 0;
};

// The NLP's KKT residuals at (w, lambda, z), from the NlpProblem interface alone (L = f +
// lambda'g + z'w; x_0 is fixed and its stationarity rows are excluded).
Kkt independent_kkt(NlpProblem& nlp, Index nx, const Vector& w, const Vector& lambda, const Vector& z) {
  Kkt k;
  Vector grad(nlp.num_variables()), g(nlp.num_constraints()), jac(nlp.jacobian_pattern().nnz());
  EXPECT_TRUE(nlp.eval_gradient(w, grad));
  EXPECT_TRUE(nlp.eval_constraints(w, g));
  EXPECT_TRUE(nlp.eval_jacobian(w, jac));
  Vector s = grad + z;
  const SparsityPattern& jp = nlp.jacobian_pattern();
  for (Index i = 0; i < jp.nnz(); ++i) s[jp.cols[i]] += jac[i] * lambda[jp.rows[i]];
  k.stationarity = s.tail(s.size() - nx).cwiseAbs().maxCoeff();
  auto side = [](double m, double v, double lb, double ub) {
    if (m > 0) return std::isfinite(ub) ? m * std::abs(ub - v) : m;
    if (m < 0) return std::isfinite(lb) ? -m * std::abs(v - lb) : -m;
    return 0.0;
  };
  for (Index i = 0; i < g.size(); ++i) {
    const double lb = nlp.constraint_lower()[i], ub = nlp.constraint_upper()[i];
    if (lb == ub) {
      k.equality = std::max(k.equality, std::abs(g[i] - lb));
    } else {
      k.inequality = std::max({k.inequality, lb - g[i], g[i] - ub});
      k.complementarity = std::max(k.complementarity, side(lambda[i], g[i], lb, ub));
    }
  }
  for (Index j = 0; j < w.size(); ++j) {
    const double lb = nlp.variable_lower()[j], ub = nlp.variable_upper()[j];
    k.inequality = std::max({k.inequality, lb - w[j], w[j] - ub});
    if (j >= nx) k.complementarity = std::max(k.complementarity, side(z[j], w[j], lb, ub));
  }
  return k;
}

TEST(SqpOptions, DefaultsAreValidAndEveryBadFieldIsNamed) {
  EXPECT_EQ(SqpOptions{}.validate(), "");
  const std::vector<std::pair<std::string, std::function<void(SqpOptions&)>>> cases = {
      {"tol_stationarity", [](SqpOptions& o) { o.tol_stationarity = 0.0; }},
      {"tol_equality", [](SqpOptions& o) { o.tol_equality = -1.0; }},
      {"tol_inequality", [](SqpOptions& o) { o.tol_inequality = kInf; }},
      {"tol_complementarity", [](SqpOptions& o) { o.tol_complementarity = std::nan(""); }},
      {"max_iterations", [](SqpOptions& o) { o.max_iterations = 0; }},
      {"max_time_s", [](SqpOptions& o) { o.max_time_s = 0.0; }},
      {"min_eigenvalue", [](SqpOptions& o) { o.min_eigenvalue = 0.0; }},
      {"armijo", [](SqpOptions& o) { o.armijo = 0.5; }},
      {"backtracking", [](SqpOptions& o) { o.backtracking = 1.0; }},
      {"min_step", [](SqpOptions& o) { o.min_step = 0.0; }},
      {"penalty_margin", [](SqpOptions& o) { o.penalty_margin = -0.1; }},
      {"filter_gamma_theta", [](SqpOptions& o) { o.filter_gamma_theta = 1.0; }},
      {"filter_gamma_f", [](SqpOptions& o) { o.filter_gamma_f = 0.0; }},
      {"filter_delta", [](SqpOptions& o) { o.filter_delta = -1.0; }},
      {"filter_s_theta", [](SqpOptions& o) { o.filter_s_theta = 1.0; }},
      {"filter_s_f", [](SqpOptions& o) { o.filter_s_f = 0.5; }},
      {"filter_theta_max", [](SqpOptions& o) { o.filter_theta_max = 0.0; }},
      {"filter_theta_min", [](SqpOptions& o) { o.filter_theta_min = 1e5; }},
      {"watchdog_trigger", [](SqpOptions& o) { o.watchdog_trigger = -1; }},
      {"watchdog_iterations", [](SqpOptions& o) { o.watchdog_iterations = 0; }},
      {"max_soc", [](SqpOptions& o) { o.max_soc = -1; }},
      {"soc_decrease", [](SqpOptions& o) { o.soc_decrease = 1.0; }},
      {"min_eigenvalue_relative", [](SqpOptions& o) { o.min_eigenvalue_relative = -1e-8; }},
      {"infeasibility_reduction", [](SqpOptions& o) { o.infeasibility_reduction = 1.0; }},
      {"qp: RiccatiIpmOptions: warm_start_restart_after", [](SqpOptions& o) { o.qp.warm_start_restart_after = -1; }},
      {"qp: RiccatiIpmOptions: step_fraction", [](SqpOptions& o) { o.qp.step_fraction = 1.0; }},
      // QPs looser than the SQP: it would stall above its tolerance.
      {"qp.tol_stationarity (1e-06) must not exceed tol_stationarity (1e-08)",
       [](SqpOptions& o) { o.qp.tol_stationarity = 1e-6; }},
      {"qp.tol_complementarity (1e-10) must not exceed tol_complementarity (1e-11)",
       [](SqpOptions& o) { o.tol_complementarity = 1e-11; }},
  };
  for (const auto& [field, spoil] : cases) {
    SqpOptions o;
    spoil(o);
    EXPECT_NE(o.validate().find(field), std::string::npos) << field << ": " << o.validate();
  }
  const Scenario s = scenario("vdp.toml");
  MultipleShooting ms(s.problem, {});
  SqpOptions bad;
  bad.armijo = 2.0;
  EXPECT_THROW(SqpSolver(ms, bad), SetupError);
  EXPECT_EQ(parse_sqp_hessian("gauss-newton"), SqpHessian::GaussNewton);
  EXPECT_STREQ(to_string(parse_sqp_hessian("exact")), "exact");
  EXPECT_EQ(parse_sqp_globalization("full-step"), SqpGlobalization::FullStep);
  EXPECT_STREQ(to_string(SqpGlobalization::MeritLineSearch), "merit-line-search");
  EXPECT_THROW(parse_sqp_hessian("bfgs"), SetupError);
  EXPECT_EQ(parse_sqp_globalization("filter-line-search"), SqpGlobalization::FilterLineSearch);
  EXPECT_STREQ(to_string(SqpGlobalization::FullStep), "full-step");
  EXPECT_EQ(SqpOptions{}.globalization, SqpGlobalization::FilterLineSearch);
  EXPECT_THROW(parse_sqp_globalization("filter"), SetupError);
}

TEST(SqpClipEigenvalues, RaisesExactlyTheEigenvaluesBelowTheFloor) {
  std::mt19937 rng(7);
  std::normal_distribution<double> normal;
  for (int n : {1, 2, 3, 5, 8}) {
    Matrix A(n, n);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) A(i, j) = normal(rng);
    Matrix H = A + A.transpose();
    const double floor = 0.1;
    Eigen::SelfAdjointEigenSolver<Matrix> before(H);
    Matrix V(n, n), work(n, n), clipped = H;
    detail::clip_eigenvalues(clipped, floor, V, work);
    Eigen::SelfAdjointEigenSolver<Matrix> after(clipped);
    const Vector expected = before.eigenvalues().cwiseMax(floor);
    EXPECT_LT((after.eigenvalues() - expected).cwiseAbs().maxCoeff(), 1e-12 * H.norm()) << "n = " << n;
    // The eigenvectors of the eigenvalues above the floor are kept: H and its clipped version
    // act the same on them.
    for (int j = 0; j < n; ++j) {
      if (before.eigenvalues()[j] <= floor) continue;
      const Vector v = before.eigenvectors().col(j);
      EXPECT_LT((clipped * v - H * v).norm(), 1e-12 * H.norm()) << "n = " << n;
    }
  }
}

TEST(SqpClipEigenvalues, RaisesTheEigenvaluesBelowTheFloorToAFractionOfTheBlocksScale) {
  // H = V diag(-50, 1e-12, 3, 200) V' with a random orthogonal V: the two eigenvalues below the
  // floor become max(floor, 1e-3 x 200) = 0.2, the others stay.
  std::mt19937 rng(11);
  std::normal_distribution<double> normal;
  Matrix A(4, 4);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) A(i, j) = normal(rng);
  const Eigen::HouseholderQR<Matrix> qr(A);
  const Matrix V0 = qr.householderQ();
  const Vector d = (Vector(4) << -50.0, 1e-12, 3.0, 200.0).finished();
  Matrix H = V0 * d.asDiagonal() * V0.transpose();
  Matrix V(4, 4), work(4, 4);
  detail::clip_eigenvalues(H, 1e-8, V, work, 1e-3);
  const Vector expected = (Vector(4) << 0.2, 0.2, 3.0, 200.0).finished();
  Eigen::SelfAdjointEigenSolver<Matrix> after(H);
  EXPECT_LT((after.eigenvalues() - expected).cwiseAbs().maxCoeff(), 1e-10);
  // The eigenvectors of the kept eigenvalues are kept.
  for (int j = 2; j < 4; ++j) EXPECT_LT((H * V0.col(j) - d[j] * V0.col(j)).norm(), 1e-10);
  // relative = 0: the absolute floor.
  H = V0 * d.asDiagonal() * V0.transpose();
  detail::clip_eigenvalues(H, 1e-8, V, work, 0.0);
  EXPECT_NEAR(Eigen::SelfAdjointEigenSolver<Matrix>(H).eigenvalues()[0], 1e-8, 1e-10);
}

class SqpConvergence : public ::testing::TestWithParam<std::tuple<const char*, Kind, SqpHessian>> {};

TEST_P(SqpConvergence, ReachesTheKktTolerancesOfTheNlp) {
  const auto& [file, kind, hessian] = GetParam();
  const Scenario s = scenario(file);
  std::unique_ptr<Transcription> nlp = transcription(s, kind);
  SqpOptions options;
  options.hessian = hessian;
  SqpSolver sqp(*nlp, options);
  nlp->set_initial_state(s.x0, s.problem.us);
  Vector w, lambda, z;
  nlp->initial_guess(s.controller.initial_guess, nullptr, w);
  const SqpResult r = sqp.solve(w, lambda, z);
  ASSERT_EQ(r.status, SolveStatus::Solved) << r.message;
  EXPECT_GT(r.iterations, 1);  // the scenario's guess is not the solution
  // The QPs' iterations are summed (the condensed active set may solve a QP with no change:
  // its unconstrained minimum is feasible; measured VdP Gauss-Newton ms: 4 changes over 9 QPs).
  EXPECT_GT(r.qp_iterations, 0);
  const Kkt k = independent_kkt(*nlp, nlp->nx(), w, lambda, z);
  // Recomputed from scratch: the same sums, so rounding differs at 1e-15 at most.
  const double slack = 1e-12;
  EXPECT_LE(k.stationarity, options.tol_stationarity + slack);
  EXPECT_LE(k.equality, options.tol_equality + slack);
  EXPECT_LE(k.inequality, options.tol_inequality + slack);
  EXPECT_LE(k.complementarity, options.tol_complementarity + slack);
  EXPECT_NEAR(k.stationarity, r.res_stationarity, slack);
  EXPECT_NEAR(k.equality, r.res_equality, slack);
  double f = 0.0;
  ASSERT_TRUE(nlp->eval_objective(w, f));
  EXPECT_DOUBLE_EQ(f, r.objective);
  // The violation at the guess and at the solution (the controller's test of a timed-out iterate).
  EXPECT_GT(r.initial_violation, 0.0);
  EXPECT_LE(r.violation, static_cast<double>(nlp->num_constraints() + nlp->num_variables()) *
                             std::max(options.tol_equality, options.tol_inequality));
  // A solved point is recognized as one: no further iteration.
  const SqpResult again = sqp.solve(w, lambda, z);
  EXPECT_EQ(again.status, SolveStatus::Solved);
  EXPECT_EQ(again.iterations, 0);
}

INSTANTIATE_TEST_SUITE_P(
    ScenariosMethodsHessians, SqpConvergence,
    ::testing::Combine(::testing::Values("vdp.toml", "cstr.toml"),
                       ::testing::Values(Kind::Ms, Kind::DcMesh, Kind::DcQuadrature),
                       ::testing::Values(SqpHessian::Exact, SqpHessian::GaussNewton)),
    [](const auto& param_info) {
      const std::string file = std::get<0>(param_info.param);
      std::string n = file.substr(0, file.find('.')) + "_" + name(std::get<1>(param_info.param)) + "_" +
                      to_string(std::get<2>(param_info.param));
      std::replace(n.begin(), n.end(), '-', '_');
      return n;
    });

TEST(SqpSolver, FullStepConvergesFromTheReferenceGuess) {
  const Scenario s = scenario("vdp.toml");
  for (Kind kind : {Kind::Ms, Kind::DcMesh}) {
    std::unique_ptr<Transcription> nlp = transcription(s, kind);
    SqpOptions options;
    options.globalization = SqpGlobalization::FullStep;
    SqpSolver sqp(*nlp, options);
    nlp->set_initial_state(s.x0, s.problem.us);
    Vector w, lambda, z;
    nlp->initial_guess(InitialGuess::Reference, nullptr, w);
    const SqpResult r = sqp.solve(w, lambda, z);
    EXPECT_EQ(r.status, SolveStatus::Solved) << name(kind);
    EXPECT_EQ(r.last_step, 1.0);
  }
}

TEST(SqpSolver, ShiftMultipliersMovesEveryIntervalUpByOne) {
  const Scenario s = scenario("cstr.toml");
  DirectCollocation dc(s.problem, s.controller.collocation);
  SqpSolver sqp(dc, {});
  Vector lambda_prev = Vector::LinSpaced(dc.num_constraints(), 1.0, 2.0);
  Vector z_prev = Vector::LinSpaced(dc.num_variables(), -1.0, 1.0);
  Vector lambda, z;
  sqp.shift_multipliers(lambda_prev, z_prev, lambda, z);
  const int N = dc.horizon();
  for (int k = 0; k + 1 < N; ++k) {
    EXPECT_EQ(lambda.segment(dc.constraint_offset(k), dc.block_rows()),
              lambda_prev.segment(dc.constraint_offset(k + 1), dc.block_rows()));
    EXPECT_EQ(z.segment(dc.state_offset(k), dc.stage_size()), z_prev.segment(dc.state_offset(k + 1), dc.stage_size()));
  }
  EXPECT_EQ(lambda.tail(dc.block_rows()), lambda_prev.tail(dc.block_rows()));
  EXPECT_EQ(z.tail(dc.stage_size() + dc.nx()), z_prev.tail(dc.stage_size() + dc.nx()));
  // Multipliers of another size are no warm start.
  sqp.shift_multipliers(Vector::Ones(3), z_prev, lambda, z);
  EXPECT_EQ(lambda.cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(z.cwiseAbs().maxCoeff(), 0.0);
}

TEST(SqpSolver, SolveAllocatesNothingAfterSetup) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  for (const char* file : {"vdp.toml", "cstr.toml"}) {
    const Scenario s = scenario(file);
    for (Kind kind : {Kind::Ms, Kind::DcMesh}) {
      for (SqpHessian hessian : {SqpHessian::Exact, SqpHessian::GaussNewton}) {
        std::unique_ptr<Transcription> nlp = transcription(s, kind);
        SqpOptions options;
        options.hessian = hessian;
        options.qp_warm_start = hessian == SqpHessian::Exact;  // both QP starts
        SqpSolver sqp(*nlp, options);
        Vector w(nlp->num_variables()), lambda(nlp->num_constraints()), z(nlp->num_variables());
        nlp->set_initial_state(s.x0, s.problem.us);
        nlp->initial_guess(s.controller.initial_guess, nullptr, w);
        lambda.setZero();
        z.setZero();
        test::NoAllocGuard guard;
        const SqpResult r = sqp.solve(w, lambda, z);
        const std::int64_t allocations = guard.allocations();
        ASSERT_EQ(r.status, SolveStatus::Solved) << file << " " << name(kind);
        EXPECT_EQ(allocations, 0) << file << " " << name(kind) << " " << to_string(hessian);
      }
    }
  }
}

TEST(SqpSolver, PathRowsAndTheElasticQpAllocateNothingAfterSetup) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  // The obstacle example from the zero guess: its first QP is infeasible, so the solve takes the
  // elastic QP, then the path rows' general rows.
  const Scenario s = scenario("vdp_keep_out.toml");
  ASSERT_EQ(s.problem.path.size(), 1);
  for (Kind kind : {Kind::Ms, Kind::DcMesh}) {
    std::unique_ptr<Transcription> nlp = transcription(s, kind);
    SqpSolver sqp(*nlp, {});
    Vector w(nlp->num_variables()), lambda(nlp->num_constraints()), z(nlp->num_variables());
    nlp->set_initial_state(s.x0, s.problem.us);
    nlp->initial_guess(InitialGuess::Zeros, nullptr, w);
    lambda.setZero();
    z.setZero();
    test::NoAllocGuard guard;
    const SqpResult r = sqp.solve(w, lambda, z);
    const std::int64_t allocations = guard.allocations();
    ASSERT_EQ(r.status, SolveStatus::Solved) << name(kind) << ": " << r.message;
    EXPECT_GT(r.elastic_qps, 0) << name(kind) << ": the elastic path was not taken";
    EXPECT_EQ(allocations, 0) << name(kind);
  }
}

TEST(SqpController, StepAllocatesNothingAfterTheFirst) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  for (const char* file : {"vdp.toml", "cstr.toml", "vdp_keep_out.toml", "cstr_setpoint_change.toml"}) {
    const Scenario s = scenario(file);
    for (const auto& [method, rti] : {std::pair{Method::MultipleShooting, false}, std::pair{Method::Collocation, false},
                                      std::pair{Method::MultipleShooting, true}, std::pair{Method::Collocation, true}})
    for (QpSolverKind qp_solver : {QpSolverKind::Riccati, QpSolverKind::Condensed}) {
      ControllerOptions options = s.controller;
      options.method = method;
      options.solver = SolverKind::Sqp;
      options.sqp.qp_solver = qp_solver;
      options.initial_guess = InitialGuess::Shift;
      options.sqp.real_time_iteration = rti;  // its steps after the first are one QP each
      auto controller = make_controller(s.problem, options);
      EXPECT_STREQ(controller->solver_name(), "sqp");
      EXPECT_STREQ(controller->method_name(), to_string(method));
      CvodesIntegrator plant(*s.problem.model, s.plant);
      Vector x = s.x0, u(s.problem.nu()), u_prev = s.problem.us, x_next(x.size());
      ASSERT_EQ(controller->step(x, u_prev, u).status_word, "ok");
      std::int64_t allocations = 0;
      for (int k = 0; k < 5; ++k) {
        ASSERT_TRUE(plant.integrate(x, u, s.problem.Ts, x_next).ok);
        x = x_next;
        u_prev = u;
        test::NoAllocGuard guard;
        const ControlStep step = controller->step(x, u_prev, u);
        allocations += guard.allocations();
        ASSERT_EQ(step.status_word, "ok") << file << " " << to_string(method) << (rti ? " rti " : " ") << to_string(qp_solver);
        EXPECT_GT(step.time_s, 0.0);
      }
      EXPECT_EQ(allocations, 0) << file << " " << to_string(method) << (rti ? " rti " : " ") << to_string(qp_solver);
    }
  }
}

TEST(SqpSolver, MaxIterationsIsReportedAndTheControllerFallsBack) {
  // The SQP's own iteration cap, and a QP subproblem's: trajectory.csv's word tells which option
  // to raise (sqp.max_iterations or the QP's).
  const Scenario s = scenario("vdp.toml");
  for (const bool retry : {false, true})
  for (const bool qp_cap : {false, true}) {
    for (Method method : {Method::MultipleShooting, Method::Collocation}) {
      SCOPED_TRACE(std::string(to_string(method)) + (qp_cap ? ", QP cap" : ", SQP cap") +
                   (retry ? ", retried from the rollout" : ""));
      ControllerOptions options = s.controller;
      options.method = method;
      options.solver = SolverKind::Sqp;
      options.retry_from_rollout = retry;
      // The interior point's cap (the condensed active set, the default on VdP, has its own).
      if (qp_cap) {
        options.sqp.qp.max_iterations = 1;
        options.sqp.qp.condensed_active_set = false;
      } else {
        options.sqp.max_iterations = 1;
      }
      auto controller = make_controller(s.problem, options);
      Vector u(1);
      const ControlStep step = controller->step(s.x0, s.problem.us, u);
      EXPECT_EQ(step.status, SolveStatus::MaxIterations);
      EXPECT_EQ(step.status_word, qp_cap ? "qp_max_iterations" : "max_iterations");
      EXPECT_TRUE(step.fallback);
      // With the SQP cap: the exact Hessian's iteration and its Gauss-Newton restart's, per solve
      // (the retry's solve fails the same way and its iterations are added).
      EXPECT_EQ(step.iterations, qp_cap ? 0 : (retry ? 4 : 2));
      // No plan yet: the fallback is us clipped to the bounds.
      Vector expected(1);
      fallback_input(s.problem, Vector(), s.problem.us, expected);
      EXPECT_EQ(u[0], expected[0]);
      Matrix X, U;
      controller->prediction(X, U);
      EXPECT_EQ(X.size(), 0);
    }
  }
  // The solver itself, and an input of the wrong size.
  MultipleShooting ms(s.problem, s.controller.multiple_shooting);
  SqpOptions options;
  options.max_iterations = 1;
  SqpSolver sqp(ms, options);
  ms.set_initial_state(s.x0, s.problem.us);
  Vector w, lambda, z;
  ms.initial_guess(InitialGuess::Zeros, nullptr, w);
  const SqpResult r = sqp.solve(w, lambda, z);
  EXPECT_EQ(r.status, SolveStatus::MaxIterations);
  EXPECT_GT(r.res_stationarity + r.res_equality, options.tol_equality);
  Vector short_w(3);
  EXPECT_EQ(sqp.solve(short_w, lambda, z).status, SolveStatus::Failed);
}

TEST(SqpController, FallsBackAlongThePreviousPlanWhenTheModelFails) {
  // A measurement that is not a number (a failed sensor) makes every defect of the first interval
  // non-finite: the solve must report EvaluationFailed, and the controller apply the previous
  // plan's next input.
  const Scenario s = scenario("cstr.toml");
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    ControllerOptions options = s.controller;
    options.method = method;
    options.solver = SolverKind::Sqp;
    auto controller = make_controller(s.problem, options);
    Vector u(2), u_prev = s.problem.us;
    ASSERT_EQ(controller->step(s.x0, u_prev, u).status_word, "ok");
    Matrix X, U;
    controller->prediction(X, U);
    ASSERT_EQ(U.rows(), s.problem.N);
    EXPECT_EQ(U.row(0).transpose(), u);
    Vector bad = s.x0;
    bad[2] = std::nan("");
    u_prev = u;
    const ControlStep step = controller->step(bad, u_prev, u);
    EXPECT_EQ(step.status, SolveStatus::EvaluationFailed);
    EXPECT_EQ(step.status_word, "evaluation_failed");
    EXPECT_TRUE(step.fallback);
    Vector expected(2);
    fallback_input(s.problem, U.row(1).transpose(), u_prev, expected);
    EXPECT_EQ(u, expected);
  }
}

TEST(SqpSolver, AQpFailureIsNamedByTheQpsOwnStatus) {
  // One interior-point iteration cannot solve a QP with active bounds: the step's status is the
  // QP's (an iteration limit, not a generic failure) and the message says it was the QP.
  const Scenario s = scenario("vdp.toml");
  MultipleShooting ms(s.problem, s.controller.multiple_shooting);
  SqpOptions options;
  options.qp.max_iterations = 1;
  options.qp.condensed_active_set = false;  // the interior point's cap is the mechanism
  SqpSolver sqp(ms, options);
  ms.set_initial_state(s.x0, s.problem.us);
  Vector w, lambda, z;
  ms.initial_guess(InitialGuess::Zeros, nullptr, w);
  SqpResult r = sqp.solve(w, lambda, z);
  EXPECT_EQ(r.status, SolveStatus::MaxIterations);
  EXPECT_STREQ(r.message, "the QP subproblem reached its iteration limit");
  EXPECT_TRUE(r.qp_failed);
  EXPECT_EQ(r.iterations, 0);

  // The SQP's own time budget: nothing is left for the first QP.
  SqpOptions timed;
  timed.max_time_s = 1e-12;
  SqpSolver sqp_timed(ms, timed);
  ms.initial_guess(InitialGuess::Zeros, nullptr, w);
  r = sqp_timed.solve(w, lambda, z);
  EXPECT_EQ(r.status, SolveStatus::TimeLimit);
  EXPECT_STREQ(r.message, "the time budget ran out");
}

TEST(SqpSolver, RealTimeIterationTakesExactlyOneFullQpStep) {
  // The same step as the first iteration of a full-step SQP capped at one iteration.
  const Scenario s = scenario("vdp.toml");
  for (Kind kind : {Kind::Ms, Kind::DcMesh}) {
    SCOPED_TRACE(name(kind));
    std::unique_ptr<Transcription> nlp = transcription(s, kind);
    SqpOptions rti_options;
    rti_options.real_time_iteration = true;
    SqpOptions one_step;
    one_step.globalization = SqpGlobalization::FullStep;
    one_step.max_iterations = 1;
    one_step.qp_tolerance_factor = 0.0;  // the real-time iteration's QP is never solved inexactly
    // ... but to its own tolerance (real_time_qp_tolerance, looser than the converged SQP's QPs)
    const double t = rti_options.real_time_qp_tolerance;
    one_step.qp.tol_stationarity = one_step.qp.tol_equality = one_step.qp.tol_inequality = t;
    one_step.qp.tol_complementarity = t;
    SqpSolver rti(*nlp, rti_options), reference(*nlp, one_step);
    nlp->set_initial_state(s.x0, s.problem.us);
    Vector w, lambda, z, w_ref, lambda_ref, z_ref;
    nlp->initial_guess(InitialGuess::Zeros, nullptr, w);
    w_ref = w;
    const SqpResult r = rti.solve(w, lambda, z);
    EXPECT_EQ(r.status, SolveStatus::Solved);
    EXPECT_STREQ(r.message, "one real-time iteration");
    EXPECT_EQ(r.iterations, 1);
    EXPECT_EQ(reference.solve(w_ref, lambda_ref, z_ref).status, SolveStatus::MaxIterations);
    EXPECT_EQ(w, w_ref);
    EXPECT_EQ(lambda, lambda_ref);
    // The step moved the guess (zeros is not the solution), and a second call moves it again.
    const Vector w1 = w;
    EXPECT_EQ(rti.solve(w, lambda, z).iterations, 1);
    EXPECT_GT((w - w1).cwiseAbs().maxCoeff(), 0.0);
  }
  // The controller refuses it without the shift guess it needs.
  ControllerOptions options = s.controller;  // vdp.toml: initial_guess = "zeros"
  options.solver = SolverKind::Sqp;
  options.sqp.real_time_iteration = true;
  EXPECT_THROW(make_controller(s.problem, options), SetupError);
  options.initial_guess = InitialGuess::Shift;
  EXPECT_NO_THROW(make_controller(s.problem, options));
}

TEST(SqpSolver, InfeasibleLinearizationIsReportedAsInfeasible) {
  // x2' = x1 with |u| <= 1: from x = (0, 1), x2 cannot drop below 0.5 within one sample, so a
  // bound x2 <= 0.2 at every stage k >= 1 leaves the (linearized) problem without a feasible point.
  Scenario s = scenario("vdp.toml");
  s.problem.x_max = Vector::Constant(2, kInf);
  s.problem.x_max[1] = 0.2;
  for (Kind kind : {Kind::Ms, Kind::DcMesh}) {
    std::unique_ptr<Transcription> nlp = transcription(s, kind);
    SqpSolver sqp(*nlp, {});
    nlp->set_initial_state(s.x0, s.problem.us);
    Vector w, lambda, z;
    nlp->initial_guess(InitialGuess::Zeros, nullptr, w);
    const SqpResult r = sqp.solve(w, lambda, z);
    EXPECT_EQ(r.status, SolveStatus::Infeasible) << name(kind) << ": " << r.message;
  }
}

TEST(SqpController, MakeControllerRoutesSqpForBothNlpMethodsOnly) {
  const Scenario s = scenario("vdp.toml");
  ControllerOptions options = s.controller;
  options.solver = SolverKind::Sqp;
  options.method = Method::SuccessiveLinearization;
  EXPECT_THROW(make_controller(s.problem, options), SetupError);
  options.method = Method::Collocation;
  options.sqp.backtracking = 0.0;
  EXPECT_THROW(make_controller(s.problem, options), SetupError);
}

}  // namespace
}  // namespace nmpc

namespace nmpc {
namespace {

// A far Monte Carlo start of the VdP (x2 = 4.57, where one RK4 step of Ts = 0.25 amplifies the
// fast mode 12-fold) from the reference guess: the exact Hessian alone stalls at a violation of
// 2.7 and reaches max_iterations; its Gauss-Newton restart converges to IPOPT's solution, and
// allocates nothing.
TEST(SqpSolver, GaussNewtonRestartSolvesWhereTheExactHessianStalls) {
  const Scenario s = scenario("vdp.toml");
  MultipleShooting ms(s.problem, s.controller.multiple_shooting);
  Vector x0(2);
  x0 << -0.197231, 4.567488;
  ms.set_initial_state(x0, s.problem.us);
  Vector guess;
  ms.initial_guess(InitialGuess::Reference, nullptr, guess);

  IpoptSolver ipopt;
  const NlpResult truth = ipopt.solve(ms, guess);
  ASSERT_EQ(truth.status, SolveStatus::Solved);

  for (const bool restart : {false, true}) {
    SqpOptions options;
    options.gauss_newton_restart = restart;
    SqpSolver sqp(ms, options);
    Vector w = guess, lambda = Vector::Zero(ms.num_constraints()), z = Vector::Zero(ms.num_variables());
    test::NoAllocGuard guard;
    const SqpResult r = sqp.solve(w, lambda, z);
    const std::int64_t allocations = guard.allocations();
    if (!restart) {
      EXPECT_EQ(r.status, SolveStatus::MaxIterations);
      EXPECT_FALSE(r.gauss_newton_restart);
      continue;
    }
    ASSERT_EQ(r.status, SolveStatus::Solved);
    EXPECT_TRUE(r.gauss_newton_restart);
    EXPECT_GT(r.iterations, options.max_iterations);  // both runs are counted
    EXPECT_LT((w - truth.w).cwiseAbs().maxCoeff(), 1e-6 * std::max(1.0, truth.w.cwiseAbs().maxCoeff()));
    if (test::counts_malloc()) {
      EXPECT_EQ(allocations, 0);
    }
  }
}

}  // namespace
}  // namespace nmpc

namespace nmpc {
namespace {

// MpcController::prepare / feedback: only the SQP's real-time iteration prepares, and only with a
// solution to shift; the feedback then embeds the measured state in the prepared QP, takes one
// step, allocates nothing, and lands on the measured x_0. A feedback with nothing prepared is a
// whole step; SqpSolver::feedback without a preparation is refused.
TEST(SqpController, RealTimeIterationPreparesThenFeedsBackWithoutAllocating) {
  const Scenario s = scenario("vdp.toml");
  ControllerOptions options = s.controller;
  options.initial_guess = InitialGuess::Shift;
  for (Method method : {Method::MultipleShooting, Method::Collocation}) {
    SCOPED_TRACE(to_string(method));
    options.method = method;
    options.solver = SolverKind::Ipopt;
    auto ipopt = make_controller(s.problem, options);
    Vector u(1);
    EXPECT_FALSE(ipopt->prepare(s.problem.us));
    options.solver = SolverKind::Sqp;
    options.sqp.real_time_iteration = false;
    auto converged = make_controller(s.problem, options);
    converged->step(s.x0, s.problem.us, u);
    EXPECT_FALSE(converged->prepare(u)) << "no preparation without real-time iteration";

    options.sqp.real_time_iteration = true;
    auto rti = make_controller(s.problem, options);
    EXPECT_FALSE(rti->prepare(s.problem.us)) << "nothing to shift before the first solution";
    ControlStep first = rti->feedback(s.x0, s.problem.us, u);  // a whole step: converges
    ASSERT_EQ(first.status_word, "ok");
    EXPECT_GT(first.iterations, 1);
    Matrix X, U;
    rti->prediction(X, U);
    Vector x = X.row(1).transpose(), u_prev = u;
    x[0] += 0.01;  // the plant is not the model: the measurement differs from the prediction
    for (int k = 0; k < 3; ++k) {
      ASSERT_TRUE(rti->prepare(u_prev));
      test::NoAllocGuard guard;
      const ControlStep step = rti->feedback(x, u_prev, u);
      const std::int64_t allocations = guard.allocations();
      ASSERT_EQ(step.status_word, "ok") << "step " << k;
      EXPECT_EQ(step.iterations, 1);
      if (test::counts_malloc()) {
        EXPECT_EQ(allocations, 0);
      }
      rti->prediction(X, U);
      EXPECT_LT((X.row(0).transpose() - x).cwiseAbs().maxCoeff(), 1e-12) << "the plan starts at the measurement";
      EXPECT_GE(u[0], s.problem.u_min[0]);
      EXPECT_LE(u[0], s.problem.u_max[0]);
      x = X.row(1).transpose();
      u_prev = u;
    }
  }
  // The solver refuses a feedback with nothing prepared.
  MultipleShooting ms(s.problem, s.controller.multiple_shooting);
  SqpSolver sqp(ms, {});
  Vector w = Vector::Zero(ms.num_variables()), lambda = Vector::Zero(ms.num_constraints()),
         z = Vector::Zero(ms.num_variables());
  const SqpResult r = sqp.feedback(w, lambda, z);
  EXPECT_EQ(r.status, SolveStatus::Failed);
  EXPECT_NE(std::string(r.message).find("prepare"), std::string::npos);
}

}  // namespace
}  // namespace nmpc
