#include "nmpc/qp/stage_active_set.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>

// The recursion (docs/formulation.md's notation; the fixed inputs' columns of B, S and R moved
// into b, q and r, each fixed input alone in its row of R with the value as its answer):
//   P_N = Q_N, p_N = q_N;  for k = N-1 .. 0:
//   Ru = R + B'P B,  Sk = S + B'P A,  ru = r + B'(P b + p),  K = -Ru^{-1} Sk,  kff = -Ru^{-1} ru,
//   P = Q + A'P A + Sk'K,  p = q + A'(P b + p) + Sk' kff   (P, p: the next stage's on the right);
// forward: u_k = K x_k + kff, x_{k+1} = A x_k + B u_k + b, pi_k = P_{k+1} x_{k+1} + p_{k+1}.

namespace nmpc {
namespace {

// The multiplier of a side with a finite bound (absent sides carry none, whatever the guess says).
double side_multiplier(double lam, double bound) { return std::isfinite(bound) && std::isfinite(lam) ? lam : 0.0; }

// v within [lb, ub] to tol (NaN: not).
bool within(double v, double lb, double ub, double tol) { return v >= lb - tol && v <= ub + tol; }

// The specialized sizes: every stage nx in {2, ..., 6} and nu in {1, 2, 3} (RiccatiIpm's), the
// last stage without inputs; every other QP takes the general recursion (kind 0).
constexpr int kMinNx = 2, kMaxNx = 6, kMaxNu = 3;

int kind_of(const OcpQpDims& d) {
  const Index nx = d.nx[0], nu = d.nu[0];
  if (nx < kMinNx || nx > kMaxNx || nu < 1 || nu > kMaxNu) return 0;
  for (Index k = 0; k <= d.N; ++k)
    if (d.nx[k] != nx || (k < d.N && d.nu[k] != nu)) return 0;
  return 1 + static_cast<int>(nx - kMinNx) * kMaxNu + static_cast<int>(nu - 1);
}

template <int Kind, class F>
bool with_kind(F& f) {
  constexpr int nx = (Kind - 1) / kMaxNu + kMinNx, nu = (Kind - 1) % kMaxNu + 1;
  return f.template operator()<nx, nu>();
}

template <class F>
bool dispatch(int kind, F&& f) {
  switch (kind) {
#define NMPC_KIND(K) \
  case K: return with_kind<K>(f);
    NMPC_KIND(1) NMPC_KIND(2) NMPC_KIND(3) NMPC_KIND(4) NMPC_KIND(5)
    NMPC_KIND(6) NMPC_KIND(7) NMPC_KIND(8) NMPC_KIND(9) NMPC_KIND(10)
    NMPC_KIND(11) NMPC_KIND(12) NMPC_KIND(13) NMPC_KIND(14) NMPC_KIND(15)
#undef NMPC_KIND
    default: return f.template operator()<-1, -1>();
  }
}
static_assert((kMaxNx - kMinNx + 1) * kMaxNu == 15, "one case per kind");

constexpr int eigen_size(int n) { return n < 0 ? Eigen::Dynamic : n; }

}  // namespace

StageActiveSet::StageActiveSet(const RiccatiIpmOptions& options) : options_(options) {}

void StageActiveSet::setup(const OcpQpDims& dims) {
  dims.validate();
  is_setup_ = false;
  tried_ = answered_ = 0;
  dims_ = dims;
  if (!dims.x0_fixed || dims.nu[dims.N] > 0) return;
  const auto n = static_cast<std::size_t>(dims.N + 1);
  fixed_.assign(n, {});
  fixed_lam_.assign(n, Vector());
  oP_.assign(n, 0);
  op_.assign(n, 0);
  oK_.assign(n, 0);
  ok_.assign(n, 0);
  Index offset = 0, mx = 0, mu = 0;
  for (Index k = 0; k <= dims.N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = dims.nx[ku], nu = dims.nu[ku];
    fixed_[ku].assign(static_cast<std::size_t>(dims.nbu[ku]), 0);
    fixed_lam_[ku] = Vector::Zero(dims.nbu[ku]);
    oP_[ku] = offset;
    offset += nx * nx;
    op_[ku] = offset;
    offset += nx;
    oK_[ku] = offset;
    offset += nu * nx;
    ok_[ku] = offset;
    offset += nu;
    mx = std::max(mx, nx);
    mu = std::max(mu, nu);
  }
  o_scratch_ = offset;
  // Rm, Sm, Bm, rm, qm, bm, PA, PB, pb, Ru, Sk, ru: one stage's.
  offset += mu * mu + mu * mx + mx * mu + mu + mx + mx + mx * mx + mx * mu + mx + mu * mu + mu * mx + mu;
  mem_ = Vector::Zero(offset);
  answer_ = OcpQpSolution(dims);
  Index boxes = 0;
  for (Index k = 0; k <= dims.N; ++k) boxes += dims.nbu[k];
  exchanges_.clear();
  exchanges_.reserve(static_cast<std::size_t>(boxes));
  kind_ = kind_of(dims);
  is_setup_ = true;
}

bool StageActiveSet::guess_active_set(const OcpQp& qp, const OcpQpSolution& guess) {
  const Index N = dims_.N;
  double largest = 0.0;
  auto take = [&](double lam, double bound) { largest = std::max(largest, side_multiplier(lam, bound)); };
  for (Index k = 0; k <= N; ++k) {
    for (Index j = 0; j < dims_.nbu[k]; ++j) {
      take(guess.lam_lbu[k][j], qp.lbu[k][j]);
      take(guess.lam_ubu[k][j], qp.ubu[k][j]);
    }
    for (Index j = 0; j < dims_.nbx[k]; ++j) {
      take(guess.lam_lbx[k][j], qp.lbx[k][j]);
      take(guess.lam_ubx[k][j], qp.ubx[k][j]);
    }
    for (Index j = 0; j < dims_.ng[k]; ++j) {
      take(guess.lam_lg[k][j], qp.lg[k][j]);
      take(guess.lam_ug[k][j], qp.ug[k][j]);
    }
  }
  const double cut = 1e-6 * largest;
  auto active = [&](double lam, double bound) {
    const double m = side_multiplier(lam, bound);
    return m > cut && m > 0.0;
  };
  for (Index k = 0; k <= N; ++k) {
    if (k > 0)  // x_0's bounds do not hold: it is data (OcpQp's header)
      for (Index j = 0; j < dims_.nbx[k]; ++j)
        if (active(guess.lam_lbx[k][j], qp.lbx[k][j]) || active(guess.lam_ubx[k][j], qp.ubx[k][j])) return false;
    for (Index j = 0; j < dims_.ng[k]; ++j)
      if (active(guess.lam_lg[k][j], qp.lg[k][j]) || active(guess.lam_ug[k][j], qp.ug[k][j])) return false;
    auto& fixed = fixed_[static_cast<std::size_t>(k)];
    for (Index j = 0; j < dims_.nbu[k]; ++j) {
      const double l = side_multiplier(guess.lam_lbu[k][j], qp.lbu[k][j]);
      const double h = side_multiplier(guess.lam_ubu[k][j], qp.ubu[k][j]);
      fixed[static_cast<std::size_t>(j)] = active(guess.lam_lbu[k][j], qp.lbu[k][j]) ||
                                                   active(guess.lam_ubu[k][j], qp.ubu[k][j])
                                               ? (l >= h ? -1 : 1)
                                               : 0;
    }
  }
  return true;
}

template <int NX, int NU>
bool StageActiveSet::recursion(const OcpQp& qp) {
  constexpr int X = eigen_size(NX), U = eigen_size(NU);
  using MXX = Eigen::Matrix<double, X, X>;
  using MXU = Eigen::Matrix<double, X, U>;
  using MUX = Eigen::Matrix<double, U, X>;
  using MUU = Eigen::Matrix<double, U, U>;
  using VX = Eigen::Matrix<double, X, 1>;
  using VU = Eigen::Matrix<double, U, 1>;
  const Index N = dims_.N;
  double* mem = mem_.data();
  auto nx_of = [&](Index k) { return NX >= 0 ? Index{NX} : dims_.nx[k]; };
  auto nu_of = [&](Index k) { return NU >= 0 ? Index{NU} : dims_.nu[k]; };
  {
    const Index nx = nx_of(N);
    Eigen::Map<MXX>(mem + oP_[N], nx, nx) = qp.Q[N];
    Eigen::Map<VX>(mem + op_[N], nx) = qp.q[N];
  }
  Index mx = 0, mu = 0;
  for (Index k = 0; k <= N; ++k) {
    mx = std::max(mx, dims_.nx[k]);
    mu = std::max(mu, dims_.nu[k]);
  }
  double* w = mem + o_scratch_;
  double *sRm = w, *sSm = sRm + mu * mu, *sBm = sSm + mu * mx, *srm = sBm + mx * mu, *sqm = srm + mu,
         *sbm = sqm + mx, *sPA = sbm + mx, *sPB = sPA + mx * mx, *spb = sPB + mx * mu, *sRu = spb + mx,
         *sSk = sRu + mu * mu, *sru = sSk + mu * mx;
  for (Index k = N - 1; k >= 0; --k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k), nx1 = nx_of(k + 1);
    Eigen::Map<const MXX> A(qp.A[ku].data(), nx1, nx);
    const auto& fixed = fixed_[ku];
    const bool any_fixed = std::any_of(fixed.begin(), fixed.end(), [](signed char f) { return f != 0; });
    // A stage without fixed inputs reads its data where it is; one with them, a modified copy.
    const double* Rd = any_fixed ? sRm : qp.R[ku].data();
    const double* Sd = any_fixed ? sSm : qp.S[ku].data();
    const double* Bd = any_fixed ? sBm : qp.B[ku].data();
    const double* rd = any_fixed ? srm : qp.r[ku].data();
    const double* qd = any_fixed ? sqm : qp.q[ku].data();
    const double* bd = any_fixed ? sbm : qp.b[ku].data();
    if (any_fixed) {
      Eigen::Map<MUU> Rm(sRm, nu, nu);
      Eigen::Map<MUX> Sm(sSm, nu, nx);
      Eigen::Map<MXU> Bm(sBm, nx1, nu);
      Eigen::Map<VU> rm(srm, nu);
      Eigen::Map<VX> qm(sqm, nx);
      Eigen::Map<VX> bm(sbm, nx1);
      Rm = qp.R[ku];
      Sm = qp.S[ku];
      Bm = qp.B[ku];
      rm = qp.r[ku];
      qm = qp.q[ku];
      bm = qp.b[ku];
      for (Index j = 0; j < dims_.nbu[k]; ++j) {  // the fixed values into the linear terms ...
        const signed char side = fixed[static_cast<std::size_t>(j)];
        if (side == 0) continue;
        const Index i = qp.idxbu[ku][static_cast<std::size_t>(j)];
        const double v = side < 0 ? qp.lbu[ku][j] : qp.ubu[ku][j];
        rm += qp.R[ku].col(i) * v;
        qm += qp.S[ku].row(i).transpose() * v;
        bm += qp.B[ku].col(i) * v;
      }
      for (Index j = 0; j < dims_.nbu[k]; ++j) {  // ... and each fixed input alone: u_i - v = 0
        const signed char side = fixed[static_cast<std::size_t>(j)];
        if (side == 0) continue;
        const Index i = qp.idxbu[ku][static_cast<std::size_t>(j)];
        Rm.row(i).setZero();
        Rm.col(i).setZero();
        Rm(i, i) = 1.0;
        Sm.row(i).setZero();
        Bm.col(i).setZero();
        rm[i] = -(side < 0 ? qp.lbu[ku][j] : qp.ubu[ku][j]);
      }
    }
    Eigen::Map<const MUU> Rm(Rd, nu, nu);
    Eigen::Map<const MUX> Sm(Sd, nu, nx);
    Eigen::Map<const MXU> Bm(Bd, nx1, nu);
    Eigen::Map<const VU> rm(rd, nu);
    Eigen::Map<const VX> qm(qd, nx);
    Eigen::Map<const VX> bm(bd, nx1);
    Eigen::Map<const MXX> P1(mem + oP_[k + 1], nx1, nx1);
    Eigen::Map<const VX> p1(mem + op_[k + 1], nx1);
    Eigen::Map<MXX> PA(sPA, nx1, nx);
    Eigen::Map<MXU> PB(sPB, nx1, nu);
    Eigen::Map<VX> pb(spb, nx1);
    Eigen::Map<MUU> Ru(sRu, nu, nu);
    Eigen::Map<MUX> Sk(sSk, nu, nx);
    Eigen::Map<VU> ru(sru, nu);
    PA.noalias() = P1 * A;
    PB.noalias() = P1 * Bm;
    pb = p1;
    pb.noalias() += P1 * bm;
    Ru = Rm;
    Ru.noalias() += Bm.transpose() * PB;
    Sk = Sm;
    Sk.noalias() += Bm.transpose() * PA;
    ru = rm;
    ru.noalias() += Bm.transpose() * pb;
    // Ru = L L' in place (lower triangle); a pivot that is not positive (to 1e-14 of the largest
    // diagonal entry): not convex on this active set, the caller's solver decides.
    double dmax = 0.0;
    for (Index j = 0; j < nu; ++j) dmax = std::max(dmax, std::abs(Ru(j, j)));
    for (Index j = 0; j < nu; ++j) {
      double d = Ru(j, j);
      for (Index l = 0; l < j; ++l) d -= Ru(j, l) * Ru(j, l);
      if (!(d > 1e-14 * dmax)) return false;
      const double ljj = std::sqrt(d);
      Ru(j, j) = ljj;
      for (Index i = j + 1; i < nu; ++i) {
        double v = Ru(i, j);
        for (Index l = 0; l < j; ++l) v -= Ru(i, l) * Ru(j, l);
        Ru(i, j) = v / ljj;
      }
    }
    // [K kff] = -Ru^{-1} [Sk ru]: two triangular solves per column.
    Eigen::Map<MUX> K(mem + oK_[ku], nu, nx);
    Eigen::Map<VU> kff(mem + ok_[ku], nu);
    auto solve_column = [&](const double* rhs, double* out) {
      for (Index i = 0; i < nu; ++i) {
        double v = rhs[i];
        for (Index l = 0; l < i; ++l) v -= Ru(i, l) * out[l];
        out[i] = v / Ru(i, i);
      }
      for (Index i = nu - 1; i >= 0; --i) {
        double v = out[i];
        for (Index l = i + 1; l < nu; ++l) v -= Ru(l, i) * out[l];
        out[i] = v / Ru(i, i);
      }
      for (Index i = 0; i < nu; ++i) out[i] = -out[i];
    };
    for (Index c = 0; c < nx; ++c) solve_column(Sk.data() + c * nu, K.data() + c * nu);
    solve_column(ru.data(), kff.data());
    Eigen::Map<MXX> P(mem + oP_[ku], nx, nx);
    Eigen::Map<VX> p(mem + op_[ku], nx);
    P = Eigen::Map<const MXX>(qp.Q[ku].data(), nx, nx);
    P.noalias() += A.transpose() * PA;
    P.noalias() += Sk.transpose() * K;
    for (Index j = 0; j < nx; ++j)  // symmetric again (the two products round apart)
      for (Index i = j + 1; i < nx; ++i) P(i, j) = P(j, i) = 0.5 * (P(i, j) + P(j, i));
    p = qm;
    p.noalias() += A.transpose() * pb;
    p.noalias() += Sk.transpose() * kff;
  }
  // Forward, on the original data (the fixed inputs come out at their values).
  answer_.x[0] = qp.x0;
  for (Index k = 0; k < N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k), nx1 = nx_of(k + 1);
    Eigen::Map<const MUX> K(mem + oK_[ku], nu, nx);
    Eigen::Map<const VU> kff(mem + ok_[ku], nu);
    Eigen::Map<const MXX> A(qp.A[ku].data(), nx1, nx);
    Eigen::Map<const MXU> B(qp.B[ku].data(), nx1, nu);
    Eigen::Map<const VX> x(answer_.x[ku].data(), nx);
    Eigen::Map<VU> u(answer_.u[ku].data(), nu);
    Eigen::Map<VX> x1(answer_.x[ku + 1].data(), nx1);
    u = kff;
    u.noalias() += K * x;
    const auto& fixed = fixed_[ku];
    for (Index j = 0; j < dims_.nbu[k]; ++j) {
      const signed char side = fixed[static_cast<std::size_t>(j)];
      if (side != 0) u[qp.idxbu[ku][static_cast<std::size_t>(j)]] = side < 0 ? qp.lbu[ku][j] : qp.ubu[ku][j];
    }
    x1 = qp.b[ku];
    x1.noalias() += A * x;
    x1.noalias() += B * u;
    Eigen::Map<const MXX> P1(mem + oP_[k + 1], nx1, nx1);
    Eigen::Map<const VX> p1(mem + op_[k + 1], nx1);
    Eigen::Map<VX> pi(answer_.pi[ku].data(), nx1);
    pi = p1;
    pi.noalias() += P1 * x1;
  }
  return true;
}

