#include "nmpc/qp/riccati_ipm.hpp"

#include "qp/detail/ipm_steps.hpp"
#include "qp/detail/small_dense.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>

// Notation of docs/formulation.md, "The OCP QP". Per stage k the inequality rows are ordered
// [box rows on u (nbu); box rows on x (nbx); general rows (ng)] = ni rows, g(z) their values, and
// each row has a lower side (index i) and an upper side (index ni + i):
//   lower:  g_i(z) - lb_i - t_i = 0,       upper:  ub_i - g_i(z) - t_{ni+i} = 0,      t, lam >= 0.
// An infinite side has mask 0: its lam is 0, its t is 1, its residuals are 0, and it adds nothing.
//
// One iteration is four sweeps over the stages and a few loops over horizon-long arrays:
//  1. backward: residuals of the stage, its condensed Hessian and partial Cholesky, and the
//     predictor's vector recursion (residuals fused with the factorization);
//  2. forward: the predictor step;                 flat: its step length, sigma, corrector rhs;
//  3. backward: the corrector's vector recursion;
//  4. forward: the corrector step;                 flat: step length, centrality, update.
// Iterative refinement (two more sweeps) runs only after a regularized factorization; the
// certificates only when their cheap tests pass or the primal residual stalls.
// Stage kernels are templates on (nx, nu, nx_next): the small sizes have compile-time sizes
// (kind_of, dispatch) and unroll completely, every other size takes the general (-1) kernel.

namespace nmpc {

namespace {

// From this next-stage state size on, the general kernel's Riccati products go to Eigen's
// blocked kernels (below it, the plain loops of small_dense.hpp are faster).
constexpr Index kEigenBlock = 8;

namespace sd = detail::small;

template <int NX, int NU, int NX1>
struct Sz {
  static constexpr int nx = NX, nu = NU, nx1 = NX1;
};

// The specialized sizes: (nx, nu, nx_next) of an inner stage with nx in {2, ..., 6}, nu in
// {1, 2, 3} and the same nx at the next stage, and the terminal stage (nu = 0, no next stage).
// That covers the paper's plants (VdP 2 x 1; the CSTR with its rate rows 5 x 2), the cart-pole
// (4 x 1) and the other examples; every other size takes the general kernel (kind 0).
constexpr int kMinNx = 2, kMaxNx = 6, kMaxNu = 3;
constexpr int kTerminalKinds = kMaxNx - kMinNx + 1;

int kind_of(Index nx, Index nu, Index nx1) {
  if (nx < kMinNx || nx > kMaxNx) return 0;
  const int x = static_cast<int>(nx) - kMinNx;
  if (nu == 0 && nx1 == 0) return 1 + x;  // 1 .. 5
  if (nx1 != nx || nu < 1 || nu > kMaxNu) return 0;
  return 1 + kTerminalKinds + x * kMaxNu + static_cast<int>(nu) - 1;  // 6 .. 20
}

template <int Kind, class F>
inline void dispatch_kind(F& f) {
  if constexpr (Kind <= kTerminalKinds) {
    constexpr int nx = Kind - 1 + kMinNx;
    f(Sz<nx, 0, 0>{});
  } else {
    constexpr int inner = Kind - 1 - kTerminalKinds;
    constexpr int nx = inner / kMaxNu + kMinNx, nu = inner % kMaxNu + 1;
    f(Sz<nx, nu, nx>{});
  }
}

template <class F>
inline void dispatch(int kind, F&& f) {
  switch (kind) {
#define NMPC_KIND(K) \
  case K: dispatch_kind<K>(f); return;
    NMPC_KIND(1) NMPC_KIND(2) NMPC_KIND(3) NMPC_KIND(4) NMPC_KIND(5)
    NMPC_KIND(6) NMPC_KIND(7) NMPC_KIND(8) NMPC_KIND(9) NMPC_KIND(10)
    NMPC_KIND(11) NMPC_KIND(12) NMPC_KIND(13) NMPC_KIND(14) NMPC_KIND(15)
    NMPC_KIND(16) NMPC_KIND(17) NMPC_KIND(18) NMPC_KIND(19) NMPC_KIND(20)
#undef NMPC_KIND
    default: f(Sz<-1, -1, -1>{}); return;
  }
}
static_assert(1 + kTerminalKinds + kTerminalKinds * kMaxNu - 1 == 20, "one case per kind");

// The stage's sizes, compile-time when the kernel is specialized.
template <class S>
struct StageSizes {
  Index nx, nu, nx1, nz;
  explicit StageSizes(const detail::RiccatiStage& s)
      : nx(S::nx >= 0 ? S::nx : s.nx),
        nu(S::nu >= 0 ? S::nu : s.nu),
        nx1(S::nx1 >= 0 ? S::nx1 : s.nx1),
        nz((S::nx >= 0 ? S::nx : s.nx) + (S::nu >= 0 ? S::nu : s.nu)) {}
};

// Partial Cholesky (first nc columns, sd::potrf_lower) of the symmetric n x n matrix whose lower
// triangle is m (leading dimension ldm), into work (ldw), with the smallest shift of the first nc
// diagonal entries from the sequence 0, (reg0, 10 reg0, ... <= reg_max) times max(1, max |m_ii|,
// i < nc) that makes it succeed. Returns false if none does.
inline bool regularized_potrf(Index n, Index nc, const double* m, Index ldm, double* work, Index ldw,
                              double reg0, double reg_max, double& reg_used) {
  auto load = [&]() {
    for (Index j = 0; j < n; ++j) std::copy(m + j * ldm + j, m + j * ldm + n, work + j * ldw + j);
  };
  load();
  if (sd::potrf_lower(n, nc, work, ldw)) return true;
  // A factor of a matrix that is not positive definite: the Newton step of a nonconvex or
  // dual-degenerate problem. Shift the diagonal until it is (the step stays a descent direction;
  // the residuals are computed from the unshifted data, so convergence is still to the true KKT).
  // The shift is relative to the largest diagonal entry: near the solution W = lam / t puts
  // entries of 1e15 and more on the diagonal, and rounding alone then makes a pivot negative.
  double scale = 1.0;
  for (Index i = 0; i < nc; ++i) scale = std::max(scale, std::abs(m[i + i * ldm]));
  for (double reg = reg0; reg <= reg_max; reg *= 10.0) {
    load();
    for (Index i = 0; i < nc; ++i) work[i + i * ldw] += reg * scale;
    if (sd::potrf_lower(n, nc, work, ldw)) {
      reg_used = std::max(reg_used, reg);
      return true;
    }
  }
  return false;
}

// P (nx x nx, full after mirror_lower) in a stage's factor F (leading dimension nz).
inline const double* fac_P(const detail::RiccatiStage& s) {
  return s.F + (s.nx > 0 ? s.nu * s.nz + s.nu : 0);  // no offset past an empty block
}

// max that keeps a NaN (non-finite iterates must be seen).
inline double nanmax(double a, double b) { return (b > a || b != b) ? b : a; }

Index round4(Index n) { return (n + 3) / 4 * 4; }

// The general kernel's factorization takes the AVX2 kernels (where the CPU has them) from the
// sizes at which it would otherwise take Eigen's blocked products: the partial Cholesky and the
// general rows' update from nz = kEigenBlock on, the Riccati products when nx_next is that large too.
inline bool avx2_factor(const detail::RiccatiStage& s) {
  return s.kind == 0 && s.nz >= kEigenBlock && detail::avx2::available();
}
inline bool avx2_products(const detail::RiccatiStage& s) {
  return avx2_factor(s) && s.nx1 >= kEigenBlock;
}

}  // namespace

// The size-specialized stage kernels. Sizes come from StageSizes<S>; everything else from the
// stage and the solver's arrays.
struct RiccatiIpmKernels {
  using Stage = detail::RiccatiStage;

