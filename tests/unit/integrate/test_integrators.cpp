// RK4's order and CVODES' accuracy, against closed-form solutions.
#include "nmpc/integrate/cvodes_integrator.hpp"
#include "nmpc/model/ode_model.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace nmpc {
namespace {

// Harmonic oscillator with a constant force: x1' = x2, x2' = -w^2 x1 + u. Closed form:
// x1(t) = u/w^2 + (x1(0) - u/w^2) cos(wt) + x2(0)/w sin(wt).
struct ForcedOscillator {
  static constexpr int nx = 2, nu = 1;
  static ModelInfo info() {
    ModelInfo i;
    i.name = "forced-oscillator";
    i.state_names = {"p", "v"};
    i.state_units = {"", ""};
    i.control_names = {"u"};
    i.control_units = {""};
    i.parameter_names = {"w"};
    i.parameter_values = {2.0};
    return i;
  }
  template <class T>
  void operator()(const T* x, const T* u, const double* p, T* xdot) const {
    xdot[0] = x[1];
    xdot[1] = -p[0] * p[0] * x[0] + u[0];
  }
};

Vector exact(const Vector& x0, double u, double w, double t) {
  const double c = u / (w * w);
  Vector x(2);
  x[0] = c + (x0[0] - c) * std::cos(w * t) + x0[1] / w * std::sin(w * t);
  x[1] = -(x0[0] - c) * w * std::sin(w * t) + x0[1] * std::cos(w * t);
  return x;
}

// Logistic growth x' = x (1 - x) (nonlinear), closed form x(t) = 1 / (1 + (1/x0 - 1) e^{-t}).
struct Logistic {
  static constexpr int nx = 1, nu = 1;
  static ModelInfo info() {
    ModelInfo i;
    i.name = "logistic";
    i.state_names = {"x"};
    i.state_units = {""};
    i.control_names = {"u"};
    i.control_units = {""};
    return i;
  }
  template <class T>
  void operator()(const T* x, const T* u, const double*, T* xdot) const {
    xdot[0] = x[0] * (1.0 - x[0]) + 0.0 * u[0];
  }
};

TEST(Rk4, GlobalErrorIsFourthOrder) {
  OdeModel<Logistic> model;
  Vector x0(1), u(1), x(1);
  x0 << 0.1;
  u << 0.0;
  const double T = 2.0;
  const double truth = 1.0 / (1.0 + (1.0 / 0.1 - 1.0) * std::exp(-T));
  double previous = 0.0;
  for (int M : {16, 32, 64, 128}) {  // h = 0.125 .. 0.016: the asymptotic range
    ASSERT_TRUE(model.rk4(x0, u, T, M, x));
    const double err = std::abs(x[0] - truth);
    if (previous > 0.0) {
      const double order = std::log2(previous / err);
      EXPECT_NEAR(order, 4.0, 0.1) << "M = " << M;
    }
    previous = err;
  }
}

TEST(Rk4, MatchesClosedFormOnTheForcedOscillator) {
  OdeModel<ForcedOscillator> model;
  Vector x0(2), u(1), x(2);
  x0 << 0.3, -0.5;
  u << 1.5;
  ASSERT_TRUE(model.rk4(x0, u, 1.0, 200, x));
  EXPECT_LT((x - exact(x0, 1.5, 2.0, 1.0)).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Cvodes, MatchesClosedFormToItsTolerance) {
  OdeModel<ForcedOscillator> model;
  CvodesIntegrator plant(model, {.rtol = 1e-10, .atol = 1e-10});
  Vector x0(2), u(1), x(2);
  x0 << 0.3, -0.5;
  u << 1.5;
  for (double dt : {0.01, 0.25, 3.0}) {
    const IntegrationResult r = plant.integrate(x0, u, dt, x);
    ASSERT_TRUE(r.ok) << r.message;
    // CVODES controls the local error: over about one period the global error stays within
    // a few hundred times the tolerance.
    EXPECT_LT((x - exact(x0, 1.5, 2.0, dt)).cwiseAbs().maxCoeff(), 5e-8) << "dt = " << dt;
  }
  // The nonlinear logistic equation, at the plant's default tolerance 1e-8.
  OdeModel<Logistic> logistic;
  CvodesIntegrator plant2(logistic);
  Vector y0(1), uu(1), y(1);
  y0 << 0.1;
  uu << 0.0;
  ASSERT_TRUE(plant2.integrate(y0, uu, 2.0, y).ok);
  EXPECT_NEAR(y[0], 1.0 / (1.0 + 9.0 * std::exp(-2.0)), 1e-7);
}

TEST(Cvodes, RepeatedCallsRestartFromTheGivenState) {
  OdeModel<ForcedOscillator> model;
  CvodesIntegrator plant(model);
  Vector x0(2), u(1), a(2), b(2);
  x0 << 1.0, 0.0;
  u << 0.0;
  ASSERT_TRUE(plant.integrate(x0, u, 0.5, a).ok);
  ASSERT_TRUE(plant.integrate(x0, u, 0.5, b).ok);
  EXPECT_EQ(a, b);
}

TEST(Cvodes, FailureIsReportedNotThrown) {
  OdeModel<Logistic> model;
  CvodesIntegrator plant(model, {.rtol = 1e-8, .atol = 1e-8, .max_steps = 50});
  Vector y0(1), u(1), y(1);
  y0 << -1.0;  // x' = x (1 - x) from x0 = -1 blows up in finite time (t = ln 2)
  u << 0.0;
  const IntegrationResult r = plant.integrate(y0, u, 5.0, y);
  EXPECT_FALSE(r.ok);
  EXPECT_FALSE(r.message.empty());
  Vector bad(1);
  bad << std::nan("");
  EXPECT_FALSE(plant.integrate(bad, u, 0.1, y).ok);
  EXPECT_THROW(CvodesIntegrator(model, {.rtol = -1.0}), SetupError);
}

}  // namespace
}  // namespace nmpc
