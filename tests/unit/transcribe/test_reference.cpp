// Moving references: ReferenceSchedule (setpoint changes, piecewise-linear tables), the preview
// (stage k of the step at t costs against the reference of t + k Ts) in every method's cost,
// gradient and guess and in successive linearization's QP, and the allocation-free controller
// step with a reference set before each step.
#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/integrate/cvodes_integrator.hpp"
#include "nmpc/ocp/reference_schedule.hpp"
#include "nmpc/transcribe/direct_collocation.hpp"
#include "nmpc/transcribe/multiple_shooting.hpp"
#include "nmpc/transcribe/successive_linearization.hpp"
#include "support/no_alloc_guard.hpp"

#include <gtest/gtest.h>

#include <memory>
#include <random>

namespace nmpc {
namespace {

Matrix rows(std::initializer_list<std::initializer_list<double>> r) {
  Matrix M(static_cast<Index>(r.size()), static_cast<Index>(r.begin()->size()));
  Index i = 0;
  for (const auto& row : r) {
    Index j = 0;
    for (double v : row) M(i, j++) = v;
    ++i;
  }
  return M;
}

TEST(ReferenceSchedule, ChangesHoldFromTheirTimeOn) {
  const Vector xs0 = (Vector(2) << 0.0, 0.0).finished(), us0 = Vector::Constant(1, 0.0);
  const ReferenceSchedule r =
      ReferenceSchedule::changes(xs0, us0, {1.0, 2.5}, rows({{1.0, 2.0}, {3.0, 4.0}}), rows({{0.5}, {-0.5}}));
  EXPECT_EQ(r.kind(), ReferenceSchedule::Kind::Changes);
  Vector xs(2), us(1);
  const auto at = [&](double t) {
    r.evaluate(t, xs, us);
    return std::pair{xs, us};
  };
  EXPECT_EQ(at(-5.0).first, xs0);
  EXPECT_EQ(at(0.999).first, xs0);
  EXPECT_EQ(at(1.0).first, (Vector(2) << 1.0, 2.0).finished());
  EXPECT_EQ(at(1.0).second[0], 0.5);
  // A sample time a rounding error below the change already sees it (10 x 0.1 < 1 in binary).
  EXPECT_EQ(at(0.1 * 3 + 0.7 - 1e-15).first, (Vector(2) << 1.0, 2.0).finished());
  EXPECT_EQ(at(2.4).first, (Vector(2) << 1.0, 2.0).finished());
  EXPECT_EQ(at(2.5).first, (Vector(2) << 3.0, 4.0).finished());
  EXPECT_EQ(at(1e6).second[0], -0.5);
}

TEST(ReferenceSchedule, TableIsPiecewiseLinearAndHeldOutside) {
  const ReferenceSchedule r = ReferenceSchedule::table({1.0, 2.0, 4.0}, rows({{0.0, 10.0}, {1.0, 10.0}, {0.0, 12.0}}),
                                                       rows({{1.0}, {3.0}, {3.0}}));
  EXPECT_EQ(r.kind(), ReferenceSchedule::Kind::Table);
  Vector xs(2), us(1);
  r.evaluate(0.0, xs, us);  // before the first row: the first row
  EXPECT_EQ(xs, (Vector(2) << 0.0, 10.0).finished());
  EXPECT_EQ(us[0], 1.0);
  r.evaluate(1.25, xs, us);
  EXPECT_DOUBLE_EQ(xs[0], 0.25);
  EXPECT_DOUBLE_EQ(xs[1], 10.0);
  EXPECT_DOUBLE_EQ(us[0], 1.5);
  r.evaluate(2.0, xs, us);  // at a row: the row
  EXPECT_EQ(xs, (Vector(2) << 1.0, 10.0).finished());
  r.evaluate(3.0, xs, us);
  EXPECT_DOUBLE_EQ(xs[0], 0.5);
  EXPECT_DOUBLE_EQ(xs[1], 11.0);
  EXPECT_DOUBLE_EQ(us[0], 3.0);
  r.evaluate(7.0, xs, us);  // after the last row: the last row
  EXPECT_EQ(xs, (Vector(2) << 0.0, 12.0).finished());
  // One row: constant.
  const ReferenceSchedule one = ReferenceSchedule::table({3.0}, rows({{1.0, 2.0}}), rows({{4.0}}));
  one.evaluate(-1.0, xs, us);
  EXPECT_EQ(xs, (Vector(2) << 1.0, 2.0).finished());
  one.evaluate(10.0, xs, us);
  EXPECT_EQ(us[0], 4.0);
  // The preview: row k at t + k Ts; x_N has a row, the inputs stop at N - 1.
  Matrix Xs, Us;
  r.preview(0.5, 0.25, 4, Xs, Us);
  ASSERT_EQ(Xs.rows(), 5);
  ASSERT_EQ(Us.rows(), 4);
  for (int k = 0; k <= 4; ++k) {
    r.evaluate(0.5 + k * 0.25, xs, us);
    EXPECT_EQ(Xs.row(k), xs.transpose()) << k;
    if (k < 4) {
      EXPECT_EQ(Us(k, 0), us[0]) << k;
    }
  }
}

TEST(ReferenceSchedule, BadInputIsRefused) {
  const Matrix X = rows({{0.0, 0.0}, {1.0, 1.0}}), U = rows({{0.0}, {1.0}});
  EXPECT_THROW(ReferenceSchedule::table({1.0, 1.0}, X, U), SetupError);  // not increasing
  EXPECT_THROW(ReferenceSchedule::table({2.0, 1.0}, X, U), SetupError);
  EXPECT_THROW(ReferenceSchedule::table({0.0, kInf}, X, U), SetupError);
  EXPECT_THROW(ReferenceSchedule::table({0.0}, X, U), SetupError);  // row count
  EXPECT_THROW(ReferenceSchedule::table({}, Matrix(0, 2), Matrix(0, 1)), SetupError);
  Matrix bad = X;
  bad(1, 1) = std::nan("");
  EXPECT_THROW(ReferenceSchedule::table({0.0, 1.0}, bad, U), SetupError);
  EXPECT_THROW(ReferenceSchedule::changes(Vector::Zero(3), Vector::Zero(1), {0.0, 1.0}, X, U), SetupError);
}

OcpProblem vdp(int N) {
  OcpProblem p;
  p.model = make_builtin_model("van-der-pol");
  p.N = N;
  p.Ts = 0.25;
  p.Q = (Matrix(2, 2) << 2.0, 0.3, 0.3, 1.0).finished();
  p.R = Matrix::Constant(1, 1, 0.7);
  p.QN = (Matrix(2, 2) << 5.0, 0.0, 0.0, 3.0).finished();
  p.u_min = Vector::Constant(1, -0.75);
  p.u_max = Vector::Constant(1, 1.0);
  p.fill_defaults();
  return p;
}

// A table that moves every variable: the preview must sample it at t + k Ts.
ReferenceSchedule moving_table() {
  return ReferenceSchedule::table({0.0, 1.0, 3.0}, rows({{0.0, 0.0}, {0.4, -0.2}, {-0.3, 0.6}}),
                                  rows({{0.0}, {0.5}, {-0.25}}));
}

// The cost of w by hand: sum_k (x_k - xs(t + k Ts))'Q(.) + (u_k - us(t + k Ts))'R(.) + terminal.
double cost_by_hand(const Transcription& nlp, const OcpProblem& p, const ReferenceSchedule& r, double t,
                    const Vector& w) {
  Vector xs(2), us(1);
  double f = 0.0;
  for (int k = 0; k < p.N; ++k) {
    r.evaluate(t + k * p.Ts, xs, us);
    const Vector dx = nlp.state(w, k) - xs, du = nlp.control(w, k) - us;
    f += dx.dot(p.Q * dx) + du.dot(p.R * du);
  }
  r.evaluate(t + p.N * p.Ts, xs, us);
  const Vector dx = nlp.state(w, p.N) - xs;
  return f + dx.dot(p.QN * dx);
}

TEST(ReferencePreview, TranscriptionCostUsesTheReferenceOfTPlusKTs) {
  OcpProblem p = vdp(6);
  const ReferenceSchedule r = moving_table();
  p.reference = r;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::vector<std::unique_ptr<Transcription>> methods;
  methods.push_back(std::make_unique<MultipleShooting>(p, MultipleShootingOptions{}));
  methods.push_back(std::make_unique<DirectCollocation>(p, DirectCollocationOptions{}));
  for (auto& nlp : methods) {
    const double t = 0.6;  // stages at 0.6, 0.85, ..., 2.1: both table segments
    Matrix Xs, Us;
    p.reference_preview(t, Xs, Us);
    nlp->set_reference(Xs, Us);
    Vector w(nlp->num_variables());
    for (Index i = 0; i < w.size(); ++i) w[i] = uniform(rng);
    double f = 0.0;
    ASSERT_TRUE(nlp->eval_objective(w, f));
    EXPECT_NEAR(f, cost_by_hand(*nlp, p, r, t, w), 1e-12 * (1.0 + std::abs(f))) << nlp->method_name();
    // The gradient follows: 2 Q (x_k - xs_k) at every mesh state, 2 R (u_k - us_k) at every input.
    Vector g(nlp->num_variables());
    ASSERT_TRUE(nlp->eval_gradient(w, g));
    Vector xs(2), us(1);
    for (int k = 0; k < p.N; ++k) {
      r.evaluate(t + k * p.Ts, xs, us);
      const Vector gu = 2.0 * p.R * (nlp->control(w, k) - us);
      const Vector gx = 2.0 * p.Q * (nlp->state(w, k) - xs);
      EXPECT_LT((g.segment(nlp->control_offset(k), 1) - gu).cwiseAbs().maxCoeff(), 1e-12) << k;
      EXPECT_LT((g.segment(nlp->state_offset(k), 2) - gx).cwiseAbs().maxCoeff(), 1e-12) << k;
    }
    // The `reference` guess is the reference per stage (x_0 the measured state).
    Vector w0;
    nlp->set_initial_state(Vector::Constant(2, 0.1), Vector::Zero(1));
    nlp->initial_guess(InitialGuess::Reference, nullptr, w0);
    EXPECT_EQ(nlp->state(w0, 0), Vector::Constant(2, 0.1));
    for (int k = 1; k <= p.N; ++k) EXPECT_EQ(nlp->state(w0, k), Xs.row(k).transpose()) << k;
    for (int k = 0; k < p.N; ++k) EXPECT_EQ(nlp->control(w0, k), Us.row(k).transpose()) << k;
    EXPECT_THROW(nlp->set_reference(Xs.topRows(p.N), Us), SetupError);
  }
}

TEST(ReferencePreview, ConstantReferenceIsTheProblemsExactly) {
  OcpProblem p = vdp(5);
  p.xs = (Vector(2) << 0.2, -0.1).finished();
  p.us = Vector::Constant(1, 0.3);
  MultipleShooting a(p, {}), b(p, {});
  Matrix Xs, Us;
  p.reference_preview(3.0, Xs, Us);
  b.set_reference(Xs, Us);
  Vector w = Vector::LinSpaced(a.num_variables(), -1.0, 1.0);
  double fa = 0.0, fb = 0.0;
  ASSERT_TRUE(a.eval_objective(w, fa));
  ASSERT_TRUE(b.eval_objective(w, fb));
  EXPECT_EQ(fa, fb);
}

TEST(ReferencePreview, SuccessiveLinearizationQpFollowsTheReference) {
  OcpProblem p = vdp(5);
  p.reference = moving_table();
  SuccessiveLinearization sl(p, {});
  Matrix Xs, Us;
  p.reference_preview(0.4, Xs, Us);
  sl.set_reference(Xs, Us);
  OcpQp qp(sl.dims());
  const Vector x0 = (Vector(2) << 0.1, 0.9).finished();
  ASSERT_TRUE(sl.prepare(x0, Vector::Zero(1), qp));
  for (int k = 0; k <= p.N; ++k) {
    const Matrix& W = k < p.N ? p.Q : p.QN;
    EXPECT_LT((qp.q[k].head(2) + 2.0 * W * Xs.row(k).transpose()).cwiseAbs().maxCoeff(), 1e-14) << k;
    if (k < p.N) {
      EXPECT_LT(std::abs(qp.r[k][0] + 2.0 * p.R(0, 0) * Us(k, 0)), 1e-14) << k;
    }
  }
  // The first QP is linearized at (x0, us_0) at every stage.
  OcpProblem flat = vdp(5);
  flat.us = Us.row(0).transpose();
  SuccessiveLinearization at_us0(flat, {});
  OcpQp qp0(at_us0.dims());
  ASSERT_TRUE(at_us0.prepare(x0, Vector::Zero(1), qp0));
  for (int k = 0; k < p.N; ++k) {
    EXPECT_EQ(sl.Ad(k), at_us0.Ad(k)) << k;
    EXPECT_EQ(sl.fd(k), at_us0.fd(k)) << k;
  }
}

TEST(ReferencePreview, ControllerStepWithAReferenceAllocatesNothing) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  OcpProblem p = vdp(10);
  p.reference = moving_table();
  for (const auto& [method, solver] : {std::pair{Method::MultipleShooting, SolverKind::Sqp},
                                       std::pair{Method::Collocation, SolverKind::Sqp},
                                       std::pair{Method::SuccessiveLinearization, SolverKind::Qp}}) {
    ControllerOptions options;
    options.method = method;
    options.solver = solver;
    auto controller = make_controller(p, options);
    CvodesIntegrator plant(*p.model, {});
    Vector x = (Vector(2) << 0.0, 1.0).finished(), u(1), u_prev = Vector::Zero(1), x_next(2);
    Matrix Xs, Us;
    p.reference_preview(0.0, Xs, Us);
    controller->set_reference(Xs, Us);
    ASSERT_EQ(controller->step(x, u_prev, u).status_word, "ok");
    std::int64_t allocations = 0;
    for (int k = 1; k <= 6; ++k) {
      ASSERT_TRUE(plant.integrate(x, u, p.Ts, x_next).ok);
      x = x_next;
      u_prev = u;
      test::NoAllocGuard guard;
      p.reference_preview(k * p.Ts, Xs, Us);
      controller->set_reference(Xs, Us);
      const ControlStep step = controller->step(x, u_prev, u);
      allocations += guard.allocations();
      ASSERT_EQ(step.status_word, "ok") << to_string(method) << " step " << k;
    }
    EXPECT_EQ(allocations, 0) << to_string(method);
    EXPECT_THROW(controller->set_reference(Xs.topRows(3), Us), SetupError);
  }
}

}  // namespace
}  // namespace nmpc