  // out = g(z): the box rows pick components of z, the general rows are [D C] z.
  template <class S>
  static void gz(const Stage& s, const double* z, double* out) {
    const StageSizes<S> n(s);
    NMPC_UNROLL
    for (Index i = 0; i < s.nb; ++i) out[i] = z[s.idxb[i]];
    if (s.ng > 0) {
      double* g = out + s.nb;
      std::fill(g, g + s.ng, 0.0);
      sd::gemv_n(s.ng, n.nz, 1.0, s.DC, s.ng, z, g);
    }
  }

  // out_z += G' y for y of size ni.
  template <class S>
  static void add_gt(const Stage& s, const double* y, double* out_z) {
    const StageSizes<S> n(s);
    NMPC_UNROLL
    for (Index i = 0; i < s.nb; ++i) out_z[s.idxb[i]] += y[i];
    if (s.ng > 0) sd::gemv_t(s.ng, n.nz, 1.0, s.DC, s.ng, y + s.nb, out_z);
  }

  // Residuals of stage k at the current iterate (stationarity, dynamics, slack) and their norms.
  template <class S>
  static void residuals(RiccatiIpm& q, Index k, double& stat, double& eq, double& ineq,
                        double& comp, double& gap) {
    const Stage& s = q.st_[static_cast<std::size_t>(k)];
    const StageSizes<S> n(s);
    const Index N = q.dims_.N, ni = s.ni;
    const double* z = q.z_ + s.oz;
    const double* hv = q.hv_ + s.oz;
    double* rz = q.res_z_ + s.oz;
    const double* lam = q.lam_ + s.oi;
    const double* t = q.t_ + s.oi;
    const double* mask = q.mask_ + s.oi;
    const double* d = q.d_ + s.oi;
    double* rt = q.res_t_ + s.oi;
    double* g = q.gz_ + s.og;
    double* v = q.v_ + s.og;
    // Stationarity (formulation.md): H z + [r; q] + [B'pi_k; A'pi_k - pi_{k-1}] - G'(lam_l - lam_u).
    NMPC_UNROLL
    for (Index i = 0; i < n.nz; ++i) rz[i] = 0.0;
    sd::gemv_n(n.nz, n.nz, 1.0, s.H, n.nz, z, rz);
    NMPC_UNROLL
    for (Index i = 0; i < n.nz; ++i) rz[i] += hv[i];
    if (k < N) {
      const Stage& n1 = q.st_[static_cast<std::size_t>(k + 1)];
      const double* pi = q.pi_ + s.op;
      double* rp = q.res_pi_ + s.op;
      const double* bb = q.b_ + s.op;
      const double* x1 = q.z_ + n1.oz + n1.nu;
      sd::gemv_t(n.nx1, n.nz, 1.0, s.BA, n.nx1, pi, rz);
      NMPC_UNROLL
      for (Index i = 0; i < n.nx1; ++i) rp[i] = 0.0;
      sd::gemv_n(n.nx1, n.nz, 1.0, s.BA, n.nx1, z, rp);
      NMPC_UNROLL
      for (Index i = 0; i < n.nx1; ++i) rp[i] = rp[i] + bb[i] - x1[i];
      eq = nanmax(eq, sd::amax(n.nx1, rp));
    }
    if (k > 0) {
      const double* pm = q.pi_ + q.st_[static_cast<std::size_t>(k - 1)].op;
      NMPC_UNROLL
      for (Index i = 0; i < n.nx; ++i) rz[n.nu + i] -= pm[i];
    }
    for (Index i = 0; i < ni; ++i) v[i] = lam[ni + i] - lam[i];
    add_gt<S>(s, v, rz);
    gz<S>(s, z, g);
    for (Index i = 0; i < ni; ++i) {
      rt[i] = mask[i] * (g[i] - d[i] - t[i]);
      rt[ni + i] = mask[ni + i] * (d[ni + i] - g[i] - t[ni + i]);
    }
    if (!(k == 0 && q.dims_.x0_fixed)) stat = nanmax(stat, sd::amax(n.nx, rz + n.nu));
    stat = nanmax(stat, sd::amax(n.nu, rz));
    ineq = nanmax(ineq, sd::amax(2 * ni, rt));
    double* tinv = q.tinv_ + s.oi;
    for (Index i = 0; i < 2 * ni; ++i) {
      const double pair = lam[i] * t[i];
      if (pair > comp || pair != pair) comp = pair;  // a NaN stays (non-finite iterate)
      gap += pair;
      tinv[i] = 1.0 / t[i];  // t is fixed for the iteration: one division per side
    }
  }

  // Condensed Hessians and the matrix part of the backward Riccati recursion (formulation.md):
  //   Ru = Rt + B'P B,  Sk = St + B'P A,  P = Qt + A'P A - Sk' Ru^{-1} Sk,  P_N = Qt_N.
  // On z = [u; x] this is one partial Cholesky of M = [Rt St'; St Qt] + [B A]' P_next [B A]: its
  // first nu columns are [L; Sk' L^{-T}] (Ru = L L') and its trailing block becomes P.
  template <class S>
  static bool factor(RiccatiIpm& q, Index k, double& reg_used) {
    const Stage& s = q.st_[static_cast<std::size_t>(k)];
    const StageSizes<S> n(s);
    const Index N = q.dims_.N, ni = s.ni, nz = n.nz, ng = s.ng;
    const double* lam = q.lam_ + s.oi;
    const double* tinv = q.tinv_ + s.oi;
    double* w = q.w_ + s.og;
    for (Index i = 0; i < ni; ++i) w[i] = lam[i] * tinv[i] + lam[ni + i] * tinv[ni + i];
    double* M = s.M;
    NMPC_UNROLL
    for (Index j = 0; j < nz; ++j) {
      NMPC_UNROLL
      for (Index i = j; i < nz; ++i) M[i + j * nz] = s.H0[i + j * nz];
    }
    NMPC_UNROLL
    for (Index i = 0; i < s.nb; ++i) M[s.idxb[i] * (nz + 1)] += w[i];
    const bool wide = S::nx < 0 && avx2_factor(s);
    if (ng > 0 && wide) {
      // GW' = [D C]' diag(w) (nz x ng), so that M += GW' [D C] has no transposed operand.
      for (Index r = 0; r < ng; ++r) {
        for (Index j = 0; j < nz; ++j) s.GW[j + r * nz] = w[s.nb + r] * s.DC[r + j * ng];
      }
      detail::avx2::gemm(nz, nz, ng, 1.0, s.GW, nz, s.DC, 1, ng, M, nz, true);
    } else if (ng > 0) {
      for (Index j = 0; j < nz; ++j) {
        for (Index r = 0; r < ng; ++r) s.GW[r + j * ng] = w[s.nb + r] * s.DC[r + j * ng];
      }
      sd::gemm_tn_lower(nz, ng, s.DC, ng, s.GW, ng, M, nz);
    }
    if (k < N) {
      const Stage& n1 = q.st_[static_cast<std::size_t>(k + 1)];
      const Index nx1 = n.nx1;
      if (S::nx < 0 && avx2_products(s)) {
        // PBA holds [B A]' P_next (nz x nx1) here: both products are then a column-major matrix
        // times broadcast entries (the kernels' one form), M's lower triangle updated in place.
        detail::avx2::gemm_set(nz, nx1, nx1, s.BAt, nz, fac_P(n1), 1, n1.nz, s.PBA, nz);
        detail::avx2::gemm(nz, nz, nx1, 1.0, s.PBA, nz, s.BA, 1, nx1, M, nz, true);
      } else if (S::nx < 0 && nx1 >= kEigenBlock) {
        // Past the small sizes: Eigen's blocked, vectorized products in place (no temporaries:
        // noalias, and a triangular destination for the symmetric update).
        using Stride = Eigen::OuterStride<>;
        const Eigen::Map<const Matrix, 0, Stride> P(fac_P(n1), nx1, nx1, Stride(n1.nz));
        const Eigen::Map<const Matrix> BA(s.BA, nx1, nz);
        Eigen::Map<Matrix> PBA(s.PBA, nx1, nz);
        Eigen::Map<Matrix> Mm(M, nz, nz);
        PBA.noalias() = P * BA;
        Mm.triangularView<Eigen::Lower>() += BA.transpose() * PBA;
      } else {
        NMPC_UNROLL
        for (Index i = 0; i < nx1 * nz; ++i) s.PBA[i] = 0.0;
        sd::gemm_nn(nx1, nz, nx1, fac_P(n1), n1.nz, s.BA, nx1, s.PBA, nx1);
        sd::gemm_tn_lower(nz, nx1, s.BA, nx1, s.PBA, nx1, M, nz);
      }
    }
    const double reg0 = q.options_.regularization, reg_max = q.options_.max_regularization;
    // The first attempt inline (at compile-time sizes); the regularized retries out of line.
    double* F = s.F;
    NMPC_UNROLL
    for (Index j = 0; j < nz; ++j) {
      NMPC_UNROLL
      for (Index i = j; i < nz; ++i) F[i + j * nz] = M[i + j * nz];
    }
    const bool factored = wide ? detail::avx2::potrf_lower(nz, n.nu, F, nz) : sd::potrf_lower(nz, n.nu, F, nz);
    if (!factored && !regularized_potrf(nz, n.nu, M, nz, F, nz, reg0, reg_max, reg_used)) {
      return false;
    }
    double* P = s.F + (n.nx > 0 ? n.nu * nz + n.nu : 0);
    sd::mirror_lower(n.nx, P, nz);
    if (k == 0 && !q.dims_.x0_fixed && n.nx > 0) {
      if (!regularized_potrf(n.nx, n.nx, P, nz, s.P0, n.nx, reg0, reg_max, reg_used)) return false;
    }
    return true;
  }

