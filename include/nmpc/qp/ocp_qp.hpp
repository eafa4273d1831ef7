// OcpQp: the optimal-control-structured quadratic program, stage by stage, in HPIPM's notation
// (docs/formulation.md, "The OCP QP").
//
//   minimize   sum_{k=0}^{N} 1/2 [x_k; u_k]' [Q_k S_k'; S_k R_k] [x_k; u_k] + q_k' x_k + r_k' u_k
//   subject to x_{k+1} = A_k x_k + B_k u_k + b_k                       k = 0 .. N-1   (pi_k)
//              lbx_k <= x_k[idxbx_k] <= ubx_k,  lbu_k <= u_k[idxbu_k] <= ubu_k
//              lg_k <= C_k x_k + D_k u_k <= ug_k
//              x_0 = x0 (when dims.x0_fixed), otherwise x_0 is free
//
// It is what the successive-linearization method fills at every MPC step and what RiccatiIpm
// solves; OcpQpNlp presents the same data to IPOPT. The sizes live in OcpQpDims (per stage, they
// may differ between stages); the data in OcpQp; the primal-dual answer in OcpQpSolution.
//
//     OcpQpDims dims = OcpQpDims::uniform(N, nx, nu);   // then set nbu, nbx, ng per stage
//     dims.nbu.assign(N + 1, nu); dims.nbu[N] = 0;
//     OcpQp qp(dims);                                   // zeros, bounds at -inf / +inf
//     qp.A[k] = ...; qp.idxbu[k] = {0, 1}; qp.lbu[k] << -1, -1; ...
//     qp.validate();                                    // throws SetupError naming field and stage
//
// Common mistakes:
//  - S_k is nu[k] x nx[k] (the cross term is u' S x), not nx x nu.
//  - A_k is nx[k+1] x nx[k]: with stage-varying sizes the row count is the NEXT stage's nx.
//  - An absent bound is -kInf / +kInf, not a large number: infinite sides are dropped by the
//    solver, large finite ones are kept and slow it down.
//  - With x0_fixed, x_0 is data (qp.x0): the stage-0 state bounds idxbx[0] are ignored (a
//    measured state outside them must not make the QP infeasible) and C_0 x0 becomes a constant
//    of the stage-0 general constraints.
#pragma once

#include "nmpc/core/types.hpp"

#include <vector>

namespace nmpc {

/// Sizes of an OCP QP. Every per-stage vector has N + 1 entries (stages 0..N).
struct OcpQpDims {
  Index N = 0;                ///< horizon: stages 0..N, dynamics 0..N-1
  std::vector<Index> nx;      ///< state size per stage
  std::vector<Index> nu;      ///< input size per stage (nu[N] is normally 0)
  std::vector<Index> nbx;     ///< number of box-bounded state components per stage
  std::vector<Index> nbu;     ///< number of box-bounded input components per stage
  std::vector<Index> ng;      ///< number of general constraint rows per stage
  bool x0_fixed = true;       ///< x_0 = OcpQp::x0 (MPC) or x_0 free

  /// Same nx and nu at every stage (nu[N] = 0), no constraints.
  static OcpQpDims uniform(Index N, Index nx, Index nu, bool x0_fixed = true);

  /// Throws SetupError if a per-stage vector does not have N + 1 entries or a size is negative,
  /// or nbx/nbu exceed nx/nu.
  void validate() const;

  bool operator==(const OcpQpDims&) const = default;
};

/// The data of an OCP QP. Member names spell the maths of the header comment.
struct OcpQp {
  OcpQpDims dims;
  // Dynamics, k = 0..N-1.
  std::vector<Matrix> A;  ///< nx[k+1] x nx[k]
  std::vector<Matrix> B;  ///< nx[k+1] x nu[k]
  std::vector<Vector> b;  ///< nx[k+1]
  // Cost, k = 0..N.
  std::vector<Matrix> Q;  ///< nx[k] x nx[k], symmetric
  std::vector<Matrix> S;  ///< nu[k] x nx[k]
  std::vector<Matrix> R;  ///< nu[k] x nu[k], symmetric
  std::vector<Vector> q;  ///< nx[k]
  std::vector<Vector> r;  ///< nu[k]
  // Box bounds, k = 0..N: lbx[k][i] <= x_k[idxbx[k][i]] <= ubx[k][i].
  std::vector<std::vector<Index>> idxbx;  ///< nbx[k] distinct indices into x_k
  std::vector<Vector> lbx, ubx;           ///< nbx[k] each, -kInf / +kInf when absent
  std::vector<std::vector<Index>> idxbu;  ///< nbu[k] distinct indices into u_k
  std::vector<Vector> lbu, ubu;           ///< nbu[k] each
  // General constraints, k = 0..N: lg[k] <= C[k] x_k + D[k] u_k <= ug[k].
  std::vector<Matrix> C;      ///< ng[k] x nx[k]
  std::vector<Matrix> D;      ///< ng[k] x nu[k]
  std::vector<Vector> lg, ug; ///< ng[k] each, -kInf / +kInf when absent
  /// The initial state, nx[0]; used only when dims.x0_fixed.
  Vector x0;

  OcpQp() = default;
  /// All matrices and vectors sized from `dims` and zero; bounds -kInf / +kInf; idxbx[k] and
  /// idxbu[k] = 0, 1, ..., nb-1. Throws SetupError if dims is invalid.
  explicit OcpQp(const OcpQpDims& dims);

  /// Throws SetupError naming the field and the stage on a size mismatch, a non-finite matrix or
  /// vector entry (bounds may be +-inf, never NaN), an index out of range or repeated,
  /// lb > ub, lb = +inf or ub = -inf.
  void validate() const;

  /// The objective at (x, u): x[k] of nx[k], u[k] of nu[k], k = 0..N.
  double objective(const std::vector<Vector>& x, const std::vector<Vector>& u) const;
};

/// A primal-dual point of an OCP QP. Multipliers follow the Lagrangian of docs/formulation.md:
///   L = cost + sum_k pi_k'(A_k x_k + B_k u_k + b_k - x_{k+1})
///         - lam_l'(g(x,u) - lb) - lam_u'(ub - g(x,u)),   lam_l, lam_u >= 0,
/// so a multiplier is positive when its bound is active and zero on an absent (infinite) side.
struct OcpQpSolution {
  std::vector<Vector> x;        ///< nx[k], k = 0..N
  std::vector<Vector> u;        ///< nu[k], k = 0..N
  std::vector<Vector> pi;       ///< nx[k+1], k = 0..N-1: multipliers of the dynamics
  std::vector<Vector> lam_lbx;  ///< nbx[k]: lower state bounds
  std::vector<Vector> lam_ubx;  ///< nbx[k]: upper state bounds
  std::vector<Vector> lam_lbu;  ///< nbu[k]: lower input bounds
  std::vector<Vector> lam_ubu;  ///< nbu[k]: upper input bounds
  std::vector<Vector> lam_lg;   ///< ng[k]: lower general constraints
  std::vector<Vector> lam_ug;   ///< ng[k]: upper general constraints

  OcpQpSolution() = default;
  /// Everything sized from `dims` and zero.
  explicit OcpQpSolution(const OcpQpDims& dims);
  /// Resizes to `dims` (allocates only if a size changes) and sets everything to zero.
  void resize(const OcpQpDims& dims);
  /// True when every vector has the size `dims` asks for.
  bool matches(const OcpQpDims& dims) const;
};

}  // namespace nmpc
