// SecondOrder<N> against nested duals (an independent implementation of the same derivatives)
// and against closed-form second derivatives, over every elementary function and mixed operation;
// OdeModel's Hessians (SecondOrder through the model and RK4) say when an entry is not finite.
#include "nmpc/model/second_order.hpp"
#include "nmpc/problems/van_der_pol.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace nmpc {
namespace {

// A function of three variables touching every operation both types define.
template <class T>
T every_operation(const T& x, const T& y, const T& z) {
  T r = x * y - z / (2.0 + y * y) + sin(x) * cos(z) - exp(0.3 * x * z) + sqrt(3.0 + x * x);
  r += log(2.0 + z * z) * tanh(y) + pow(4.0 + y, 1.5) - atan(x - z) + tan(0.2 * y);
  r -= 2.0 / (3.0 + x * x) + (1.0 - y) * 0.5 - x / 4.0 + (-z) + 1.0 + x;
  r *= 1.0 + 0.1 * z;
  return r;
}

TEST(SecondOrder, GivesTheSameDerivativesAsNestedDuals) {
  using S = SecondOrder<3>;
  using D1 = Dual<double, 3>;
  using D2 = Dual<D1, 3>;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    const double a[3] = {U(rng), U(rng), U(rng)};
    const S s = every_operation(S(a[0], 0), S(a[1], 1), S(a[2], 2));
    const D2 d = every_operation(D2(D1(a[0], 0), 0), D2(D1(a[1], 1), 1), D2(D1(a[2], 2), 2));
    const double scale = std::max(1.0, std::abs(d.v.v));
    EXPECT_NEAR(s.v, d.v.v, 1e-14 * scale);
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(s.g[i], d.v.d[i], 1e-13 * scale) << "gradient " << i;
      for (int j = 0; j < 3; ++j) EXPECT_NEAR(s.hessian(i, j), d.d[i].d[j], 1e-12 * scale) << i << "," << j;
    }
  }
}

TEST(SecondOrder, MatchesClosedFormSecondDerivatives) {
  using S = SecondOrder<2>;
  const double a = 0.4, b = 1.1;
  const S x(a, 0), y(b, 1);
  const S z = x * x * y + exp(x * y) - 1.0 / y;  // z = a^2 b + e^{ab} - 1/b
  const double e = std::exp(a * b);
  EXPECT_NEAR(z.g[0], 2.0 * a * b + b * e, 1e-14);
  EXPECT_NEAR(z.g[1], a * a + a * e + 1.0 / (b * b), 1e-14);
  EXPECT_NEAR(z.hessian(0, 0), 2.0 * b + b * b * e, 1e-13);
  EXPECT_NEAR(z.hessian(1, 0), 2.0 * a + e + a * b * e, 1e-13);
  EXPECT_EQ(z.hessian(0, 1), z.hessian(1, 0));
  EXPECT_NEAR(z.hessian(1, 1), a * a * e - 2.0 / (b * b * b), 1e-13);
  // Quotient of two variables: d2(x/y)/dy2 = 2x/y^3, d2/dxdy = -1/y^2, d2/dx2 = 0.
  const S q = x / y;
  EXPECT_NEAR(q.hessian(1, 1), 2.0 * a / (b * b * b), 1e-14);
  EXPECT_NEAR(q.hessian(1, 0), -1.0 / (b * b), 1e-14);
  EXPECT_EQ(q.hessian(0, 0), 0.0);
  EXPECT_EQ(value_of(q), a / b);
}

// sqrt(x1) u: its second derivative in x1 is infinite at x1 = 0.
struct SqrtInput {
  static constexpr int nx = 2;
  static constexpr int nu = 1;
  static ModelInfo info() {  // VdP's names: the same sizes
    ModelInfo i = problems::VanDerPol::info();
    i.name = "sqrt-input";
    return i;
  }
  template <class T>
  void operator()(const T* x, const T* u, const double* /*p*/, T* xdot) const {
    xdot[0] = sqrt(x[0]) * u[0];
    xdot[1] = x[1] * x[1];
  }
};

// OdeModel's Hessians are checked entry by entry: a non-finite one makes them return false, a
// finite one true, whichever multiplier weights it.
TEST(OdeModel, HessiansSayWhenAnEntryIsNotFinite) {
  const OdeModel<SqrtInput> m;
  Matrix H(3, 3);
  Vector x(2), u(1), lambda(2);
  x << 0.25, 1.0;
  u << 2.0;
  lambda << 1.0, -0.5;
  EXPECT_TRUE(m.hessian(x, u, lambda, H));
  EXPECT_DOUBLE_EQ(H(0, 0), -0.25 * std::pow(0.25, -1.5) * 2.0);  // d2(sqrt(x1) u)/dx1^2
  EXPECT_DOUBLE_EQ(H(1, 1), -1.0);                                  // -0.5 d2(x2^2)/dx2^2
  EXPECT_TRUE(H.allFinite());
  EXPECT_TRUE(m.rk4_hessian(x, u, 0.1, 2, lambda, H));
  EXPECT_TRUE(H.allFinite());
  x[0] = 0.0;
  EXPECT_FALSE(m.hessian(x, u, lambda, H));
  EXPECT_FALSE(m.rk4_hessian(x, u, 0.1, 2, lambda, H));
  x[0] = 0.25;
  lambda[1] = std::numeric_limits<double>::infinity();  // weights the finite x2 terms
  EXPECT_FALSE(m.hessian(x, u, lambda, H));
  lambda[1] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(m.rk4_hessian(x, u, 0.1, 2, lambda, H));
}

}  // namespace
}  // namespace nmpc