  // Vector part of the recursion at stage k: lp = [rt; qt] + [B A]' (P_next bb + p_next), then
  // lsu = L^{-1} (...), p -= Sk' lsu. The right-hand side is (res_z, res_pi, res_t, res_c), or
  // for `correction` the Newton-system residual (rho_z, rho_pi, 0, 0) of the last step.
  template <class S>
  static void vector(RiccatiIpm& q, Index k, bool correction) {
    const Stage& s = q.st_[static_cast<std::size_t>(k)];
    const StageSizes<S> n(s);
    const Index N = q.dims_.N, ni = s.ni, nz = n.nz;
    double* lp = q.lp_ + s.oz;
    if (correction) {
      const double* rho = q.rho_z_ + s.oz;
      NMPC_UNROLL
      for (Index i = 0; i < nz; ++i) lp[i] = rho[i];
    } else {
      const double* lam = q.lam_ + s.oi;
      const double* tinv = q.tinv_ + s.oi;
      const double* rt = q.res_t_ + s.oi;
      const double* rc = q.res_c_ + s.oi;
      const double* rz = q.res_z_ + s.oz;
      double* v = q.v_ + s.og;
      // v = (rc_l + lam_l r_tl) / t_l - (rc_u + lam_u r_tu) / t_u; absent sides give 0.
      for (Index i = 0; i < ni; ++i) {
        v[i] = (rc[i] + lam[i] * rt[i]) * tinv[i] - (rc[ni + i] + lam[ni + i] * rt[ni + i]) * tinv[ni + i];
      }
      NMPC_UNROLL
      for (Index i = 0; i < nz; ++i) lp[i] = rz[i];
      add_gt<S>(s, v, lp);
    }
    if (k < N) {
      const Stage& n1 = q.st_[static_cast<std::size_t>(k + 1)];
      const double* bb = (correction ? q.rho_pi_ : q.res_pi_) + s.op;
      double* pbp = q.pbp_ + s.op;
      const double* p1 = q.lp_ + n1.oz + n1.nu;
      NMPC_UNROLL
      for (Index i = 0; i < n.nx1; ++i) pbp[i] = p1[i];
      sd::gemv_n(n.nx1, n.nx1, 1.0, fac_P(n1), n1.nz, bb, pbp);
      sd::gemv_t(n.nx1, nz, 1.0, s.BA, n.nx1, pbp, lp);
    }
    if (n.nu > 0) {
      sd::trsv_ln(n.nu, s.F, nz, lp);
      sd::gemv_n(n.nx, n.nu, -1.0, s.F + n.nu, nz, lp, lp + n.nu);
    }
  }

  // Forward substitution at stage k (dx_k known): du_k, dx_{k+1}, dpi_k, then the slack and
  // multiplier steps (formulation.md, "Newton step").
  template <class S>
  static void forward(RiccatiIpm& q, Index k, bool correction, bool need_dpi) {
    const Stage& s = q.st_[static_cast<std::size_t>(k)];
    const StageSizes<S> n(s);
    const Index N = q.dims_.N, ni = s.ni, nz = n.nz;
    double* dz = q.dz_ + s.oz;
    const double* lp = q.lp_ + s.oz;
    if (n.nu > 0) {
      // du = -L^{-T} (L^{-1} Sk dx + L^{-1} su)
      NMPC_UNROLL
      for (Index i = 0; i < n.nu; ++i) dz[i] = lp[i];
      sd::gemv_t(n.nx, n.nu, 1.0, s.F + n.nu, nz, dz + n.nu, dz);
      sd::trsv_lt(n.nu, s.F, nz, dz);
      NMPC_UNROLL
      for (Index i = 0; i < n.nu; ++i) dz[i] = -dz[i];
    }
    if (k < N) {
      const Stage& n1 = q.st_[static_cast<std::size_t>(k + 1)];
      double* dx1 = q.dz_ + n1.oz + n1.nu;
      const double* bb = (correction ? q.rho_pi_ : q.res_pi_) + s.op;
      NMPC_UNROLL
      for (Index i = 0; i < n.nx1; ++i) dx1[i] = bb[i];
      sd::gemv_n(n.nx1, nz, 1.0, s.BA, n.nx1, dz, dx1);
      if (need_dpi) {
        double* dpi = q.dpi_ + s.op;
        const double* p1 = q.lp_ + n1.oz + n1.nu;
        NMPC_UNROLL
        for (Index i = 0; i < n.nx1; ++i) dpi[i] = p1[i];
        sd::gemv_n(n.nx1, n.nx1, 1.0, fac_P(n1), n1.nz, dx1, dpi);
      }
    }
    double* dg = q.dgz_ + s.og;
    gz<S>(s, dz, dg);
    const double* mask = q.mask_ + s.oi;
    const double* lam = q.lam_ + s.oi;
    const double* tinv = q.tinv_ + s.oi;
    double* dt = q.dt_ + s.oi;
    double* dlam = q.dlam_ + s.oi;
    if (correction) {
      for (Index i = 0; i < ni; ++i) {
        dt[i] = mask[i] * dg[i];
        dt[ni + i] = -mask[ni + i] * dg[i];
      }
      for (Index i = 0; i < 2 * ni; ++i) dlam[i] = -(lam[i] * dt[i]) * tinv[i];
    } else {
      const double* rt = q.res_t_ + s.oi;
      const double* rc = q.res_c_ + s.oi;
      for (Index i = 0; i < ni; ++i) {
        dt[i] = mask[i] * (dg[i] + rt[i]);
        dt[ni + i] = mask[ni + i] * (rt[ni + i] - dg[i]);
      }
      for (Index i = 0; i < 2 * ni; ++i) dlam[i] = -(rc[i] + lam[i] * dt[i]) * tinv[i];
    }
  }

