// The SQP's elimination of a collocation interval's inner states from its QP block, written for
// the structure of the substitution instead of dense products (sqp_qp.cpp, build_qp and
// expand_step). Interval k's variables are y = (x, c, v) (v: the inputs and slacks), the QP's
// z = (x, v), and the elimination gives dc = Ec z + e_c, so y = T z + t with
//     T = [I 0; Ec; 0 I],  t = (0, e_c, 0).
// With Y = H_cz (the Hessian block's rows c, columns z) and V = Y + H_cc Ec:
//     T' H T       = H_zz + Ec' V + Y' Ec,
//     T' (g + H t) = g_z + Y' e_c + Ec' (g_c + H_cc e_c).
// This skips the identity rows of T (about half the multiply-adds of T' (H T): VdP's 9 x 9 by
// 9 x 3, the CSTR's 14 x 14 by 14 x 5) and computes only H_z's lower triangle, mirrored, so the
// condensed Hessian is exactly symmetric.
#pragma once

#include "nmpc/core/types.hpp"
#include "qp/detail/avx2_kernels.hpp"

namespace nmpc::detail {

/// The condensed cost of one collocation interval. H: the interval's Hessian block (ns x ns,
/// ns = nx + nc + nv, both triangles, leading dimension ns); E: [Ec | e_c] (nc x (nz + 1),
/// leading dimension lde); g: the gradient on y (ns). Writes Hz (nz x nz, leading dimension nz,
/// both triangles) and gz (nz). Workspace: Z (nc x (nz + 1)).
inline void condense_collocation_cost(Index nx, Index nc, Index nv, const double* H, const double* E, Index lde,
                                      const double* g, double* Hz, double* gz, double* Z) {
  const Index ns = nx + nc + nv, nz = nx + nv;
  const auto y_of = [nx, nc](Index i) { return i < nx ? i : i + nc; };  // z's index -> y's
  const auto Y = [&](Index j) { return H + nx + y_of(j) * ns; };       // column j of Y
  const double* Hcc = H + nx + nx * ns;
  // Z = [Y | g_c] + H_cc [Ec | e_c]: V in its first nz columns, g_c + H_cc e_c in the last.
  for (Index j = 0; j <= nz; ++j) {
    const double* first = j < nz ? Y(j) : g + nx;
    double* zj = Z + j * nc;
    for (Index i = 0; i < nc; ++i) zj[i] = first[i];
  }
  if (avx2::available()) {
    avx2::gemm(nc, nz + 1, nc, 1.0, Hcc, ns, E, 1, lde, Z, nc, false);  // 4x fewer instructions
  } else {
    for (Index j = 0; j <= nz; ++j) {
      double* zj = Z + j * nc;
      const double* ej = E + j * lde;
      for (Index l = 0; l < nc; ++l) {
        const double e = ej[l];
        const double* hl = Hcc + l * ns;
        for (Index i = 0; i < nc; ++i) zj[i] += hl[i] * e;
      }
    }
  }
  // H_z = H_zz + Ec' V + Y' Ec, lower triangle (dot products down contiguous columns: at these
  // sizes the AVX2 kernels, which need Ec' copied out, were slower), mirrored.
  for (Index j = 0; j < nz; ++j) {
    const double* ej = E + j * lde;
    const double* vj = Z + j * nc;
    for (Index i = j; i < nz; ++i) {
      const double* ei = E + i * lde;
      const double* yi = Y(i);
      double s = H[y_of(i) + y_of(j) * ns];
      for (Index l = 0; l < nc; ++l) s += ei[l] * vj[l] + yi[l] * ej[l];
      Hz[i + j * nz] = s;
    }
  }
  for (Index j = 0; j < nz; ++j)
    for (Index i = j + 1; i < nz; ++i) Hz[j + i * nz] = Hz[i + j * nz];
  // g_z + Y' e_c + Ec' (g_c + H_cc e_c).
  const double* ec = E + nz * lde;
  const double* gc = Z + nz * nc;
  for (Index i = 0; i < nz; ++i) {
    const double* ei = E + i * lde;
    const double* yi = Y(i);
    double s = g[y_of(i)];
    for (Index l = 0; l < nc; ++l) s += yi[l] * ec[l] + ei[l] * gc[l];
    gz[i] = s;
  }
}

/// The step's inner states and the stationarity they need, from the QP's z = (dx, dv): writes
/// dy = T z + t (ns) and gc = (g + H dy)_c (nc). T: the interval's ns x nz substitution (rows c
/// hold Ec, leading dimension ns); t: its constants (ns, zero outside c).
inline void expand_collocation_step(Index nx, Index nc, Index nv, const double* T, const double* t, const double* z,
                                    const double* H, const double* g, double* dy, double* gc) {
  const Index ns = nx + nc + nv, nz = nx + nv;
  for (Index i = 0; i < nx; ++i) dy[i] = z[i];
  for (Index i = 0; i < nv; ++i) dy[nx + nc + i] = z[nx + i];
  double* dc = dy + nx;
  for (Index i = 0; i < nc; ++i) dc[i] = t[nx + i];
  for (Index j = 0; j < nz; ++j) {
    const double a = z[j];
    const double* tj = T + nx + j * ns;
    for (Index i = 0; i < nc; ++i) dc[i] += tj[i] * a;
  }
  for (Index i = 0; i < nc; ++i) gc[i] = g[nx + i];
  if (avx2::available()) {
    avx2::gemv_n(nc, ns, 1.0, H + nx, ns, dy, gc);
    return;
  }
  for (Index m = 0; m < ns; ++m) {
    const double a = dy[m];
    const double* hm = H + nx + m * ns;
    for (Index i = 0; i < nc; ++i) gc[i] += hm[i] * a;
  }
}

}  // namespace nmpc::detail
