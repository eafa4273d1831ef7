#include "nmpc/model/dual.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace nmpc {
namespace {

using D = Dual<double, 2>;

TEST(Dual, ArithmeticAndElementaryFunctionsFollowTheChainRule) {
  const double a = 0.7, b = -1.3;
  const D x(a, 0), y(b, 1);
  const D z = x * y + sin(x) / (2.0 + y * y) - exp(x * 0.5) + sqrt(x + 3.0) - log(x + 1.0) * tanh(y) + pow(x, 3.0);
  const double g = 2.0 + b * b;
  const double dzdx = b + std::cos(a) / g - 0.5 * std::exp(0.5 * a) + 0.5 / std::sqrt(a + 3.0) -
                      std::tanh(b) / (a + 1.0) + 3.0 * a * a;
  const double dzdy = a - std::sin(a) * 2.0 * b / (g * g) - std::log(a + 1.0) * (1.0 - std::tanh(b) * std::tanh(b));
  EXPECT_NEAR(z.v, a * b + std::sin(a) / g - std::exp(0.5 * a) + std::sqrt(a + 3.0) -
                       std::log(a + 1.0) * std::tanh(b) + a * a * a, 1e-15);
  EXPECT_NEAR(z.d[0], dzdx, 1e-14);
  EXPECT_NEAR(z.d[1], dzdy, 1e-14);
}

TEST(Dual, NestedDualsGiveSecondDerivatives) {
  using D1 = Dual<double, 2>;
  using D2 = Dual<D1, 2>;
  const double a = 0.4, b = 1.1;
  const D2 x(D1(a, 0), 0), y(D1(b, 1), 1);
  const D2 z = x * x * y + exp(x * y) - 1.0 / y;  // z = a^2 b + e^{ab} - 1/b
  const double e = std::exp(a * b);
  EXPECT_NEAR(z.d[0].d[0], 2.0 * b + b * b * e, 1e-13);            // z_aa
  EXPECT_NEAR(z.d[0].d[1], 2.0 * a + e + a * b * e, 1e-13);        // z_ab
  EXPECT_NEAR(z.d[1].d[0], z.d[0].d[1], 1e-15);                    // symmetric
  EXPECT_NEAR(z.d[1].d[1], a * a * e - 2.0 / (b * b * b), 1e-13);  // z_bb
}

TEST(Dual, DivisionByDualAndConstants) {
  const D x(2.0, 0), y(4.0, 1);
  const D q = x / y;
  EXPECT_DOUBLE_EQ(q.v, 0.5);
  EXPECT_DOUBLE_EQ(q.d[0], 0.25);
  EXPECT_DOUBLE_EQ(q.d[1], -2.0 / 16.0);
  const D r = 3.0 / x;
  EXPECT_DOUBLE_EQ(r.d[0], -3.0 / 4.0);
  const D s = 1.0 - x;
  EXPECT_DOUBLE_EQ(s.v, -1.0);
  EXPECT_DOUBLE_EQ(s.d[0], -1.0);
}

}  // namespace
}  // namespace nmpc