  // The residual of the full (uncondensed) Newton system at stage k for the current step.
  template <class S>
  static void refine_residual(RiccatiIpm& q, Index k) {
    const Stage& s = q.st_[static_cast<std::size_t>(k)];
    const StageSizes<S> n(s);
    const Index N = q.dims_.N, ni = s.ni, nz = n.nz;
    double* rho = q.rho_z_ + s.oz;
    const double* rz = q.res_z_ + s.oz;
    const double* dz = q.dz_ + s.oz;
    NMPC_UNROLL
    for (Index i = 0; i < nz; ++i) rho[i] = rz[i];
    sd::gemv_n(nz, nz, 1.0, s.H, nz, dz, rho);
    if (k < N) {
      const Stage& n1 = q.st_[static_cast<std::size_t>(k + 1)];
      sd::gemv_t(n.nx1, nz, 1.0, s.BA, n.nx1, q.dpi_ + s.op, rho);
      double* rp = q.rho_pi_ + s.op;
      const double* rpi = q.res_pi_ + s.op;
      NMPC_UNROLL
      for (Index i = 0; i < n.nx1; ++i) rp[i] = rpi[i];
      sd::gemv_n(n.nx1, nz, 1.0, s.BA, n.nx1, dz, rp);
      const double* dx1 = q.dz_ + n1.oz + n1.nu;
      NMPC_UNROLL
      for (Index i = 0; i < n.nx1; ++i) rp[i] -= dx1[i];
    }
    if (k > 0) {
      const double* dpm = q.dpi_ + q.st_[static_cast<std::size_t>(k - 1)].op;
      NMPC_UNROLL
      for (Index i = 0; i < n.nx; ++i) rho[n.nu + i] -= dpm[i];
    }
    const double* dlam = q.dlam_ + s.oi;
    double* v = q.v_ + s.og;
    for (Index i = 0; i < ni; ++i) v[i] = dlam[ni + i] - dlam[i];
    add_gt<S>(s, v, rho);
  }
};

using K = RiccatiIpmKernels;

std::string RiccatiIpmOptions::validate() const {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(tol_stationarity)) return "RiccatiIpmOptions: tol_stationarity must be > 0";
  if (!positive(tol_equality)) return "RiccatiIpmOptions: tol_equality must be > 0";
  if (!positive(tol_inequality)) return "RiccatiIpmOptions: tol_inequality must be > 0";
  if (!positive(tol_complementarity)) return "RiccatiIpmOptions: tol_complementarity must be > 0";
  if (max_iterations < 1) return "RiccatiIpmOptions: max_iterations must be >= 1";
  if (!(max_time_s > 0.0)) return "RiccatiIpmOptions: max_time_s must be positive";
  if (!positive(mu0)) return "RiccatiIpmOptions: mu0 must be > 0";
  if (!positive(initial_slack)) return "RiccatiIpmOptions: initial_slack must be > 0";
  if (!(step_fraction > 0.0 && step_fraction < 1.0)) {
    return "RiccatiIpmOptions: step_fraction must be in (0, 1)";
  }
  if (!positive(warm_start_push)) return "RiccatiIpmOptions: warm_start_push must be > 0";
  if (!positive(warm_start_multiplier_push)) return "RiccatiIpmOptions: warm_start_multiplier_push must be > 0";
  if (warm_start_restart_after < 0) return "RiccatiIpmOptions: warm_start_restart_after must be >= 0";
  if (!positive(regularization)) return "RiccatiIpmOptions: regularization must be > 0";
  if (!(std::isfinite(max_regularization) && max_regularization >= regularization)) {
    return "RiccatiIpmOptions: max_regularization must be finite and >= regularization";
  }
  if (!(infeasibility_tolerance > 0.0 && infeasibility_tolerance < 1e-2)) {
    return "RiccatiIpmOptions: infeasibility_tolerance must be in (0, 1e-2)";
  }
  if (!(unboundedness_tolerance > 0.0 && unboundedness_tolerance < 1e-2)) {
    return "RiccatiIpmOptions: unboundedness_tolerance must be in (0, 1e-2)";
  }
  if (extra_refinement_steps < 0) return "RiccatiIpmOptions: extra_refinement_steps must be >= 0";
  if (!(std::isfinite(active_set_changes_per_variable) && active_set_changes_per_variable > 0.0)) {
    return "RiccatiIpmOptions: active_set_changes_per_variable must be > 0";
  }
  if (active_set_retry_after < 0) return "RiccatiIpmOptions: active_set_retry_after must be >= 0";
  if (active_set_warm_rounds < 0) return "RiccatiIpmOptions: active_set_warm_rounds must be >= 0";
  if (!(refine_weight_ratio >= 0.0)) return "RiccatiIpmOptions: refine_weight_ratio must be >= 0";
  if (!(divergence_limit > 1.0)) return "RiccatiIpmOptions: divergence_limit must be > 1";
  return {};
}

RiccatiIpm::RiccatiIpm(const RiccatiIpmOptions& options) : options_(options) {
  const std::string msg = options_.validate();
  if (!msg.empty()) throw SetupError(msg);
}


void RiccatiIpm::setup(const OcpQpDims& dims) {
  dims.validate();
  dims_ = dims;
  const auto n = static_cast<std::size_t>(dims.N + 1);
  st_.assign(n, detail::RiccatiStage{});
  Index oz = 0, op = 0, oi = 0, og = 0, om = 0, oidx = 0;
  for (std::size_t k = 0; k < n; ++k) {
    detail::RiccatiStage& s = st_[k];
    s.nx = dims.nx[k];
    s.nu = dims.nu[k];
    s.nx1 = k + 1 < n ? dims.nx[k + 1] : 0;
    s.nbx = dims.nbx[k];
    s.nbu = dims.nbu[k];
    s.nb = s.nbx + s.nbu;
    s.ng = dims.ng[k];
    s.ni = s.nb + s.ng;
    s.nz = s.nu + s.nx;
    s.kind = kind_of(s.nx, s.nu, s.nx1);
    s.oz = oz;
    s.op = op;
    s.oi = oi;
    s.og = og;
    s.om = om;
    oz += s.nz;
    op += s.nx1;
    oi += 2 * s.ni;
    og += s.ni;
    const Index nz2 = round4(s.nz * s.nz), nbz = round4(s.nx1 * s.nz), ngz = round4(s.ng * s.nz);
    const Index np0 = k == 0 && !dims.x0_fixed ? round4(s.nx * s.nx) : 0;
    om += 4 * nz2 + 3 * nbz + 2 * ngz + np0;  // H H0 M F | BA PBA BAt | DC GW | P0
    oidx += s.nb;
  }
  nz_all_ = oz;
  np_all_ = op;
  ni_all_ = oi;
  ng_all_ = og;
  // Arrays first (9 primal, 7 dynamics, 11 sides, 4 rows), then the stages' matrices.
  const Index arrays = 9 * round4(oz) + 7 * round4(op) + 11 * round4(oi) + 4 * round4(og);
  for (std::size_t k = 0; k < n; ++k) st_[k].om += arrays;
  mem_.setZero(std::max<Index>(1, arrays + om));
  idx_.assign(static_cast<std::size_t>(std::max<Index>(1, oidx)), 0);
  bound_ = nullptr;
  bind();
  is_setup_ = true;
}

