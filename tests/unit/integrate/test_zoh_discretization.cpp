// The zero-order-hold discretization against closed forms and against a fine RK4 simulation of
// the affine model.
#include "nmpc/integrate/zoh_discretization.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace nmpc {
namespace {

TEST(ZohDiscretization, ScalarSystemMatchesClosedForm) {
  ZohDiscretization zoh(1, 1);
  for (double a : {-3.0, -0.1, 0.5, 2.0}) {
    Matrix A(1, 1), B(1, 1), Ad(1, 1), Bd(1, 1);
    Vector e(1), fd(1);
    A << a;
    B << 2.0;
    e << 0.3;
    const double T = 0.7;
    ASSERT_TRUE(zoh.discretize(A, B, e, T, Ad, Bd, fd));
    const double phi = std::exp(a * T), gamma = (phi - 1.0) / a;
    EXPECT_NEAR(Ad(0, 0), phi, 1e-14 * phi);
    EXPECT_NEAR(Bd(0, 0), 2.0 * gamma, 1e-14 * std::abs(gamma) * 2);
    EXPECT_NEAR(fd(0), 0.3 * gamma, 1e-14 * std::abs(gamma));
  }
}

TEST(ZohDiscretization, IntegratorChainAndRotationMatchClosedForms) {
  ZohDiscretization zoh(2, 1);
  Matrix A(2, 2), B(2, 1), Ad(2, 2), Bd(2, 1);
  Vector e = Vector::Zero(2), fd(2);
  // Double integrator: Ad = [[1, T], [0, 1]], Bd = [T^2/2, T].
  A << 0, 1, 0, 0;
  B << 0, 1;
  const double T = 0.25;
  ASSERT_TRUE(zoh.discretize(A, B, e, T, Ad, Bd, fd));
  EXPECT_NEAR((Ad - (Matrix(2, 2) << 1, T, 0, 1).finished()).cwiseAbs().maxCoeff(), 0.0, 1e-15);
  EXPECT_NEAR(Bd(0, 0), T * T / 2, 1e-16);
  EXPECT_NEAR(Bd(1, 0), T, 1e-16);
  // Rotation with a large rate (exercises scaling and squaring): Ad = [[cos, sin], [-sin, cos]].
  const double w = 40.0;
  A << 0, w, -w, 0;
  ASSERT_TRUE(zoh.discretize(A, B, e, T, Ad, Bd, fd));
  EXPECT_NEAR(Ad(0, 0), std::cos(w * T), 1e-12);
  EXPECT_NEAR(Ad(0, 1), std::sin(w * T), 1e-12);
  EXPECT_NEAR(Ad(1, 0), -std::sin(w * T), 1e-12);
}

TEST(ZohDiscretization, RandomAffineModelsMatchAFineSimulation) {
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  for (int nx : {1, 2, 3, 4, 5, 6, 7}) {  // the fixed-size blocks (2 .. 6) and the general ones
    const int nu = 2;
    ZohDiscretization zoh(nx, nu);
    for (int trial = 0; trial < 5; ++trial) {
      Matrix A(nx, nx), B(nx, nu), Ad(nx, nx), Bd(nx, nu);
      Vector e(nx), fd(nx), x(nx), u(nu);
      for (Index i = 0; i < A.size(); ++i) A.data()[i] = n01(rng);
      for (Index i = 0; i < B.size(); ++i) B.data()[i] = n01(rng);
      for (int i = 0; i < nx; ++i) e[i] = n01(rng), x[i] = n01(rng);
      for (int i = 0; i < nu; ++i) u[i] = n01(rng);
      const double T = 0.5;
      ASSERT_TRUE(zoh.discretize(A, B, e, T, Ad, Bd, fd));
      // RK4 with 4000 steps on x' = A x + B u + e: error ~1e-15 relative.
      Vector y = x;
      const int M = 4000;
      const double h = T / M;
      auto f = [&](const Vector& z) { return Vector(A * z + B * u + e); };
      for (int s = 0; s < M; ++s) {
        const Vector k1 = f(y), k2 = f(y + 0.5 * h * k1), k3 = f(y + 0.5 * h * k2), k4 = f(y + h * k3);
        y += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
      }
      const Vector zoh_next = Ad * x + Bd * u + fd;
      EXPECT_LT((zoh_next - y).cwiseAbs().maxCoeff(), 1e-10 * std::max(1.0, y.cwiseAbs().maxCoeff()))
          << "nx = " << nx;
    }
  }
}

// discretize() runs the exponential on the nx x nx blocks; expm() on the whole 2 nx matrix is the
// reference: the same algorithm, so the two agree to rounding, also where the norm of Ts A needs
// many squarings (scales up to 1e3: up to 12 of them).
TEST(ZohDiscretization, BlockExponentialEqualsTheFullOne) {
  std::mt19937 rng(17);
  std::normal_distribution<double> n01;
  for (int nx : {1, 2, 3, 4, 5, 6, 8}) {
    const int nu = 2;
    ZohDiscretization zoh(nx, nu);
    for (double size : {1e-3, 0.3, 3.0, 30.0, 1e3}) {
      Matrix A(nx, nx), B = Matrix::Identity(nx, nu), Ad(nx, nx), Bd(nx, nu);
      Vector e = Vector::Zero(nx), fd(nx);
      for (Index i = 0; i < A.size(); ++i) A.data()[i] = size * n01(rng);
      A.diagonal().array() -= size;  // stable at large sizes (finite exponentials)
      const double T = 0.25;
      ASSERT_TRUE(zoh.discretize(A, B, e, T, Ad, Bd, fd));
      Matrix M = Matrix::Zero(2 * nx, 2 * nx), E(2 * nx, 2 * nx);
      M.topLeftCorner(nx, nx) = T * A;
      M.topRightCorner(nx, nx) = T * Matrix::Identity(nx, nx);
      ASSERT_TRUE(zoh.expm(M, E));
      const Matrix Id = E.topRightCorner(nx, nx);
      const double scale = std::max(1.0, E.cwiseAbs().maxCoeff());
      EXPECT_LT((Ad - E.topLeftCorner(nx, nx)).cwiseAbs().maxCoeff(), 1e-12 * scale) << nx << " " << size;
      EXPECT_LT((Bd - Id * B).cwiseAbs().maxCoeff(), 1e-12 * scale) << nx << " " << size;
    }
  }
}

TEST(ZohDiscretization, NonFiniteInputIsReported) {
  ZohDiscretization zoh(1, 1);
  Matrix A(1, 1), B(1, 1), Ad(1, 1), Bd(1, 1);
  Vector e(1), fd(1);
  A << std::nan("");
  B << 1.0;
  e << 0.0;
  EXPECT_FALSE(zoh.discretize(A, B, e, 0.1, Ad, Bd, fd));
}

}  // namespace
}  // namespace nmpc
