// Every built-in model: AD Jacobians and Hessians of f and of the RK4 map against central finite
// differences, at seeded random points around each model's operating region.
#include "nmpc/model/model.hpp"
#include "support/tolerances.hpp"

#include <gtest/gtest.h>

#include <random>

namespace nmpc {
namespace {

struct Region {
  std::string model;
  Vector x_center, x_spread, u_center, u_spread;
};

std::vector<Region> regions() {
  return {
      {"van-der-pol", Vector::Zero(2), Vector::Constant(2, 2.0), Vector::Zero(1), Vector::Constant(1, 1.0)},
      {"cstr", (Vector(3) << 0.5, 320.0, 0.5).finished(), (Vector(3) << 0.4, 30.0, 0.2).finished(),
       (Vector(2) << 300.0, 0.1).finished(), (Vector(2) << 15.0, 0.015).finished()},
  };
}

Vector random_point(std::mt19937& rng, const Vector& c, const Vector& s) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Vector v(c.size());
  for (Index i = 0; i < c.size(); ++i) v[i] = c[i] + s[i] * U(rng);
  return v;
}

// F(z) -> R^nx with z = (x, u); central differences with a step relative to each variable's scale.
template <class F>
Matrix fd_jacobian(F f, const Vector& z, const Vector& scale, int nout) {
  Matrix J(nout, z.size());
  for (Index c = 0; c < z.size(); ++c) {
    const double h = 1e-6 * scale[c];
    Vector zp = z, zm = z;
    zp[c] += h;
    zm[c] -= h;
    J.col(c) = (f(zp) - f(zm)) / (2.0 * h);
  }
  return J;
}

double relative_error(const Matrix& a, const Matrix& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff());
}

class ModelDerivatives : public ::testing::TestWithParam<Region> {};

TEST_P(ModelDerivatives, JacobianAndHessianOfFMatchFiniteDifferences) {
  const Region& reg = GetParam();
  auto model = make_builtin_model(reg.model);
  const int nx = model->nx(), nu = model->nu();
  std::mt19937 rng(7);
  Vector scale(nx + nu);
  scale << reg.x_spread, reg.u_spread;
  for (int trial = 0; trial < 20; ++trial) {
    Vector z(nx + nu);
    z << random_point(rng, reg.x_center, reg.x_spread), random_point(rng, reg.u_center, reg.u_spread);
    const Vector lambda = random_point(rng, Vector::Zero(nx), Vector::Ones(nx));
    auto f = [&](const Vector& zz) {
      Vector out(nx);
      EXPECT_TRUE(model->eval(zz.head(nx), zz.tail(nu), out));
      return out;
    };
    Vector xdot(nx);
    Matrix J(nx, nx + nu), H(nx + nu, nx + nu);
    ASSERT_TRUE(model->jacobian(z.head(nx), z.tail(nu), xdot, J));
    EXPECT_LT(relative_error(xdot, f(z)), 1e-15);
    EXPECT_LT(relative_error(J, fd_jacobian(f, z, scale, nx)), test::kFiniteDifferenceFirst) << reg.model;
    // Hessian of lambda' f: finite differences of the AD gradient lambda' J.
    auto grad = [&](const Vector& zz) {
      Vector y(nx);
      Matrix Jz(nx, nx + nu);
      EXPECT_TRUE(model->jacobian(zz.head(nx), zz.tail(nu), y, Jz));
      return Vector(Jz.transpose() * lambda);
    };
    ASSERT_TRUE(model->hessian(z.head(nx), z.tail(nu), lambda, H));
    EXPECT_LT((H - H.transpose()).cwiseAbs().maxCoeff(), 1e-12 * std::max(1.0, H.cwiseAbs().maxCoeff()));
    EXPECT_LT(relative_error(H, fd_jacobian(grad, z, scale, nx + nu)), test::kFiniteDifferenceSecond) << reg.model;
  }
}

TEST_P(ModelDerivatives, JacobianAndHessianOfRk4MapMatchFiniteDifferences) {
  const Region& reg = GetParam();
  auto model = make_builtin_model(reg.model);
  const int nx = model->nx(), nu = model->nu();
  std::mt19937 rng(11);
  Vector scale(nx + nu);
  scale << reg.x_spread, reg.u_spread;
  for (int M : {1, 3}) {
    for (int trial = 0; trial < 10; ++trial) {
      Vector z(nx + nu);
      z << random_point(rng, reg.x_center, reg.x_spread), random_point(rng, reg.u_center, reg.u_spread);
      const Vector lambda = random_point(rng, Vector::Zero(nx), Vector::Ones(nx));
      const double h = 0.25;
      auto phi = [&](const Vector& zz) {
        Vector out(nx);
        EXPECT_TRUE(model->rk4(zz.head(nx), zz.tail(nu), h, M, out));
        return out;
      };
      Vector xn(nx);
      Matrix J(nx, nx + nu), H(nx + nu, nx + nu);
      ASSERT_TRUE(model->rk4_jacobian(z.head(nx), z.tail(nu), h, M, xn, J));
      EXPECT_LT(relative_error(xn, phi(z)), 1e-15);
      EXPECT_LT(relative_error(J, fd_jacobian(phi, z, scale, nx)), test::kFiniteDifferenceFirst);
      auto grad = [&](const Vector& zz) {
        Vector y(nx);
        Matrix Jz(nx, nx + nu);
        EXPECT_TRUE(model->rk4_jacobian(zz.head(nx), zz.tail(nu), h, M, y, Jz));
        return Vector(Jz.transpose() * lambda);
      };
      ASSERT_TRUE(model->rk4_hessian(z.head(nx), z.tail(nu), h, M, lambda, H));
      EXPECT_LT(relative_error(H, fd_jacobian(grad, z, scale, nx + nu)), test::kFiniteDifferenceSecond);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(BuiltinModels, ModelDerivatives, ::testing::ValuesIn(regions()),
                         [](const auto& param_info) { return param_info.param.model == "cstr" ? std::string("cstr") : std::string("van_der_pol"); });

TEST(Model, NonFiniteEvaluationIsReportedNotThrown) {
  auto cstr = make_builtin_model("cstr");
  Vector x(3), u(2), xdot(3);
  x << 0.5, 320.0, 0.0;  // zero level: division by zero
  u << 300.0, 0.1;
  EXPECT_FALSE(cstr->eval(x, u, xdot));
  Matrix J(3, 5);
  EXPECT_FALSE(cstr->jacobian(x, u, xdot, J));
}

TEST(Model, ParametersCanBeOverriddenByNameAndUnknownNamesAreRefused) {
  auto cstr = make_builtin_model("cstr");
  EXPECT_DOUBLE_EQ(cstr->parameter("F0"), 0.1);
  cstr->set_parameter("F0", 0.12);
  EXPECT_DOUBLE_EQ(cstr->parameter("F0"), 0.12);
  Vector x(3), u(2), xdot(3);
  x << 0.5, 320.0, 0.5;
  u << 300.0, 0.1;
  ASSERT_TRUE(cstr->eval(x, u, xdot));
  const double area = 3.14159265358979323846 * 0.219 * 0.219;
  EXPECT_NEAR(xdot[2], (0.12 - 0.1) / area, 1e-14);
  EXPECT_THROW(cstr->set_parameter("F00", 1.0), SetupError);
  EXPECT_THROW(make_builtin_model("pendulum"), SetupError);
}

}  // namespace
}  // namespace nmpc