// Points the arrays and the stages' views into mem_ (after setup, and after the solver was copied).
void RiccatiIpm::bind() {
  double* p = mem_.data();
  auto take = [&p](Index len) {
    double* r = p;
    p += round4(len);
    return r;
  };
  for (double** a : {&z_, &dz_, &sdz_, &hv_, &res_z_, &lp_, &rho_z_, &sz_, &hz_}) *a = take(nz_all_);
  for (double** a : {&pi_, &dpi_, &sdpi_, &b_, &res_pi_, &pbp_, &rho_pi_}) *a = take(np_all_);
  for (double** a : {&lam_, &t_, &tinv_, &dlam_, &dt_, &sdlam_, &sdt_, &mask_, &d_, &res_t_, &res_c_}) {
    *a = take(ni_all_);
  }
  for (double** a : {&gz_, &dgz_, &w_, &v_}) *a = take(ng_all_);
  Index oidx = 0;
  for (std::size_t k = 0; k < st_.size(); ++k) {
    detail::RiccatiStage& s = st_[k];
    double* m = mem_.data() + s.om;
    const Index nz2 = round4(s.nz * s.nz), nbz = round4(s.nx1 * s.nz), ngz = round4(s.ng * s.nz);
    s.H = m;
    s.H0 = m + nz2;
    s.M = m + 2 * nz2;
    s.F = m + 3 * nz2;
    s.BA = m + 4 * nz2;
    s.PBA = s.BA + nbz;
    s.BAt = s.PBA + nbz;
    s.DC = s.BAt + nbz;
    s.GW = s.DC + ngz;
    s.P0 = s.GW + ngz;
    s.idxb = idx_.data() + oidx;
    oidx += s.nb;
  }
  bound_ = mem_.data();
}

bool RiccatiIpm::same_dims(const OcpQpDims& d) const {
  return is_setup_ && d == dims_;
}

void RiccatiIpm::shift(const OcpQpDims& dims, OcpQpSolution& sol) {
  (void)dims;  // the sizes are the solution's own; a stage pair whose sizes differ is skipped
  // (so u[N-1] keeps its value when u[N] is empty: the last real input is repeated).
  auto shift_one = [](std::vector<Vector>& v) {
    for (std::size_t k = 0; k + 1 < v.size(); ++k) {
      if (v[k].size() == v[k + 1].size()) v[k] = v[k + 1];  // equal sizes: no allocation
    }
  };
  for (std::vector<Vector>* v : {&sol.x, &sol.u, &sol.pi, &sol.lam_lbx, &sol.lam_ubx, &sol.lam_lbu,
                                 &sol.lam_ubu, &sol.lam_lg, &sol.lam_ug}) {
    shift_one(*v);
  }
}

RiccatiIpmResult RiccatiIpm::solve(const OcpQp& qp, OcpQpSolution& solution) {
  return run(qp, solution, false);
}

RiccatiIpmResult RiccatiIpm::solve_warm(const OcpQp& qp, OcpQpSolution& solution) {
  return run(qp, solution, true);
}

double cost_scale(const OcpQp& qp) {
  double scale = 1.0;
  auto amax_m = [](const Matrix& m) { return sd::amax(m.size(), m.data()); };
  auto amax_v = [](const Vector& v) { return sd::amax(v.size(), v.data()); };
  for (Index k = 0; k <= qp.dims.N; ++k) {
    scale = std::max({scale, amax_v(qp.q[k]), amax_v(qp.r[k]), amax_m(qp.Q[k]), amax_m(qp.R[k]), amax_m(qp.S[k])});
  }
  return scale;
}

// The data that the IPM needs each solve: which inequality sides are finite (mask) and their
// bound values (d, zero on absent sides so that no infinity enters an arithmetic expression); the
// stage matrices on z = [u; x] in contiguous storage, so that each product is one small kernel.
void RiccatiIpm::load_data(const OcpQp& qp) {
  n_active_ = 0;
  cost_scale_ = cost_scale(qp);
  for (Index k = 0; k <= dims_.N; ++k) {
    detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz;
    double* mask = mask_ + s.oi;
    double* d = d_ + s.oi;
    auto set_row = [&](Index i, double lb, double ub, bool use) {
      const bool has_l = use && std::isfinite(lb);
      const bool has_u = use && std::isfinite(ub);
      mask[i] = has_l ? 1.0 : 0.0;
      d[i] = has_l ? lb : 0.0;
      mask[ni + i] = has_u ? 1.0 : 0.0;
      d[ni + i] = has_u ? ub : 0.0;
      n_active_ += (has_l ? 1 : 0) + (has_u ? 1 : 0);
    };
    const auto ku = static_cast<std::size_t>(k);
    for (Index i = 0; i < s.nbu; ++i) {
      set_row(i, qp.lbu[ku][i], qp.ubu[ku][i], true);
      s.idxb[i] = qp.idxbu[ku][static_cast<std::size_t>(i)];
    }
    // With x_0 fixed, bounds on x_0 are constants and are dropped (see ocp_qp.hpp).
    const bool use_x = !(k == 0 && dims_.x0_fixed);
    for (Index i = 0; i < s.nbx; ++i) {
      set_row(s.nbu + i, qp.lbx[ku][i], qp.ubx[ku][i], use_x);
      s.idxb[s.nbu + i] = nu + qp.idxbx[ku][static_cast<std::size_t>(i)];
    }
    for (Index i = 0; i < s.ng; ++i) set_row(s.nb + i, qp.lg[ku][i], qp.ug[ku][i], true);

    const Matrix& Q = qp.Q[ku];
    const Matrix& R = qp.R[ku];
    const Matrix& Sm = qp.S[ku];
    double* H = s.H;
    double* H0 = s.H0;
    for (Index j = 0; j < nu; ++j) {
      for (Index i = 0; i < nu; ++i) H[i + j * nz] = R(i, j);
      for (Index i = 0; i < nx; ++i) H[nu + i + j * nz] = Sm(j, i);
    }
    for (Index j = 0; j < nx; ++j) {
      for (Index i = 0; i < nu; ++i) H[i + (nu + j) * nz] = Sm(i, j);
      for (Index i = 0; i < nx; ++i) H[nu + i + (nu + j) * nz] = Q(i, j);  // the data as given
    }
    // The factorization reads lower triangles only; Q enters as (Q + Q')/2, as it did when P was
    // symmetrized after the recursion (R: its lower triangle, as Eigen::LLT read it).
    for (Index j = 0; j < nz; ++j) {
      for (Index i = j; i < nz; ++i) H0[i + j * nz] = H[i + j * nz];
    }
    for (Index j = 0; j < nx; ++j) {
      for (Index i = j; i < nx; ++i) H0[nu + i + (nu + j) * nz] = 0.5 * (Q(i, j) + Q(j, i));
    }
    double* hv = hv_ + s.oz;
    for (Index i = 0; i < nu; ++i) hv[i] = qp.r[ku][i];
    for (Index i = 0; i < nx; ++i) hv[nu + i] = qp.q[ku][i];
    if (k < dims_.N) {
      const Index nx1 = s.nx1;
      for (Index j = 0; j < nu; ++j)
        for (Index i = 0; i < nx1; ++i) s.BA[i + j * nx1] = qp.B[ku](i, j);
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < nx1; ++i) s.BA[i + (nu + j) * nx1] = qp.A[ku](i, j);
      for (Index i = 0; i < nx1; ++i) b_[s.op + i] = qp.b[ku][i];
      if (avx2_products(s)) {
        for (Index j = 0; j < nz; ++j)
          for (Index i = 0; i < nx1; ++i) s.BAt[j + i * nz] = s.BA[i + j * nx1];
      }
    }
    if (s.ng > 0) {
      const Index ng = s.ng;
      for (Index j = 0; j < nu; ++j)
        for (Index i = 0; i < ng; ++i) s.DC[i + j * ng] = qp.D[ku](i, j);
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < ng; ++i) s.DC[i + (nu + j) * ng] = qp.C[ku](i, j);
    }
  }
}