template <int NX, int NU>
StageActiveSet::Verdict StageActiveSet::answer_holds(const OcpQp& qp, RiccatiIpmResult& result) {
  constexpr int X = eigen_size(NX), U = eigen_size(NU);
  using MXX = Eigen::Matrix<double, X, X>;
  using MXU = Eigen::Matrix<double, X, U>;
  using MUX = Eigen::Matrix<double, U, X>;
  using MUU = Eigen::Matrix<double, U, U>;
  using VX = Eigen::Matrix<double, X, 1>;
  using VU = Eigen::Matrix<double, U, 1>;
  const Index N = dims_.N;
  auto nx_of = [&](Index k) { return NX >= 0 ? Index{NX} : dims_.nx[k]; };
  auto nu_of = [&](Index k) { return k == N ? Index{0} : NU >= 0 ? Index{NU} : dims_.nu[k]; };
  // The stationarity tolerance is relative to the cost's scale (RiccatiIpmOptions, cost_scale).
  double scale = 1.0;
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k);
    scale = std::max({scale, Eigen::Map<const MXX>(qp.Q[ku].data(), nx, nx).cwiseAbs().maxCoeff(),
                      Eigen::Map<const VX>(qp.q[ku].data(), nx).cwiseAbs().maxCoeff()});
    if (nu > 0)
      scale = std::max({scale, Eigen::Map<const MUU>(qp.R[ku].data(), nu, nu).cwiseAbs().maxCoeff(),
                        Eigen::Map<const MUX>(qp.S[ku].data(), nu, nx).cwiseAbs().maxCoeff(),
                        Eigen::Map<const VU>(qp.r[ku].data(), nu).cwiseAbs().maxCoeff()});
  }
  const double stat_tol = options_.tol_stationarity * scale;
  const double neg_tol = 0.5 * stat_tol;
  const double viol_tol = 0.5 * options_.tol_inequality;
  double stat = 0.0, viol = 0.0, max_multiplier = 0.0, f = 0.0;
  auto side = [&](double v, double lb, double ub) {
    if (!within(v, lb, ub, viol_tol)) return false;
    viol = std::max({viol, lb - v, v - ub});
    return true;
  };
  Index mx = 0, mu = 0;
  for (Index k = 0; k <= N; ++k) {
    mx = std::max(mx, dims_.nx[k]);
    mu = std::max(mu, dims_.nu[k]);
  }
  double* w = mem_.data() + o_scratch_;
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k);
    Eigen::Map<const VX> x(answer_.x[ku].data(), nx);
    Eigen::Map<const VU> u(answer_.u[ku].data(), nu);
    Eigen::Map<VX> gx(w, nx);            // Q x + S'u + q (+ A' pi_k - pi_{k-1})
    Eigen::Map<VX> qx(w + mx, nx);       // Q x
    Eigen::Map<VU> gu(w + 2 * mx, nu);   // R u + S x + r (+ B' pi_k)
    Eigen::Map<VU> sx(w + 2 * mx + mu, nu);
    Eigen::Map<const MXX> Q(qp.Q[ku].data(), nx, nx);
    Eigen::Map<const VX> q(qp.q[ku].data(), nx);
    qx.noalias() = Q * x;
    gx = qx + q;
    f += x.dot(0.5 * qx + q);
    if (nu > 0) {
      Eigen::Map<const MUU> R(qp.R[ku].data(), nu, nu);
      Eigen::Map<const MUX> S(qp.S[ku].data(), nu, nx);
      Eigen::Map<const VU> r(qp.r[ku].data(), nu);
      sx.noalias() = S * x;
      gu.noalias() = R * u;
      f += u.dot(0.5 * gu + sx + r);
      gu += sx + r;
      gx.noalias() += S.transpose() * u;
    }
    if (k < N) {
      const Index nx1 = nx_of(k + 1);
      Eigen::Map<const VX> pi(answer_.pi[ku].data(), nx1);
      gx.noalias() += Eigen::Map<const MXX>(qp.A[ku].data(), nx1, nx).transpose() * pi;
      if (nu > 0) gu.noalias() += Eigen::Map<const MXU>(qp.B[ku].data(), nx1, nu).transpose() * pi;
    }
    // x_0 is data: its row is no condition.
    if (k > 0) {
      gx -= Eigen::Map<const VX>(answer_.pi[ku - 1].data(), nx);
      const double g = gx.cwiseAbs().maxCoeff();
      if (!(g <= stat_tol)) return Verdict::Fails;
      stat = std::max(stat, g);
    }
    // A fixed input's row is its multiplier: lam_l = g_i at a lower bound, lam_u = -g_i at an
    // upper one; the free inputs' rows are stationarity.
    const auto& fixed = fixed_[ku];
    for (Index j = 0; j < dims_.nbu[k]; ++j) {
      const signed char at = fixed[static_cast<std::size_t>(j)];
      const Index i = qp.idxbu[ku][static_cast<std::size_t>(j)];
      if (at == 0) {
        if (u[i] != u[i]) return Verdict::Fails;
        if (!side(u[i], qp.lbu[ku][j], qp.ubu[ku][j])) exchanges_.push_back({k, j, static_cast<signed char>(u[i] < qp.lbu[ku][j] ? -1 : 1)});
        continue;
      }
      const double lam = at < 0 ? gu[i] : -gu[i];
      if (lam != lam) return Verdict::Fails;
      if (!(lam >= -neg_tol)) exchanges_.push_back({k, j, 0});
      fixed_lam_[ku][j] = std::max(lam, 0.0);
      max_multiplier = std::max(max_multiplier, lam);
      gu[i] = 0.0;
    }
    if (nu > 0) {
      const double g = gu.cwiseAbs().maxCoeff();
      if (!(g <= stat_tol)) return Verdict::Fails;
      stat = std::max(stat, g);
    }
    // A violated state bound or general row is not an input to fix: the caller's solver.
    if (k > 0)
      for (Index j = 0; j < dims_.nbx[k]; ++j)
        if (!side(x[qp.idxbx[ku][static_cast<std::size_t>(j)]], qp.lbx[ku][j], qp.ubx[ku][j])) return Verdict::Fails;
    for (Index j = 0; j < dims_.ng[k]; ++j)
      if (!side(qp.C[ku].row(j).dot(answer_.x[ku]) + qp.D[ku].row(j).dot(answer_.u[ku]), qp.lg[ku][j], qp.ug[ku][j]))
        return Verdict::Fails;
  }
  if (!exchanges_.empty()) return Verdict::Exchange;
  result = RiccatiIpmResult{};
  result.status = SolveStatus::Solved;
  result.message = "solved (the guess's active set, one Riccati recursion)";
  result.iterations = 1;
  result.res_stationarity = stat;
  result.res_inequality = viol;
  result.max_multiplier = max_multiplier;
  result.objective = f;
  result.active_set = true;
  return Verdict::Holds;
}

