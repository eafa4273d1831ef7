// CollocationScheme: the points and Lagrange-basis coefficients of direct collocation (paper, 3.2).
//
// tau_0 = 0 and the d collocation points tau_1..tau_d in (0, 1]: the roots of the shifted Legendre
// polynomial P_d(2t - 1) (Gauss-Legendre) or of P_d(2t - 1) - P_{d-1}(2t - 1) (Radau IIA, tau_d = 1).
// With L_j the Lagrange polynomials on tau_0..tau_d:
//     C(r, j) = L_r'(tau_j)     (state derivative at tau_j:  x'(t_kj) ~ 1/h sum_r C(r, j) x_kr)
//     D(r)    = L_r(1)          (state at the end of the interval)
//     B(r)    = int_0^1 L_r     (quadrature weights)
// The indices follow the paper's equations (C_{r,j} multiplies x_{k,r} in the equation of point j).
//
//     CollocationScheme s(3, CollocationPoints::Legendre);
//     s.tau  // [0, 0.112702, 0.5, 0.887298]
//
// Common mistakes: d is limited to 1..9, where double precision keeps the coefficients accurate.
#pragma once

#include "nmpc/core/types.hpp"

#include <string>

namespace nmpc {

enum class CollocationPoints { Legendre, Radau };

/// "legendre" / "radau"; throws SetupError for another word.
CollocationPoints parse_collocation_points(const std::string& word);
const char* to_string(CollocationPoints points);

struct CollocationScheme {
  CollocationScheme(int degree, CollocationPoints points);

  int d;                 ///< number of collocation points
  CollocationPoints points;
  Vector tau;            ///< d + 1 points, tau(0) = 0
  Matrix C;              ///< (d+1) x (d+1), C(r, j) = L_r'(tau_j)
  Vector D;              ///< d + 1, D(r) = L_r(1)
  Vector B;              ///< d + 1, B(r) = int_0^1 L_r(t) dt
};

}  // namespace nmpc