void RiccatiIpm::init_cold(const OcpQp& qp) {
  // The initial multipliers scale with the cost: with Hessian entries of 1e6 the optimal
  // multipliers are of that size too, and starting them at 1 costs dozens of short steps.
  const double mu0 = options_.mu0 * cost_scale_;
  std::fill(z_, z_ + nz_all_, 0.0);
  std::fill(pi_, pi_ + np_all_, 0.0);
  if (dims_.x0_fixed) std::copy(qp.x0.data(), qp.x0.data() + st_[0].nx, z_ + st_[0].nu);
  for (const detail::RiccatiStage& s : st_) {
    double* g = gz_ + s.og;
    dispatch(s.kind, [&](auto sz) { K::gz<decltype(sz)>(s, z_ + s.oz, g); });
    const Index ni = s.ni;
    const double* mask = mask_ + s.oi;
    const double* d = d_ + s.oi;
    double* t = t_ + s.oi;
    double* lam = lam_ + s.oi;
    for (Index i = 0; i < ni; ++i) {
      const double sl = g[i] - d[i], su = d[ni + i] - g[i];
      t[i] = mask[i] > 0.0 ? std::max(sl, options_.initial_slack) : 1.0;
      t[ni + i] = mask[ni + i] > 0.0 ? std::max(su, options_.initial_slack) : 1.0;
    }
    for (Index i = 0; i < 2 * ni; ++i) lam[i] = mask[i] * (mu0 / t[i]);
  }
}

void RiccatiIpm::init_warm(const OcpQp& qp, const OcpQpSolution& g) {
  // Slacks are in the constraints' units, multipliers in the cost's: separate floors.
  const double push = options_.warm_start_push;
  const double push_lam = options_.warm_start_multiplier_push;
  for (Index k = 0; k <= dims_.N; ++k) {
    const detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    const auto ku = static_cast<std::size_t>(k);
    std::copy(g.u[ku].data(), g.u[ku].data() + s.nu, z_ + s.oz);
    std::copy(g.x[ku].data(), g.x[ku].data() + s.nx, z_ + s.oz + s.nu);
    if (k < dims_.N) std::copy(g.pi[ku].data(), g.pi[ku].data() + s.nx1, pi_ + s.op);
  }
  if (dims_.x0_fixed) std::copy(qp.x0.data(), qp.x0.data() + st_[0].nx, z_ + st_[0].nu);
  for (Index k = 0; k <= dims_.N; ++k) {
    const detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    const auto ku = static_cast<std::size_t>(k);
    const Index ni = s.ni, nbu = s.nbu, nb = s.nb;
    double* lam = lam_ + s.oi;
    double* t = t_ + s.oi;
    const double* mask = mask_ + s.oi;
    const double* d = d_ + s.oi;
    auto put = [](const Vector& src, double* dst) { std::copy(src.data(), src.data() + src.size(), dst); };
    put(g.lam_lbu[ku], lam);
    put(g.lam_lbx[ku], lam + nbu);
    put(g.lam_lg[ku], lam + nb);
    put(g.lam_ubu[ku], lam + ni);
    put(g.lam_ubx[ku], lam + ni + nbu);
    put(g.lam_ug[ku], lam + ni + nb);
    double* gg = gz_ + s.og;
    dispatch(s.kind, [&](auto sz) { K::gz<decltype(sz)>(s, z_ + s.oz, gg); });
    // The guess is pushed into the interior: an IPM cannot start on the boundary (t = 0 or
    // lam = 0 would freeze that side), and a guess with a large complementarity gap is not warm.
    for (Index i = 0; i < ni; ++i) {
      const double sl = gg[i] - d[i], su = d[ni + i] - gg[i];
      const bool al = mask[i] > 0.0, au = mask[ni + i] > 0.0;
      t[i] = al ? std::max(sl, push) : 1.0;
      t[ni + i] = au ? std::max(su, push) : 1.0;
      lam[i] = al && std::isfinite(lam[i]) ? std::max(lam[i], push_lam) : (al ? push_lam : 0.0);
      lam[ni + i] =
          au && std::isfinite(lam[ni + i]) ? std::max(lam[ni + i], push_lam) : (au ? push_lam : 0.0);
    }
  }
}

// Sweep 1: for k = N .. 0, the residuals of stage k at the current iterate; with `factor` also
// its factorization, with `predictor` also the predictor's vector recursion (res_c = lam t). The
// residuals of every stage are computed even when a factorization fails (factor_failed_), so that
// the convergence test sees them. Returns false when a factorization failed.
bool RiccatiIpm::backward(bool factor, bool predictor, double& reg_used) {
  const Index N = dims_.N;
  double stat = 0.0, eq = 0.0, ineq = 0.0, comp = 0.0, gap = 0.0;
  factor_failed_ = false;
  for (Index k = N; k >= 0; --k) {
    const detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    dispatch(s.kind, [&](auto sz) {
      using S = decltype(sz);
      K::residuals<S>(*this, k, stat, eq, ineq, comp, gap);
      if (!factor || factor_failed_) return;
      if (!K::factor<S>(*this, k, reg_used)) {
        factor_failed_ = true;
        return;
      }
      if (predictor) {
        const double* lam = lam_ + s.oi;
        const double* t = t_ + s.oi;
        double* rc = res_c_ + s.oi;
        for (Index i = 0; i < 2 * s.ni; ++i) rc[i] = lam[i] * t[i];
        K::vector<S>(*this, k, false);
      }
    });
  }
  res_stat_ = stat;
  res_eq_ = eq;
  res_ineq_ = ineq;
  res_comp_ = comp;
  gap_ = gap;
  mu_ = n_active_ > 0 ? gap / static_cast<double>(n_active_) : 0.0;
  return !factor_failed_;
}

void RiccatiIpm::backward_vector(bool correction) {
  for (Index k = dims_.N; k >= 0; --k) {
    dispatch(st_[static_cast<std::size_t>(k)].kind,
             [&](auto sz) { K::vector<decltype(sz)>(*this, k, correction); });
  }
}

void RiccatiIpm::forward(bool correction, bool need_dpi) {
  const detail::RiccatiStage& s0 = st_[0];
  double* dx0 = dz_ + s0.oz + s0.nu;
  if (dims_.x0_fixed || s0.nx == 0) {
    std::fill(dx0, dx0 + s0.nx, 0.0);
  } else {
    const double* p0 = lp_ + s0.oz + s0.nu;
    for (Index i = 0; i < s0.nx; ++i) dx0[i] = -p0[i];
    sd::trsv_ln(s0.nx, s0.P0, s0.nx, dx0);
    sd::trsv_lt(s0.nx, s0.P0, s0.nx, dx0);
  }
  for (Index k = 0; k <= dims_.N; ++k) {
    dispatch(st_[static_cast<std::size_t>(k)].kind,
             [&](auto sz) { K::forward<decltype(sz)>(*this, k, correction, need_dpi); });
  }
}

// One step of iterative refinement on the full (uncondensed) Newton system. Condensing puts
// W = lam / t, which reaches 1e12 and more near the solution, into the stage Hessians; the
// condensed solve then leaves an error of about eps * W * |dz| in the stationarity block. The
// residual rho of the full system is computed from the unscaled data and solved for with the
// same factorization.
void RiccatiIpm::refine() {
  for (Index k = 0; k <= dims_.N; ++k) {
    dispatch(st_[static_cast<std::size_t>(k)].kind,
             [&](auto sz) { K::refine_residual<decltype(sz)>(*this, k); });
  }
  // Keep the first solution (the correction solve overwrites every entry of the step).
  std::swap(dz_, sdz_);
  std::swap(dpi_, sdpi_);
  std::swap(dlam_, sdlam_);
  std::swap(dt_, sdt_);
  backward_vector(true);
  forward(true, true);
  for (Index i = 0; i < nz_all_; ++i) dz_[i] += sdz_[i];
  for (Index i = 0; i < np_all_; ++i) dpi_[i] += sdpi_[i];
  for (Index i = 0; i < ni_all_; ++i) {
    dlam_[i] += sdlam_[i];
    dt_[i] += sdt_[i];
  }
}

double RiccatiIpm::centred_step(double alpha) const {
  return detail::ipm::centred_step(ni_all_, n_active_, lam_, t_, dlam_, dt_, mask_, options_.centrality, alpha);
}

