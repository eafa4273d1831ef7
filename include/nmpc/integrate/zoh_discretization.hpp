// ZohDiscretization: the exact zero-order-hold discretization of an affine model
//     x' = A x + B u + e   over a sampling interval Ts, u held constant:
//     x+ = Ad x + Bd u + fd,   [[Ad, Id], [0, I]] = expm(Ts [[A, I], [0, 0]]),   Bd = Id B,  fd = Id e
// (Id = int_0^Ts expm(A s) ds). This is what successive linearization does at every stage.
//
// The matrix exponential is computed by scaling and squaring with a [6/6] Pade approximant, in
// workspaces sized at construction: discretize() allocates nothing. discretize() runs it on the
// nx x nx blocks of the 2 nx matrix (its powers keep the block structure): 8 times fewer flops;
// for nx 2 .. 6 on fixed-size blocks with an unrolled LU (the CSTR's successive linearization
// 62.4 -> 54.5 us per step, VdP 9.1 -> 8.7).
//
//     ZohDiscretization zoh(nx, nu);
//     zoh.discretize(A, B, e, Ts, Ad, Bd, fd);
//
// Common mistakes: A, B, e are the continuous-time Jacobians and affine term of f at the
// linearization point, e = f(xb, ub) - A xb - B ub, not f itself.
#pragma once

#include "nmpc/core/types.hpp"

#include <Eigen/LU>

namespace nmpc {

class ZohDiscretization {
 public:
  ZohDiscretization(int nx, int nu);
  int nx() const { return nx_; }
  int nu() const { return nu_; }

  /// Writes Ad (nx x nx), Bd (nx x nu) and fd (nx); the outputs must have those sizes.
  /// Returns false if an input or the result is not finite.
  bool discretize(const Eigen::Ref<const Matrix>& A, const Eigen::Ref<const Matrix>& B,
                  const Eigen::Ref<const Vector>& e, double Ts, Eigen::Ref<Matrix> Ad, Eigen::Ref<Matrix> Bd,
                  Eigen::Ref<Vector> fd);

  /// expm(M) for a square M of the size given by `size` (2 nx for discretize()); into E.
  /// Exposed for tests.
  bool expm(const Matrix& M, Matrix& E);

 private:
  /// expm(Ts [[A, I], [0, 0]]) by blocks into E11_ (Ad) and E12_ (Id); false if not finite.
  bool zoh_exponential(const Eigen::Ref<const Matrix>& A, double Ts);

  int nx_, nu_;
  Matrix X_, P_, Q_, T_, E_;  ///< 2nx x 2nx workspaces of expm()
  /// nx x nx, discretize()'s blocks: X = 2^-s Ts A, its powers, P and Q's blocks, the result's.
  Matrix Xs_, Xpow_, P11_, P12_, Q11_, Q12_, E11_, E12_, W_;
  Eigen::PartialPivLU<Matrix> lu_, lu_x_;
};

}  // namespace nmpc