bool StageActiveSet::solve(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result) {
  if (!is_setup_ || !(qp.dims == dims_) || !solution.matches(dims_)) return false;
  ++tried_;
  if (!guess_active_set(qp, solution)) return false;
  // Rounds of block principal pivoting on the input sides (CondensedIpm's warm start, there on the
  // dense QP): every side in the wrong state changes state while their number falls, else only
  // the last one (Murty's rule).
  const int rounds = options_.active_set_warm_rounds;
  std::size_t fewest_wrong = static_cast<std::size_t>(-1);
  int stalled_rounds = 0;
  bool holds = false;
  for (int round = 0; round < rounds && !holds; ++round) {
    exchanges_.clear();
    Verdict verdict = Verdict::Fails;
    dispatch(kind_, [&]<int NX, int NU>() {
      verdict = recursion<NX, NU>(qp) ? answer_holds<NX, NU>(qp, result) : Verdict::Fails;
      return true;
    });
    if (verdict == Verdict::Fails) return false;
    holds = verdict == Verdict::Holds;
    if (holds) break;
    if (exchanges_.size() < fewest_wrong) {
      fewest_wrong = exchanges_.size();
      stalled_rounds = 0;
    } else {
      ++stalled_rounds;
    }
    auto apply = [&](const Exchange& e) { fixed_[static_cast<std::size_t>(e.k)][static_cast<std::size_t>(e.j)] = e.to; };
    if (stalled_rounds >= 2)
      apply(exchanges_.back());
    else
      for (const Exchange& e : exchanges_) apply(e);
  }
  if (!holds) return false;
  for (Index k = 0; k <= dims_.N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    solution.x[ku] = answer_.x[ku];
    solution.u[ku] = answer_.u[ku];
    if (k < dims_.N) solution.pi[ku] = answer_.pi[ku];
    solution.lam_lbx[ku].setZero();
    solution.lam_ubx[ku].setZero();
    solution.lam_lg[ku].setZero();
    solution.lam_ug[ku].setZero();
    solution.lam_lbu[ku].setZero();
    solution.lam_ubu[ku].setZero();
    const auto& fixed = fixed_[ku];
    for (Index j = 0; j < dims_.nbu[k]; ++j) {
      const signed char side = fixed[static_cast<std::size_t>(j)];
      if (side != 0) (side < 0 ? solution.lam_lbu : solution.lam_ubu)[ku][j] = fixed_lam_[ku][j];
    }
  }
  ++answered_;
  return true;
}

}  // namespace nmpc