double RiccatiIpm::max_step(double cap) const { return detail::ipm::max_step(ni_all_, lam_, t_, dlam_, dt_, cap); }

// Farkas: with y = (pi, lam) >= 0 on the inequalities, if E'pi - G'(lam_l - lam_u) = 0 on the free
// variables and pi'c + lam_l'lb - lam_u'ub > 0 (c the constant of the dynamics, x0's terms moved
// into the constants), no z satisfies the constraints (formulation.md, "Certificates"). The value
// for a feasible zf is at most ||zf||_1 ||s||_inf, so it must beat that with the current iterate
// standing in for zf.
bool RiccatiIpm::infeasibility_certificate(bool use_step) {
  const Index N = dims_.N;
  const double* PI = use_step ? dpi_ : pi_;
  const double* LAM = use_step ? dlam_ : lam_;
  double ny = nanmax(sd::amax(np_all_, PI), sd::amax(ni_all_, LAM));
  double neg = 0.0;
  for (Index i = 0; i < ni_all_; ++i) neg = std::max(neg, -LAM[i]);
  if (!(ny > 0.0) || !std::isfinite(ny)) return false;
  double sn = 0.0, value = 0.0, z1 = 0.0;
  for (Index k = 0; k <= N; ++k) {
    const detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    const double* pi = PI + s.op;
    const double* lam = LAM + s.oi;
    const double* z = z_ + s.oz;
    const double* d = d_ + s.oi;
    const Index ni = s.ni, nu = s.nu, nx = s.nx, nz = s.nz, nx1 = s.nx1;
    const bool fixed0 = (k == 0 && dims_.x0_fixed);
    double* ss = sz_ + s.oz;  // [su; sx] = E'pi - G'(lam_l - lam_u) on the stage's variables
    std::fill(ss, ss + nz, 0.0);
    if (k < N) {
      sd::gemv_t(nx1, nz, 1.0, s.BA, nx1, pi, ss);
      for (Index i = 0; i < nx1; ++i) value += pi[i] * b_[s.op + i];
      if (fixed0) {
        double* ax0 = pbp_ + s.op;  // the constant A_0 x0
        std::fill(ax0, ax0 + nx1, 0.0);
        sd::gemv_n(nx1, nx, 1.0, s.BA + nu * nx1, nx1, z + nu, ax0);
        for (Index i = 0; i < nx1; ++i) value += pi[i] * ax0[i];
      }
    }
    if (k > 0) {
      const double* pm = PI + st_[static_cast<std::size_t>(k - 1)].op;
      for (Index i = 0; i < nx; ++i) ss[nu + i] -= pm[i];
    }
    double* v = v_ + s.og;
    for (Index i = 0; i < ni; ++i) v[i] = lam[ni + i] - lam[i];
    dispatch(s.kind, [&](auto szt) { K::add_gt<decltype(szt)>(s, v, ss); });
    for (Index i = 0; i < ni; ++i) value += lam[i] * d[i] - lam[ni + i] * d[ni + i];
    if (fixed0 && s.ng > 0) {
      // g = C x0 + D u: the bounds on D u are lb - C x0 and ub - C x0.
      double* cx0 = dgz_ + s.og + s.nb;
      std::fill(cx0, cx0 + s.ng, 0.0);
      sd::gemv_n(s.ng, nx, 1.0, s.DC + nu * s.ng, s.ng, z + nu, cx0);
      for (Index i = 0; i < s.ng; ++i) value += v[s.nb + i] * cx0[i];
    } else if (!fixed0) {
      for (Index i = 0; i < nx; ++i) z1 += std::abs(z[nu + i]);
    }
    if (!fixed0) sn = nanmax(sn, sd::amax(nx, ss + nu));
    sn = nanmax(sn, sd::amax(nu, ss));
    for (Index i = 0; i < nu; ++i) z1 += std::abs(z[i]);
  }
  sn /= ny;
  value /= ny;
  neg /= ny;
  const double tol = options_.infeasibility_tolerance;
  return sn <= tol && neg <= tol && value > std::max(tol, 10.0 * z1 * sn);
}

// A recession direction d (the Newton step, normalized) with H d = 0, E d = 0, G d >= 0 on the
// finite lower sides and <= 0 on the finite upper sides, and a negative slope [q; r]'d makes the
// cost unbounded below (formulation.md, "Certificates"). The cheap tests (loops over the whole
// horizon's arrays) run first: on most iterations the slope or E d already rules the certificate
// out and H d is never formed.
bool RiccatiIpm::unboundedness_certificate() {
  const double nd = sd::amax(nz_all_, dz_);
  if (!(nd > 0.0) || !std::isfinite(nd)) return false;
  double slope = 0.0;
  for (Index i = 0; i < nz_all_; ++i) slope += hv_[i] * dz_[i];
  // E dz = -res_pi by construction of the forward substitution: its norm is res_eq_.
  const double tol = options_.unboundedness_tolerance;
  if (!(res_eq_ / nd <= tol && slope / nd < -std::sqrt(tol))) return false;
  double hn = 0.0, rec = 0.0;
  for (Index k = 0; k <= dims_.N; ++k) {
    const detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    const Index ni = s.ni;
    const double* dz = dz_ + s.oz;
    double* dg = dgz_ + s.og;
    const double* mask = mask_ + s.oi;
    dispatch(s.kind, [&](auto szt) { K::gz<decltype(szt)>(s, dz, dg); });  // G dz of the refined step
    for (Index i = 0; i < ni; ++i) {
      if (mask[i] > 0.0) rec = std::max(rec, -dg[i]);
      if (mask[ni + i] > 0.0) rec = std::max(rec, dg[i]);
    }
    double* hz = hz_ + s.oz;
    std::fill(hz, hz + s.nz, 0.0);
    sd::gemv_n(s.nz, s.nz, 1.0, s.H, s.nz, dz, hz);
    if (!(k == 0 && dims_.x0_fixed)) hn = nanmax(hn, sd::amax(s.nx, hz + s.nu));
    hn = nanmax(hn, sd::amax(s.nu, hz));
  }
  return hn / nd <= tol && rec / nd <= tol;
}

// The cost at the current iterate, with the preallocated scratch (OcpQp::objective allocates).
double RiccatiIpm::objective_value() {
  double f = 0.0;
  for (const detail::RiccatiStage& s : st_) {
    const double* z = z_ + s.oz;
    double* hz = hz_ + s.oz;
    std::fill(hz, hz + s.nz, 0.0);
    sd::gemv_n(s.nz, s.nz, 0.5, s.H, s.nz, z, hz);
    for (Index i = 0; i < s.nz; ++i) f += z[i] * hz[i] + hv_[s.oz + i] * z[i];
  }
  return f;
}

void RiccatiIpm::store(OcpQpSolution& sol) const {
  for (Index k = 0; k <= dims_.N; ++k) {
    const detail::RiccatiStage& s = st_[static_cast<std::size_t>(k)];
    const auto ku = static_cast<std::size_t>(k);
    const Index ni = s.ni, nbu = s.nbu, nb = s.nb;
    const double* z = z_ + s.oz;
    const double* lam = lam_ + s.oi;
    auto get = [](const double* src, Vector& dst) { std::copy(src, src + dst.size(), dst.data()); };
    get(z + s.nu, sol.x[ku]);
    get(z, sol.u[ku]);
    if (k < dims_.N) get(pi_ + s.op, sol.pi[ku]);
    get(lam, sol.lam_lbu[ku]);
    get(lam + nbu, sol.lam_lbx[ku]);
    get(lam + nb, sol.lam_lg[ku]);
    get(lam + ni, sol.lam_ubu[ku]);
    get(lam + ni + nbu, sol.lam_ubx[ku]);
    get(lam + ni + nb, sol.lam_ug[ku]);
  }
}

