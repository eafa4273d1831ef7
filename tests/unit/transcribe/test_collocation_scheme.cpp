#include "nmpc/transcribe/collocation_scheme.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace nmpc {
namespace {

TEST(CollocationScheme, LegendreDegree3PointsAreTheKnownGaussPoints) {
  CollocationScheme s(3, CollocationPoints::Legendre);
  ASSERT_EQ(s.tau.size(), 4);
  // (5 - sqrt 15) / 10, 1/2, (5 + sqrt 15) / 10: the paper prints 0.112702, 0.5, 0.887298.
  EXPECT_NEAR(s.tau[0], 0.0, 0.0);
  EXPECT_NEAR(s.tau[1], (5.0 - std::sqrt(15.0)) / 10.0, 1e-15);
  EXPECT_NEAR(s.tau[2], 0.5, 1e-15);
  EXPECT_NEAR(s.tau[3], (5.0 + std::sqrt(15.0)) / 10.0, 1e-15);
  EXPECT_NEAR(s.tau[1], 0.112702, 5e-7);
  EXPECT_NEAR(s.tau[3], 0.887298, 5e-7);
}

TEST(CollocationScheme, LegendreDegree3CoefficientsAreTheKnownValues) {
  CollocationScheme s(3, CollocationPoints::Legendre);
  // The well-known Legendre-3 continuity coefficients D = [-1, 5/3, -4/3, 5/3]
  // (D(0) = L_0(1) = prod(1 - t_i) / prod(-t_i) = (1/20) / (-1/20)).
  EXPECT_NEAR(s.D[0], -1.0, 1e-13);
  EXPECT_NEAR(s.D[1], 5.0 / 3.0, 1e-13);
  EXPECT_NEAR(s.D[2], -4.0 / 3.0, 1e-13);
  EXPECT_NEAR(s.D[3], 5.0 / 3.0, 1e-13);
  EXPECT_NEAR(s.D.sum(), 1.0, 1e-13);
  // Gauss-Legendre weights 5/18, 8/18, 5/18, and none on tau_0.
  EXPECT_NEAR(s.B[0], 0.0, 1e-14);
  EXPECT_NEAR(s.B[1], 5.0 / 18.0, 1e-14);
  EXPECT_NEAR(s.B[2], 8.0 / 18.0, 1e-14);
  EXPECT_NEAR(s.B[3], 5.0 / 18.0, 1e-14);
  // C(0, j) = L_0'(tau_j) with L_0(t) = -20 (t - t1)(t - 1/2)(t - t3): [-12, -6, 3, -6].
  EXPECT_NEAR(s.C(0, 0), -12.0, 1e-11);
  EXPECT_NEAR(s.C(0, 1), -6.0, 1e-11);
  EXPECT_NEAR(s.C(0, 2), 3.0, 1e-11);
  EXPECT_NEAR(s.C(0, 3), -6.0, 1e-11);
  // Each column differentiates a constant to zero.
  EXPECT_NEAR(s.C.colwise().sum().cwiseAbs().maxCoeff(), 0.0, 1e-11);
}

TEST(CollocationScheme, RadauDegree3PointsAreTheKnownRadauIIAPoints) {
  CollocationScheme s(3, CollocationPoints::Radau);
  EXPECT_NEAR(s.tau[1], (4.0 - std::sqrt(6.0)) / 10.0, 1e-15);
  EXPECT_NEAR(s.tau[2], (4.0 + std::sqrt(6.0)) / 10.0, 1e-15);
  EXPECT_EQ(s.tau[3], 1.0);
  // The end point is a collocation point: the continuity coefficients select it.
  EXPECT_NEAR(s.D[3], 1.0, 1e-13);
  EXPECT_NEAR(s.D.head(3).cwiseAbs().maxCoeff(), 0.0, 1e-13);
  // Radau IIA weights: (16 - sqrt 6)/36, (16 + sqrt 6)/36, 1/9.
  EXPECT_NEAR(s.B[1], (16.0 - std::sqrt(6.0)) / 36.0, 1e-14);
  EXPECT_NEAR(s.B[2], (16.0 + std::sqrt(6.0)) / 36.0, 1e-14);
  EXPECT_NEAR(s.B[3], 1.0 / 9.0, 1e-14);
}

// For every degree and both families, C, D and B are exact on polynomials of degree <= d.
TEST(CollocationScheme, CoefficientsAreExactOnPolynomialsUpToDegreeD) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> coef(-1.0, 1.0);
  for (CollocationPoints pts : {CollocationPoints::Legendre, CollocationPoints::Radau}) {
    for (int d = 1; d <= 9; ++d) {
      CollocationScheme s(d, pts);
      Vector a(d + 1);  // p(t) = sum a_i t^i
      for (int i = 0; i <= d; ++i) a[i] = coef(rng);
      auto p = [&](double t) { double v = 0; for (int i = d; i >= 0; --i) v = v * t + a[i]; return v; };
      auto dp = [&](double t) { double v = 0; for (int i = d; i >= 1; --i) v = v * t + i * a[i]; return v; };
      double integral = 0;
      for (int i = 0; i <= d; ++i) integral += a[i] / (i + 1);
      double end = 0, quad = 0;
      for (int r = 0; r <= d; ++r) {
        end += s.D[r] * p(s.tau[r]);
        quad += s.B[r] * p(s.tau[r]);
      }
      EXPECT_NEAR(end, p(1.0), 1e-10) << "d = " << d;
      EXPECT_NEAR(quad, integral, 1e-11) << "d = " << d;
      for (int j = 1; j <= d; ++j) {
        double deriv = 0;
        for (int r = 0; r <= d; ++r) deriv += s.C(r, j) * p(s.tau[r]);
        EXPECT_NEAR(deriv, dp(s.tau[j]), 1e-9) << "d = " << d << ", j = " << j;
      }
      for (int j = 1; j <= d; ++j) {
        EXPECT_GT(s.tau[j], s.tau[j - 1]);
        EXPECT_LE(s.tau[j], 1.0);
      }
    }
  }
}

TEST(CollocationScheme, RejectsDegreesOutsideOneToNine) {
  EXPECT_THROW(CollocationScheme(0, CollocationPoints::Legendre), SetupError);
  EXPECT_THROW(CollocationScheme(10, CollocationPoints::Radau), SetupError);
  EXPECT_THROW(parse_collocation_points("chebyshev"), SetupError);
}

}  // namespace
}  // namespace nmpc
