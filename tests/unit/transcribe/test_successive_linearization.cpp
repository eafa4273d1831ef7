// The successive-linearization transcription: its QP against the exact discretization, the update
// rules' bookkeeping, the augmented rate-limit state, and the allocation-free MPC step.
#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/model/ode_model.hpp"
#include "nmpc/model/stage_function.hpp"
#include "nmpc/transcribe/successive_linearization.hpp"
#include "support/no_alloc_guard.hpp"
#include "support/vdp_problem.hpp"

#include <gtest/gtest.h>

namespace nmpc {
namespace {

OcpProblem vdp(int N) { return test::vdp_problem(N); }

// A feasible QP solution for bookkeeping tests: x_k = k * (1, 2), u_k = k / 10.
OcpQpSolution trajectory(const OcpQpDims& dims, double offset) {
  OcpQpSolution s(dims);
  for (Index k = 0; k <= dims.N; ++k) {
    const double kk = static_cast<double>(k);
    s.x[k].head(2) << offset + 0.1 * kk, offset - 0.05 * kk;
    if (k < dims.N) s.u[k] << 0.01 * kk;
  }
  return s;
}

TEST(SuccessiveLinearization, FirstQpLinearizesEveryStageAtTheInitialStateAndReference) {
  OcpProblem p = vdp(5);
  SuccessiveLinearization sl(p, {});
  OcpQp qp(sl.dims());
  Vector x0(2);
  x0 << 0.3, 0.8;
  ASSERT_TRUE(sl.prepare(x0, p.us, qp));
  // Expected: the ZOH of the Jacobian at (x0, us), computed independently here.
  Vector f(2);
  Matrix J(2, 3);
  ASSERT_TRUE(p.model->jacobian(x0, p.us, f, J));
  ZohDiscretization zoh(2, 1);
  Matrix Ad(2, 2), Bd(2, 1);
  Vector fd(2), e = f - J.leftCols(2) * x0 - J.rightCols(1) * p.us;
  ASSERT_TRUE(zoh.discretize(J.leftCols(2), J.rightCols(1), e, p.Ts, Ad, Bd, fd));
  for (int k = 0; k < 5; ++k) {
    EXPECT_LT((qp.A[k] - Ad).cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_LT((qp.B[k] - Bd).cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_LT((qp.b[k] - fd).cwiseAbs().maxCoeff(), 1e-15);
  }
  // Cost: 1/2 z' (2Q) z - (2 Q xs)' z.
  EXPECT_EQ(qp.Q[0], 2.0 * p.Q);
  EXPECT_EQ(qp.R[0], 2.0 * p.R);
  EXPECT_EQ(qp.x0, x0);
}

// Only the states with a finite bound are the QP's state boxes: an infinite one would still be a
// dense row of the condensed QP and an elastic row with its slacks, though the answers never
// depended on it (the interior points mask an infinite side; docs/qp_kernels.md, session 21).
TEST(SuccessiveLinearization, OnlyStatesWithAFiniteBoundAreBoxes) {
  OcpProblem p = vdp(4);
  p.x_min << -kInf, -0.4;
  p.x_max << kInf, kInf;
  SuccessiveLinearization sl(p, {});
  OcpQp qp(sl.dims());
  EXPECT_EQ(sl.dims().nbx[0], 0);  // x_0 is data
  for (int k = 1; k <= 4; ++k) EXPECT_EQ(sl.dims().nbx[k], 1) << k;
  Vector x0(2);
  x0 << 0.3, 0.8;
  ASSERT_TRUE(sl.prepare(x0, p.us, qp));
  for (int k = 1; k <= 4; ++k) {
    ASSERT_EQ(qp.idxbx[k].size(), 1u);
    EXPECT_EQ(qp.idxbx[k][0], 1);
    EXPECT_EQ(qp.lbx[k][0], -0.4);
    EXPECT_EQ(qp.ubx[k][0], kInf);
  }
  p.x_min.setConstant(-kInf);
  SuccessiveLinearization unbounded(p, {});
  for (int k = 0; k <= 4; ++k) EXPECT_EQ(unbounded.dims().nbx[k], 0) << k;
}

// An affine model: its linearization is itself, so the QP's dynamics are the exact sampled model
// wherever they are linearized.
struct AffineOscillator {
  static constexpr int nx = 2, nu = 1;
  static ModelInfo info() {
    ModelInfo i;
    i.name = "affine-oscillator";
    i.state_names = {"p", "v"};
    i.state_units = {"", ""};
    i.control_names = {"u"};
    i.control_units = {""};
    return i;
  }
  template <class T>
  void operator()(const T* x, const T* u, const double*, T* xdot) const {
    xdot[0] = x[1] + 0.3;
    xdot[1] = -4.0 * x[0] - 0.2 * x[1] + 2.0 * u[0];
  }
};

TEST(SuccessiveLinearization, AffineModelGivesTheExactSampledDynamics) {
  OcpProblem p = vdp(3);
  p.model = std::make_shared<OdeModel<AffineOscillator>>();
  SuccessiveLinearization sl(p, {});
  OcpQp qp(sl.dims());
  Vector x0(2), u(1), rk(2);
  x0 << 0.7, -0.4;
  u << 0.9;
  ASSERT_TRUE(sl.prepare(x0, p.us, qp));
  ASSERT_TRUE(p.model->rk4(x0, u, p.Ts, 2000, rk));
  EXPECT_LT((qp.A[1] * x0 + qp.B[1] * u + qp.b[1] - rk).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(SuccessiveLinearization, ShiftRuleIsFullOnceThenMovesStagesUp) {
  OcpProblem p = vdp(4);
  SuccessiveLinearization sl(p, {.update = LinearizationUpdate::Shift});
  OcpQp qp(sl.dims());
  Vector x0(2);
  x0 << 0.1, 0.9;
  ASSERT_TRUE(sl.prepare(x0, p.us, qp));
  sl.accept(trajectory(sl.dims(), 0.2));
  ASSERT_TRUE(sl.prepare(x0, p.us, qp));  // after the first solve: full, at the same index
  std::vector<Matrix> second(4);
  for (int k = 0; k < 4; ++k) second[k] = sl.Ad(k);
  Vector f(2);
  Matrix J(2, 3);
  const OcpQpSolution t = trajectory(sl.dims(), 0.2);
  for (int k = 0; k < 4; ++k) {
    ASSERT_TRUE(p.model->jacobian(t.x[k].head(2), t.u[k], f, J));
    // Ad = expm(Ts A) to second order: I + Ts A + Ts^2 A^2 / 2 + O(Ts^3).
    const Matrix A = J.leftCols(2);
    const Matrix approx = Matrix::Identity(2, 2) + p.Ts * A + 0.5 * p.Ts * p.Ts * A * A;
    EXPECT_LT((sl.Ad(k) - approx).cwiseAbs().maxCoeff(), 0.02) << k;
  }
  sl.accept(trajectory(sl.dims(), -0.4));
  ASSERT_TRUE(sl.prepare(x0, p.us, qp));  // later: shift, only the last stage new
  for (int k = 0; k < 3; ++k) EXPECT_EQ(sl.Ad(k), second[k + 1]) << k;
  const OcpQpSolution t2 = trajectory(sl.dims(), -0.4);
  SuccessiveLinearization fresh(p, {});
  OcpQp qp2(fresh.dims());
  // The last stage is linearized at (x*_{N-1}, u*_{N-1}) of the last solution.
  ASSERT_TRUE(fresh.prepare(t2.x[3].head(2), t2.u[3], qp2));
  EXPECT_LT((sl.Ad(3) - fresh.Ad(0)).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(SuccessiveLinearization, RateBoundsAugmentTheStateWithThePreviousInput) {
  OcpProblem p = vdp(3);
  p.du_min = Vector::Constant(1, -0.1);
  p.du_max = Vector::Constant(1, 0.2);
  SuccessiveLinearization sl(p, {});
  ASSERT_TRUE(sl.augmented());
  EXPECT_EQ(sl.dims().nx[0], 3);
  EXPECT_EQ(sl.dims().ng[0], 1);
  OcpQp qp(sl.dims());
  Vector x0(2), u_prev(1);
  x0 << 0.0, 1.0;
  u_prev << 0.5;
  ASSERT_TRUE(sl.prepare(x0, u_prev, qp));
  EXPECT_EQ(qp.x0[2], 0.5);
  // u_k - u_{k-1} = D u_k + C [x; u_{k-1}] in [du_min, du_max]; B carries u_k into the state.
  EXPECT_EQ(qp.D[1](0, 0), 1.0);
  EXPECT_EQ(qp.C[1](0, 2), -1.0);
  EXPECT_EQ(qp.B[1](2, 0), 1.0);
  EXPECT_EQ(qp.lg[1][0], -0.1);
  EXPECT_EQ(qp.ug[1][0], 0.2);
}

// Loose path rows (one soft, one hard) and a soft terminal row: their linearization is on the
// hot path of every step.
struct LoosePath {
  static constexpr int nx = 2, nu = 1, ny = 2;
  template <class T>
  void operator()(const T* x, const T* u, const double*, T* y) const {
    y[0] = x[0] * x[0] + x[1] * x[1];
    y[1] = x[0] * u[0];
  }
};
struct LooseTerminal {
  static constexpr int nx = 2, nu = 1, ny = 1;
  template <class T>
  void operator()(const T* x, const T*, const double*, T* y) const {
    y[0] = x[0] * x[0] + x[1] * x[1];
  }
};

TEST(SuccessiveLinearization, MpcStepWithOurQpAllocatesNothingAfterTheFirst) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  for (int variant = 0; variant < 3; ++variant) {
    const bool rate = variant >= 1;
    OcpProblem p = vdp(10);
    if (rate) {
      p.du_min = Vector::Constant(1, -0.3);
      p.du_max = Vector::Constant(1, 0.3);
    }
    if (variant == 2) {
      p.path.function = std::make_shared<AdStageFunction<LoosePath>>();
      p.path.lower = Vector::Constant(2, -kInf);
      p.path.upper = (Vector(2) << 4.0, 10.0).finished();
      p.path.soft = {true, false};
      p.terminal.function = std::make_shared<AdStageFunction<LooseTerminal>>();
      p.terminal.lower = Vector::Constant(1, -kInf);
      p.terminal.upper = Vector::Constant(1, 4.0);
      p.terminal.soft = {true};
    }
    ControllerOptions options;
    options.method = Method::SuccessiveLinearization;
    options.solver = SolverKind::Qp;
    options.successive_linearization.update = LinearizationUpdate::Shift;
    for (QpSolverKind qp_solver : {QpSolverKind::Riccati, QpSolverKind::Condensed}) {
      options.qp_solver = qp_solver;
      auto controller = make_controller(p, options);
      Vector x(2), u(1), u_prev = p.us;
      x << 0.0, 1.0;
      ControlStep first = controller->step(x, u_prev, u);
      ASSERT_EQ(first.status_word, "ok");
      std::int64_t allocations = 0;
      for (int k = 0; k < 5; ++k) {
        x *= 0.9;
        u_prev = u;
        test::NoAllocGuard guard;
        const ControlStep s = controller->step(x, u_prev, u);
        allocations += guard.allocations();
        ASSERT_EQ(s.status_word, "ok");
      }
      EXPECT_EQ(allocations, 0) << (rate ? "with" : "without") << " rate bounds"
                                << (variant == 2 ? ", with path and terminal rows " : " ") << to_string(qp_solver);
    }
  }
}

}  // namespace
}  // namespace nmpc
