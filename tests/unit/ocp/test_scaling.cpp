// Scaling (ocp/scaling.hpp): the scaled model and stage function against the chain rule through
// the base's own derivatives, the automatic scales, and the refusals.
#include "nmpc/ocp/scaling.hpp"

#include <gtest/gtest.h>

#include <random>

namespace nmpc {
namespace {

struct Product {
  static constexpr int nx = 3, nu = 2, ny = 2;
  template <class T>
  void operator()(const T* x, const T* u, const double*, T* y) const {
    y[0] = x[0] * x[1] + sin(u[0]) * x[2];
    y[1] = exp(0.01 * x[1]) * u[1] * u[1];
  }
};

TEST(Scaling, ScaledModelIsTheChainRuleThroughTheBase) {
  const std::shared_ptr<const Model> base = make_builtin_model("cstr");
  const Vector sx = (Vector(3) << 0.9, 320.0, 0.66).finished(), su = (Vector(2) << 300.0, 0.1).finished();
  const ScaledModel m(base, sx, su);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(0.9, 1.1);
  const Index nz = 5;
  for (int trial = 0; trial < 5; ++trial) {
    Vector xt(3), ut(2), lt(3);
    for (int i = 0; i < 3; ++i) xt[i] = U(rng), lt[i] = U(rng) - 1.0;
    for (int i = 0; i < 2; ++i) ut[i] = U(rng);
    const Vector x = xt.cwiseProduct(sx), u = ut.cwiseProduct(su);
    const Vector s = (Vector(nz) << sx, su).finished();
    Vector f(3), ft(3), p(3), pt(3);
    Matrix J(3, nz), Jt(3, nz), H(nz, nz), Ht(nz, nz);
    ASSERT_TRUE(base->jacobian(x, u, f, J));
    ASSERT_TRUE(m.jacobian(xt, ut, ft, Jt));
    EXPECT_LT((ft - f.cwiseQuotient(sx)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((Jt - sx.cwiseInverse().asDiagonal() * J * s.asDiagonal()).cwiseAbs().maxCoeff(), 1e-10);
    ASSERT_TRUE(base->hessian(x, u, lt.cwiseQuotient(sx), H));
    ASSERT_TRUE(m.hessian(xt, ut, lt, Ht));
    EXPECT_LT((Ht - s.asDiagonal() * H * s.asDiagonal()).cwiseAbs().maxCoeff(), 1e-8 * (1.0 + Ht.cwiseAbs().maxCoeff()));
    // RK4 commutes with the change of variables.
    ASSERT_TRUE(base->rk4_jacobian(x, u, 0.25, 2, p, J));
    ASSERT_TRUE(m.rk4_jacobian(xt, ut, 0.25, 2, pt, Jt));
    EXPECT_LT((pt - p.cwiseQuotient(sx)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((Jt - sx.cwiseInverse().asDiagonal() * J * s.asDiagonal()).cwiseAbs().maxCoeff(), 1e-10);
    ASSERT_TRUE(base->rk4_hessian(x, u, 0.25, 2, lt.cwiseQuotient(sx), H));
    ASSERT_TRUE(m.rk4_hessian(xt, ut, 0.25, 2, lt, Ht));
    EXPECT_LT((Ht - s.asDiagonal() * H * s.asDiagonal()).cwiseAbs().maxCoeff(), 1e-8 * (1.0 + Ht.cwiseAbs().maxCoeff()));
    // The scaled model's own Jacobian against central differences of its values.
    ASSERT_TRUE(m.jacobian(xt, ut, ft, Jt));
    for (Index c = 0; c < nz; ++c) {
      Vector xp = xt, up = ut, xm = xt, um = ut, fp(3), fm(3);
      (c < 3 ? xp[c] : up[c - 3]) += 1e-6;
      (c < 3 ? xm[c] : um[c - 3]) -= 1e-6;
      ASSERT_TRUE(m.eval(xp, up, fp));
      ASSERT_TRUE(m.eval(xm, um, fm));
      EXPECT_LT(((fp - fm) / 2e-6 - Jt.col(c)).cwiseAbs().maxCoeff(), 1e-5 * (1.0 + Jt.col(c).cwiseAbs().maxCoeff()));
    }
  }
}

TEST(Scaling, ScaledStageFunctionKeepsItsOutputs) {
  auto base = std::make_shared<AdStageFunction<Product>>();
  const Vector sx = (Vector(3) << 2.0, 300.0, 0.5).finished(), su = (Vector(2) << 10.0, 0.1).finished();
  const ScaledStageFunction h(base, sx, su);
  const Vector xt = (Vector(3) << 0.7, 1.1, -0.4).finished(), ut = (Vector(2) << 0.3, 1.2).finished();
  const Vector s = (Vector(5) << sx, su).finished(), lambda = (Vector(2) << 0.6, -1.3).finished();
  Vector y(2), yt(2);
  Matrix J(2, 5), Jt(2, 5), H(5, 5), Ht(5, 5);
  ASSERT_TRUE(base->jacobian(xt.cwiseProduct(sx), ut.cwiseProduct(su), y, J));
  ASSERT_TRUE(h.jacobian(xt, ut, yt, Jt));
  EXPECT_LT((yt - y).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_LT((Jt - J * s.asDiagonal()).cwiseAbs().maxCoeff(), 1e-12);
  ASSERT_TRUE(base->hessian(xt.cwiseProduct(sx), ut.cwiseProduct(su), lambda, H));
  ASSERT_TRUE(h.hessian(xt, ut, lambda, Ht));
  EXPECT_LT((Ht - s.asDiagonal() * H * s.asDiagonal()).cwiseAbs().maxCoeff(), 1e-10);
}

OcpProblem cstr_problem() {
  OcpProblem p;
  p.model = make_builtin_model("cstr");
  p.N = 5;
  p.Ts = 0.25;
  p.Q = Matrix::Identity(3, 3);
  p.R = Matrix::Identity(2, 2);
  p.xs = (Vector(3) << 0.8778, 324.5, 0.0).finished();
  p.us = (Vector(2) << 300.0, 0.1).finished();
  p.x_min = (Vector(3) << -kInf, 280.0, 0.0).finished();
  p.x_max = (Vector(3) << kInf, 400.0, 2.0).finished();
  p.fill_defaults();
  return p;
}

TEST(Scaling, AutomaticScalesAreTheReferencesThenTheBoundsThenOne) {
  OcpProblem p = cstr_problem();
  p.xs[0] = 0.0;  // no reference, no bound: 1
  ScalingOptions o;
  o.mode = ScalingMode::Automatic;
  Vector sx, su;
  scaling_factors(p, o, sx, su);
  EXPECT_DOUBLE_EQ(sx[0], 1.0);
  EXPECT_DOUBLE_EQ(sx[1], 324.5);
  EXPECT_DOUBLE_EQ(sx[2], 1.0);  // xs 0: half the bounds' width
  EXPECT_DOUBLE_EQ(su[0], 300.0);
  EXPECT_DOUBLE_EQ(su[1], 0.1);
  o.mode = ScalingMode::None;
  scaling_factors(p, o, sx, su);
  EXPECT_TRUE(sx.isOnes() && su.isOnes());
}

TEST(Scaling, TheScaledProblemIsTheSameProblemAndBadScalesAreRefused) {
  const OcpProblem p = cstr_problem();
  const Vector sx = (Vector(3) << 0.9, 320.0, 0.7).finished(), su = (Vector(2) << 300.0, 0.1).finished();
  const OcpProblem q = scale_problem(p, sx, su);
  const Vector x = (Vector(3) << 0.8, 330.0, 0.6).finished(), u = (Vector(2) << 290.0, 0.09).finished();
  EXPECT_NEAR(q.stage_cost(x.cwiseQuotient(sx), u.cwiseQuotient(su)), p.stage_cost(x, u), 1e-9);
  EXPECT_DOUBLE_EQ(q.x_min[1], 280.0 / 320.0);
  Vector bad = sx;
  bad[1] = 0.0;
  EXPECT_THROW(scale_problem(p, bad, su), SetupError);
  ScalingOptions given;
  given.mode = ScalingMode::Given;
  given.x = Vector::Ones(2);  // wrong size
  given.u = su;
  Vector a, b;
  EXPECT_THROW(scaling_factors(p, given, a, b), SetupError);
  OcpProblem soft = p;
  soft.soft_state_bounds = true;
  EXPECT_THROW(scale_problem(soft, sx, su), SetupError);
}

}  // namespace
}  // namespace nmpc
