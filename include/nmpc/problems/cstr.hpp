// The continuous stirred-tank reactor of Rawlings & Mayne, as the paper uses it (section 4.2).
// States c (kmol/m3), T (K), h (m); controls Tc, the coolant temperature (K), and F, the outlet
// flow (m3/min); time in minutes:
//     c' = F0 (c0 - c) / (pi r^2 h) - k0 c exp(-E/(R T))
//     T' = F0 (T0 - T) / (pi r^2 h) - dH / (rho Cp) k0 c exp(-E/(R T)) + 2 U / (r rho Cp) (Tc - T)
//     h' = (F0 - F) / (pi r^2)
// The parameters (SPEC.md) can be overridden by name from a scenario file.
#pragma once

#include "nmpc/model/ode_model.hpp"

#include <numbers>

namespace nmpc::problems {

struct Cstr {
  static constexpr int nx = 3;
  static constexpr int nu = 2;
  enum Param { F0, T0, c0, r, k0, E_over_R, U, rho, Cp, dH };

  static ModelInfo info() {
    ModelInfo i;
    i.name = "cstr";
    i.state_names = {"c", "T", "h"};
    i.state_units = {"kmol/m3", "K", "m"};
    i.control_names = {"Tc", "F"};
    i.control_units = {"K", "m3/min"};
    i.time_unit = "min";
    i.parameter_names = {"F0", "T0", "c0", "r", "k0", "E_over_R", "U", "rho", "Cp", "dH"};
    i.parameter_values = {0.1, 350.0, 1.0, 0.219, 7.2e10, 8750.0, 54.94, 1000.0, 0.239, -5e4};
    return i;
  }

  template <class T>
  void operator()(const T* x, const T* u, const double* p, T* xdot) const {
    const double area = std::numbers::pi * p[r] * p[r];
    const T rate = p[k0] * x[0] * exp(-p[E_over_R] / x[1]);
    const T dilution = p[F0] / (area * x[2]);
    xdot[0] = dilution * (p[c0] - x[0]) - rate;
    xdot[1] = dilution * (p[T0] - x[1]) - (p[dH] / (p[rho] * p[Cp])) * rate +
              (2.0 * p[U] / (p[r] * p[rho] * p[Cp])) * (u[0] - x[1]);
    xdot[2] = (p[F0] - u[1]) / area;
  }
};

}  // namespace nmpc::problems