RiccatiIpmOptions with_soft_row_warm_start(RiccatiIpmOptions options, double l1_weight) {
  if (l1_weight > 0.0) options.warm_start_multiplier_push = std::max(options.warm_start_multiplier_push, 1e-4 * l1_weight);
  return options;
}

RiccatiIpmResult RiccatiIpm::run(const OcpQp& qp, OcpQpSolution& solution, bool warm) {
  const auto start = std::isfinite(options_.max_time_s) ? std::chrono::steady_clock::now()
                                                        : std::chrono::steady_clock::time_point{};
  RiccatiIpmResult res;
  if (!same_dims(qp.dims) || !solution.matches(dims_)) {
    res.status = SolveStatus::Failed;
    res.message = "dims differ from setup";
    return res;
  }
  if (bound_ != mem_.data()) bind();  // the solver was copied
  load_data(qp);
  if (warm) {
    init_warm(qp, solution);
  } else {
    init_cold(qp);
  }
  const RiccatiIpmOptions& o = options_;
  const double m = static_cast<double>(n_active_);
  double final_reg = 0.0;  // the last factorization's shift
  auto finish = [&](SolveStatus status, const char* message) {
    res.status = status;
    res.message = message;
    res.res_stationarity = res_stat_;
    res.res_equality = res_eq_;
    res.res_inequality = res_ineq_;
    res.res_complementarity = res_comp_;
    res.final_regularization = final_reg;
    res.max_multiplier = sd::amax(ni_all_, lam_);
    store(solution);
    res.objective = objective_value();
    return res;
  };
  // The certificates are trusted only while their residual stalls (detail::ipm::StallMonitor).
  detail::ipm::StallMonitor stall;
  auto dual_stalled = [&]() { return stall.dual_stalled(res_stat_, o.tol_stationarity * cost_scale_); };
  auto stalled = [&]() {
    return stall.primal_stalled(std::max(res_eq_, res_ineq_), std::max(o.tol_equality, o.tol_inequality));
  };
  // A warm solve not finished after warm_start_restart_after iterations, or whose warm iterate
  // fails numerically, starts again from the cold point (detail::ipm::WarmRestart).
  detail::ipm::WarmRestart restart(warm, o.warm_start_restart_after);
  auto restart_cold = [&](int it) {
    init_cold(qp);
    restart.begin_cold(it, stall, res.cold_restart);
  };
  for (int it = 0;; ++it) {
    // Sweep 1: residuals, factorization and the predictor's recursion. On the last iteration the
    // factorization is not needed; computing it with the residuals still saves a sweep on all
    // the others.
    double reg_now = 0.0;
    const bool factored = backward(true, true, reg_now);
    final_reg = reg_now;
    res.iterations = it;
    stall.record(std::max(res_eq_, res_ineq_), res_stat_);
    if (!(std::isfinite(res_stat_) && std::isfinite(res_eq_) && std::isfinite(res_ineq_) &&
          std::isfinite(res_comp_))) {
      if (restart.warm()) {
        restart_cold(it--);  // the loop's ++it: the cold point is iterate `it` again
        continue;
      }
      return finish(SolveStatus::NumericalFailure, "non-finite iterate");
    }
    // Stationarity is a sum of cost-sized terms: its rounding floor grows with the cost's scale.
    if (res_stat_ <= o.tol_stationarity * cost_scale_ && res_eq_ <= o.tol_equality &&
        res_ineq_ <= o.tol_inequality && res_comp_ <= o.tol_complementarity) {
      return finish(SolveStatus::Solved, "solved");
    }
    if (stalled() && infeasibility_certificate(false)) {
      return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
    }
    if (restart.warm() && (restart.due(it) || !factored)) {
      restart_cold(it--);
      continue;
    }
    if (restart.capped(it, o.max_iterations)) return finish(SolveStatus::MaxIterations, "iteration limit");
    if (std::isfinite(o.max_time_s) &&  // no clock read without a budget
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > o.max_time_s)
      return finish(SolveStatus::TimeLimit, "time budget exhausted");
    if (!factored) {
      return finish(SolveStatus::NumericalFailure, "Riccati factor indefinite after regularization");
    }
    res.max_regularization = std::max(res.max_regularization, reg_now);
    if (n_active_ > 0) {
      // Predictor (affine scaling, target lam_i t_i = 0): its recursion ran in sweep 1.
      forward(false, false);
      const double a_aff = max_step(1.0);
      double gap_aff = 0.0;
      for (Index i = 0; i < ni_all_; ++i) {
        gap_aff += (lam_[i] + a_aff * dlam_[i]) * (t_[i] + a_aff * dt_[i]);
      }
      const double mu_aff = gap_aff / m;
      const double ratio = mu_aff / mu_;
      const double sigma = mu_ > 0.0 ? std::clamp(ratio * ratio * ratio, 0.0, 1.0) : 0.0;
      // Corrector: centring sigma mu plus Mehrotra's second-order term dlam_aff .* dt_aff. The
      // target never goes below a tenth of the complementarity tolerance: aiming lower buys nothing
      // and drives slacks to 1e-17, where W = lam / t swamps the Riccati factors in rounding.
      const double target = std::max(sigma * mu_, 0.1 * o.tol_complementarity);
      for (Index i = 0; i < ni_all_; ++i) {
        res_c_[i] = mask_[i] * ((lam_[i] * t_[i] + dlam_[i] * dt_[i]) - target);
      }
      backward_vector(false);
    } else {
      // No inequalities: res_c = lam t = 0, and sweep 1's recursion is already the Newton step's.
      std::fill(res_c_, res_c_ + ni_all_, 0.0);
    }
    forward(false, true);
    // A regularized factorization is only an approximation of the Newton matrix: refine it.
    // Otherwise refine when the condensed barrier weights are large enough for the condensed
    // solve to lose digits (W * eps beyond 1e-6 of the Hessian's scale), the case the refinement
    // was written for.
    int refinements = 0;
    if (reg_now > 0.0) {
      refinements = 1 + o.extra_refinement_steps;
    } else if (o.refine_weight_ratio > 0.0) {
      const double wmax = sd::amax(ng_all_, w_);
      if (!(wmax <= o.refine_weight_ratio * cost_scale_)) refinements = 1;
    } else {
      refinements = 1;
    }
    for (int r = 0; r < refinements; ++r) refine();
    if (stalled() && infeasibility_certificate(true)) {
      return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
    }
    // The recession test only when the Newton matrix needed a shift (a direction of zero
    // curvature) or stationarity stalls: on a bounded problem neither lasts.
    if ((reg_now > 0.0 || dual_stalled()) && unboundedness_certificate()) {
      return finish(SolveStatus::Unbounded, "dual infeasible (unbounded direction)");
    }
    double alpha = o.step_fraction * max_step(1.0 / o.step_fraction);
    alpha = std::min(1.0, alpha);
    if (n_active_ > 0) alpha = centred_step(alpha);
    for (Index i = 0; i < nz_all_; ++i) z_[i] += alpha * dz_[i];
    for (Index i = 0; i < np_all_; ++i) pi_[i] += alpha * dpi_[i];
    for (Index i = 0; i < ni_all_; ++i) {
      lam_[i] += alpha * dlam_[i];
      t_[i] += alpha * dt_[i];
    }
    const double zmax =
        nanmax(nanmax(sd::amax(nz_all_, z_), sd::amax(np_all_, pi_)), sd::amax(ni_all_, lam_));
    if (!(zmax <= o.divergence_limit)) {
      if (restart.warm()) {
        restart_cold(it + 1);
        continue;
      }
      res.iterations = it + 1;
      double unused = 0.0;
      backward(false, false, unused);  // residuals only
      if (stalled() && infeasibility_certificate(false)) {
        return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
      }
      res.diverged = true;
      return finish(SolveStatus::NumericalFailure, "iterates diverge without a certificate");
    }
  }
}

}  // namespace nmpc
