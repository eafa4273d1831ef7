// The cart-pole of acados' getting-started example (pendulum_model), written as an nmpc model
// functor for the tests: a cart of mass M on a rail, a pole of mass m and length l, the force F on
// the cart. States (p, theta, v, omega), theta = 0 upright, theta = pi hanging.
//     den    = M + m - m cos(theta)^2
//     p'     = v,   theta' = omega
//     v'     = (-m l sin(theta) omega^2 + m g cos(theta) sin(theta) + F) / den
//     omega' = (-m l cos(theta) sin(theta) omega^2 + F cos(theta) + (M + m) g sin(theta)) / (l den)
// The swing-up OCP of that example: N 40, Ts 0.02, |F| <= 80, Q = diag(1e3, 1e3, 1e-2, 1e-2),
// R = 1e-2, QN = Q, from hanging to upright.
#pragma once

#include "nmpc/model/ode_model.hpp"
#include "nmpc/ocp/ocp_problem.hpp"

#include <cmath>
#include <memory>

namespace nmpc::test {

struct CartPole {
  static constexpr int nx = 4;
  static constexpr int nu = 1;
  static constexpr double M = 1.0, m = 0.1, g = 9.81, l = 0.8;

  static ModelInfo info() {
    ModelInfo i;
    i.name = "cart-pole";
    i.state_names = {"p", "theta", "v", "omega"};
    i.state_units = {"m", "rad", "m/s", "rad/s"};
    i.control_names = {"F"};
    i.control_units = {"N"};
    i.time_unit = "s";
    return i;
  }

  template <class T>
  void operator()(const T* x, const T* u, const double* /*p*/, T* xdot) const {
    using std::cos;
    using std::sin;
    const T c = cos(x[1]), s = sin(x[1]);
    const T den = M + m - m * c * c;
    const T w2 = x[3] * x[3];
    xdot[0] = x[2];
    xdot[1] = x[3];
    xdot[2] = (-m * l * s * w2 + m * g * c * s + u[0]) / den;
    xdot[3] = (-m * l * c * s * w2 + u[0] * c + (M + m) * g * s) / (l * den);
  }
};

/// acados' getting-started swing-up (weights as there, without the factor 2 of its LINEAR_LS).
inline OcpProblem cart_pole_swing_up() {
  OcpProblem p;
  p.model = std::make_shared<OdeModel<CartPole>>();
  p.N = 40;
  p.Ts = 0.02;
  p.Q = Vector((Vector(4) << 1e3, 1e3, 1e-2, 1e-2).finished()).asDiagonal();
  p.R = Matrix::Constant(1, 1, 1e-2);
  p.u_min = Vector::Constant(1, -80.0);
  p.u_max = Vector::Constant(1, 80.0);
  p.fill_defaults();
  p.validate();
  return p;
}

/// The hanging start x0 = (0, pi, 0, 0).
inline Vector cart_pole_hanging() { return (Vector(4) << 0.0, M_PI, 0.0, 0.0).finished(); }

}  // namespace nmpc::test
