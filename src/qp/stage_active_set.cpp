#include "nmpc/qp/stage_active_set.hpp"

#include "qp/detail/avx2_kernels.hpp"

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
// From this next-stage state size on the general recursion's products take the AVX2 kernels.
constexpr Index kWideStates = 8;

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

// The recursion's matrix and vector types at sizes NX, NU (-1: run-time sizes), and a stage's sizes.
template <int NX, int NU>
struct StageTypes {
  static constexpr int X = eigen_size(NX), U = eigen_size(NU);
  using MXX = Eigen::Matrix<double, X, X>;
  using MXU = Eigen::Matrix<double, X, U>;
  using MUX = Eigen::Matrix<double, U, X>;
  using MUU = Eigen::Matrix<double, U, U>;
  using VX = Eigen::Matrix<double, X, 1>;
  using VU = Eigen::Matrix<double, U, 1>;
  static Index nx(const OcpQpDims& d, Index k) { return NX >= 0 ? Index{NX} : d.nx[k]; }
  static Index nu(const OcpQpDims& d, Index k) { return NU >= 0 ? Index{NU} : d.nu[k]; }
};

// Whether a stage has a fixed input.
bool any_fixed(const std::vector<signed char>& fixed) {
  return std::any_of(fixed.begin(), fixed.end(), [](signed char f) { return f != 0; });
}

// dst (+)= l r: at compile-time sizes the coefficient loops inline (Eigen's product there is an
// out-of-line call), else Eigen's product.
template <bool Fixed, class Dst, class Lhs, class Rhs>
inline void add_product(Dst& dst, const Lhs& l, const Rhs& r) {
  if constexpr (Fixed)
    dst.noalias() += l.lazyProduct(r);
  else
    dst.noalias() += l * r;
}
template <bool Fixed, class Dst, class Lhs, class Rhs>
inline void set_product(Dst& dst, const Lhs& l, const Rhs& r) {
  if constexpr (Fixed)
    dst.noalias() = l.lazyProduct(r);
  else
    dst.noalias() = l * r;
}

// out = -(L L')^{-1} rhs for the n x n lower-triangular factor L (column-major); n = NU when
// that is a compile-time size.
template <int NU>
inline void solve_factored(const double* L, Index nu, const double* rhs, double* out) {
  const Index n = NU > 0 ? Index{NU} : nu;
  for (Index i = 0; i < n; ++i) {
    double v = rhs[i];
    for (Index l = 0; l < i; ++l) v -= L[i + l * n] * out[l];
    out[i] = v / L[i + i * n];
  }
  for (Index i = n - 1; i >= 0; --i) {
    double v = out[i];
    for (Index l = i + 1; l < n; ++l) v -= L[l + i * n] * out[l];
    out[i] = v / L[i + i * n];
  }
  for (Index i = 0; i < n; ++i) out[i] = -out[i];
}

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
  oL_.assign(n, 0);
  oS_.assign(n, 0);
  Index offset = 0;
  mx_ = mu_ = 0;
  for (Index k = 0; k <= dims.N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = dims.nx[ku], nu = dims.nu[ku];
    fixed_[ku].assign(static_cast<std::size_t>(dims.nbu[ku]), 0);
    fixed_lam_[ku] = Vector::Zero(dims.nbu[ku]);
    for (auto [o, size] : {std::pair{&oP_, nx * nx}, {&op_, nx}, {&oK_, nu * nx}, {&ok_, nu}, {&oL_, nu * nu},
                           {&oS_, nu * nx}}) {
      (*o)[ku] = offset;
      offset += size;
    }
    mx_ = std::max(mx_, nx);
    mu_ = std::max(mu_, nu);
  }
  o_scratch_ = offset;
  // One stage's scratch, the largest of: factor's Rm, Sm, Bm, PA, PB (and the AVX2 path's B', A',
  // Sk'); substitute's rm, qm, bm, pb, ru; answer_holds' two state and two input vectors.
  const Index factor_scratch = mu_ * mu_ + 2 * mu_ * mx_ + mx_ * mx_ + mx_ * mu_ + (mu_ * mx_ + mx_ * mx_ + mx_ * mu_);
  offset += std::max({factor_scratch, 2 * mu_ + 3 * mx_, 2 * mx_ + 2 * mu_});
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
bool StageActiveSet::factor(const OcpQp& qp) {
  using T = StageTypes<NX, NU>;
  using MXX = typename T::MXX;
  using MXU = typename T::MXU;
  using MUX = typename T::MUX;
  using MUU = typename T::MUU;
  const Index N = dims_.N;
  double* mem = mem_.data();
  auto nx_of = [&](Index k) { return T::nx(dims_, k); };
  auto nu_of = [&](Index k) { return T::nu(dims_, k); };
  Eigen::Map<MXX>(mem + oP_[N], nx_of(N), nx_of(N)) = qp.Q[N];
  double* w = mem + o_scratch_;
  double *sRm = w, *sSm = sRm + mu_ * mu_, *sBm = sSm + mu_ * mx_, *sPA = sBm + mx_ * mu_, *sPB = sPA + mx_ * mx_;
  for (Index k = N - 1; k >= 0; --k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k), nx1 = nx_of(k + 1);
    Eigen::Map<const MXX> A(qp.A[ku].data(), nx1, nx);
    const auto& fixed = fixed_[ku];
    const bool modified = any_fixed(fixed);
    // A stage without fixed inputs reads its matrices where they are; one with them, a copy with
    // each fixed input alone in its row and column of R (u_i - v = 0) and out of S and B.
    const double* Rd = modified ? sRm : qp.R[ku].data();
    const double* Sd = modified ? sSm : qp.S[ku].data();
    const double* Bd = modified ? sBm : qp.B[ku].data();
    if (modified) {
      Eigen::Map<MUU> Rm(sRm, nu, nu);
      Eigen::Map<MUX> Sm(sSm, nu, nx);
      Eigen::Map<MXU> Bm(sBm, nx1, nu);
      Rm = qp.R[ku];
      Sm = qp.S[ku];
      Bm = qp.B[ku];
      for (Index j = 0; j < dims_.nbu[k]; ++j) {
        if (fixed[static_cast<std::size_t>(j)] == 0) continue;
        const Index i = qp.idxbu[ku][static_cast<std::size_t>(j)];
        Rm.row(i).setZero();
        Rm.col(i).setZero();
        Rm(i, i) = 1.0;
        Sm.row(i).setZero();
        Bm.col(i).setZero();
      }
    }
    Eigen::Map<const MUU> Rm(Rd, nu, nu);
    Eigen::Map<const MUX> Sm(Sd, nu, nx);
    Eigen::Map<const MXU> Bm(Bd, nx1, nu);
    Eigen::Map<const MXX> P1(mem + oP_[k + 1], nx1, nx1);
    Eigen::Map<MXX> PA(sPA, nx1, nx);
    Eigen::Map<MXU> PB(sPB, nx1, nu);
    Eigen::Map<MUU> L(mem + oL_[ku], nu, nu);
    Eigen::Map<MUX> Sk(mem + oS_[ku], nu, nx);
    // Past the small sizes the products go to the AVX2 kernels (RiccatiIpm's, there from nx 8 on;
    // the chain of masses' factor, nx 21: 1.65 -> 0.75 M instructions), whose left operands are
    // column-major: B', A' and Sk' are transposed into the scratch for them.
    const bool wide = NX < 0 && nx1 >= kWideStates && detail::avx2::available();
    L = Rm;
    Sk = Sm;
    if (wide) {
      double* Bt = sPB + mx_ * mu_;
      for (Index j = 0; j < nu; ++j)
        for (Index i = 0; i < nx1; ++i) Bt[j + i * nu] = Bm(i, j);
      detail::avx2::gemm_set(nx1, nx, nx1, P1.data(), nx1, A.data(), 1, nx1, PA.data(), nx1);
      detail::avx2::gemm_set(nx1, nu, nx1, P1.data(), nx1, Bm.data(), 1, nx1, PB.data(), nx1);
      detail::avx2::gemm(nu, nu, nx1, 1.0, Bt, nu, PB.data(), 1, nx1, L.data(), nu, false);
      detail::avx2::gemm(nu, nx, nx1, 1.0, Bt, nu, PA.data(), 1, nx1, Sk.data(), nu, false);
    } else {
      set_product<NX >= 0>(PA, P1, A);
      set_product<NX >= 0>(PB, P1, Bm);
      add_product<NX >= 0>(L, Bm.transpose(), PB);
      add_product<NX >= 0>(Sk, Bm.transpose(), PA);
    }
    // Ru = L L' in place (lower triangle); a pivot that is not positive (to 1e-14 of the largest
    // diagonal entry): not convex on this active set, the caller's solver decides.
    double dmax = 0.0;
    for (Index j = 0; j < nu; ++j) dmax = std::max(dmax, std::abs(L(j, j)));
    for (Index j = 0; j < nu; ++j) {
      double d = L(j, j);
      for (Index l = 0; l < j; ++l) d -= L(j, l) * L(j, l);
      if (!(d > 1e-14 * dmax)) return false;
      const double ljj = std::sqrt(d);
      L(j, j) = ljj;
      for (Index i = j + 1; i < nu; ++i) {
        double v = L(i, j);
        for (Index l = 0; l < j; ++l) v -= L(i, l) * L(j, l);
        L(i, j) = v / ljj;
      }
    }
    Eigen::Map<MUX> K(mem + oK_[ku], nu, nx);
    for (Index c = 0; c < nx; ++c) solve_factored<NU>(L.data(), nu, Sk.data() + c * nu, K.data() + c * nu);
    Eigen::Map<MXX> P(mem + oP_[ku], nx, nx);
    P = Eigen::Map<const MXX>(qp.Q[ku].data(), nx, nx);
    if (wide) {
      // P's lower triangle += A' PA + Sk' K, then mirrored.
      double* At = sPB + mx_ * mu_ + mu_ * mx_;
      double* Skt = At + mx_ * mx_;
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < nx1; ++i) At[j + i * nx] = A(i, j);
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < nu; ++i) Skt[j + i * nx] = Sk(i, j);
      detail::avx2::gemm(nx, nx, nx1, 1.0, At, nx, PA.data(), 1, nx1, P.data(), nx, true);
      detail::avx2::gemm(nx, nx, nu, 1.0, Skt, nx, K.data(), 1, nu, P.data(), nx, true);
      for (Index j = 0; j < nx; ++j)
        for (Index i = j + 1; i < nx; ++i) P(j, i) = P(i, j);
    } else {
      add_product<NX >= 0>(P, A.transpose(), PA);
      add_product<NX >= 0>(P, Sk.transpose(), K);
      for (Index j = 0; j < nx; ++j)  // symmetric again (the two products round apart)
        for (Index i = j + 1; i < nx; ++i) P(i, j) = P(j, i) = 0.5 * (P(i, j) + P(j, i));
    }
  }
  return true;
}

template <int NX, int NU>
void StageActiveSet::substitute(const OcpQp& qp) {
  using T = StageTypes<NX, NU>;
  using MXX = typename T::MXX;
  using MXU = typename T::MXU;
  using MUX = typename T::MUX;
  using VX = typename T::VX;
  using VU = typename T::VU;
  const Index N = dims_.N;
  double* mem = mem_.data();
  auto nx_of = [&](Index k) { return T::nx(dims_, k); };
  auto nu_of = [&](Index k) { return T::nu(dims_, k); };
  Eigen::Map<VX>(mem + op_[N], nx_of(N)) = qp.q[N];
  double* w = mem + o_scratch_;
  double *srm = w, *sqm = srm + mu_, *sbm = sqm + mx_, *spb = sbm + mx_, *sru = spb + mx_;
  for (Index k = N - 1; k >= 0; --k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k), nx1 = nx_of(k + 1);
    const auto& fixed = fixed_[ku];
    const bool modified = any_fixed(fixed);
    // The fixed values move into the other inputs' and the states' linear terms and into the
    // dynamics' constant (from the original columns).
    const double* rd = modified ? srm : qp.r[ku].data();
    const double* qd = modified ? sqm : qp.q[ku].data();
    const double* bd = modified ? sbm : qp.b[ku].data();
    if (modified) {
      Eigen::Map<VU> rm(srm, nu);
      Eigen::Map<VX> qm(sqm, nx);
      Eigen::Map<VX> bm(sbm, nx1);
      rm = qp.r[ku];
      qm = qp.q[ku];
      bm = qp.b[ku];
      for (Index j = 0; j < dims_.nbu[k]; ++j) {
        const signed char side = fixed[static_cast<std::size_t>(j)];
        if (side == 0) continue;
        const Index i = qp.idxbu[ku][static_cast<std::size_t>(j)];
        const double v = side < 0 ? qp.lbu[ku][j] : qp.ubu[ku][j];
        rm += qp.R[ku].col(i) * v;
        qm += qp.S[ku].row(i).transpose() * v;
        bm += qp.B[ku].col(i) * v;
      }
    }
    Eigen::Map<const VU> rm(rd, nu);
    Eigen::Map<const VX> qm(qd, nx);
    Eigen::Map<const VX> bm(bd, nx1);
    Eigen::Map<const MXX> A(qp.A[ku].data(), nx1, nx);
    Eigen::Map<const MXU> B(qp.B[ku].data(), nx1, nu);
    Eigen::Map<const MXX> P1(mem + oP_[k + 1], nx1, nx1);
    Eigen::Map<const VX> p1(mem + op_[k + 1], nx1);
    Eigen::Map<VX> pb(spb, nx1);
    Eigen::Map<VU> ru(sru, nu);
    pb = p1;
    pb.noalias() += P1 * bm;
    ru = rm;
    ru.noalias() += B.transpose() * pb;
    for (Index j = 0; j < dims_.nbu[k]; ++j) {  // a fixed input's row: u_i - v = 0
      const signed char side = fixed[static_cast<std::size_t>(j)];
      if (side != 0) ru[qp.idxbu[ku][static_cast<std::size_t>(j)]] = -(side < 0 ? qp.lbu[ku][j] : qp.ubu[ku][j]);
    }
    Eigen::Map<VU> kff(mem + ok_[ku], nu);
    solve_factored<NU>(mem + oL_[ku], nu, ru.data(), kff.data());
    Eigen::Map<VX> p(mem + op_[ku], nx);
    p = qm;
    p.noalias() += A.transpose() * pb;
    p.noalias() += Eigen::Map<const MUX>(mem + oS_[ku], nu, nx).transpose() * kff;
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
}

template <int NX, int NU>
StageActiveSet::Verdict StageActiveSet::answer_holds(const OcpQp& qp, double scale, RiccatiIpmResult& result) {
  using T = StageTypes<NX, NU>;
  using MXX = typename T::MXX;
  using MXU = typename T::MXU;
  using MUX = typename T::MUX;
  using MUU = typename T::MUU;
  using VX = typename T::VX;
  using VU = typename T::VU;
  const Index N = dims_.N;
  auto nx_of = [&](Index k) { return T::nx(dims_, k); };
  auto nu_of = [&](Index k) { return k == N ? Index{0} : T::nu(dims_, k); };
  const double stat_tol = options_.tol_stationarity * scale;
  const double neg_tol = 0.5 * stat_tol;
  const double viol_tol = 0.5 * options_.tol_inequality;
  double stat = 0.0, viol = 0.0, max_multiplier = 0.0, f = 0.0;
  auto side = [&](double v, double lb, double ub) {
    if (!within(v, lb, ub, viol_tol)) return false;
    viol = std::max({viol, lb - v, v - ub});
    return true;
  };
  const Index mx = mx_, mu = mu_;
  double* w = mem_.data() + o_scratch_;
  // A violated state bound or general row is not an input to fix: the caller's solver.
  auto state_sides_hold = [&](Index k) {
    const auto ku = static_cast<std::size_t>(k);
    if (k > 0)
      for (Index j = 0; j < dims_.nbx[k]; ++j)
        if (!side(answer_.x[ku][qp.idxbx[ku][static_cast<std::size_t>(j)]], qp.lbx[ku][j], qp.ubx[ku][j])) return false;
    for (Index j = 0; j < dims_.ng[k]; ++j)
      if (!side(qp.C[ku].row(j).dot(answer_.x[ku]) + qp.D[ku].row(j).dot(answer_.u[ku]), qp.lg[ku][j], qp.ug[ku][j]))
        return false;
    return true;
  };
  for (Index k = 0; k < N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k), nx1 = nx_of(k + 1);
    Eigen::Map<const VX> x(answer_.x[ku].data(), nx);
    Eigen::Map<const VU> u(answer_.u[ku].data(), nu);
    Eigen::Map<const VX> pi(answer_.pi[ku].data(), nx1);
    Eigen::Map<VX> gx(w, nx);            // Q x + S'u + q + A' pi_k - pi_{k-1}
    Eigen::Map<VX> qx(w + mx, nx);       // Q x
    Eigen::Map<VU> gu(w + 2 * mx, nu);   // R u + S x + r + B' pi_k
    Eigen::Map<VU> sx(w + 2 * mx + mu, nu);
    Eigen::Map<const MXX> Q(qp.Q[ku].data(), nx, nx);
    Eigen::Map<const VX> q(qp.q[ku].data(), nx);
    Eigen::Map<const MUU> R(qp.R[ku].data(), nu, nu);
    Eigen::Map<const MUX> S(qp.S[ku].data(), nu, nx);
    Eigen::Map<const VU> r(qp.r[ku].data(), nu);
    qx.noalias() = Q * x;
    gx = qx + q;
    sx.noalias() = S * x;
    gu.noalias() = R * u;
    f += x.dot(0.5 * qx + q) + u.dot(0.5 * gu + sx + r);
    gu += sx + r;
    gx.noalias() += S.transpose() * u;
    gx.noalias() += Eigen::Map<const MXX>(qp.A[ku].data(), nx1, nx).transpose() * pi;
    gu.noalias() += Eigen::Map<const MXU>(qp.B[ku].data(), nx1, nu).transpose() * pi;
    if (k > 0) {  // x_0 is data: its row is no condition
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
        if (!side(u[i], qp.lbu[ku][j], qp.ubu[ku][j]))
          exchanges_.push_back({k, j, static_cast<signed char>(u[i] < qp.lbu[ku][j] ? -1 : 1)});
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
    if (!state_sides_hold(k)) return Verdict::Fails;
  }
  {  // The last stage: no inputs (setup), no dynamics; Q x + q - pi_{N-1}.
    const auto kN = static_cast<std::size_t>(N);
    const Index nx = nx_of(N);
    Eigen::Map<const VX> x(answer_.x[kN].data(), nx);
    Eigen::Map<VX> qx(w + mx, nx);
    Eigen::Map<const VX> q(qp.q[kN].data(), nx);
    qx.noalias() = Eigen::Map<const MXX>(qp.Q[kN].data(), nx, nx) * x;
    f += x.dot(0.5 * qx + q);
    const double g = (qx + q - Eigen::Map<const VX>(answer_.pi[kN - 1].data(), nx)).cwiseAbs().maxCoeff();
    if (!(g <= stat_tol)) return Verdict::Fails;
    stat = std::max(stat, g);
    if (!state_sides_hold(N)) return Verdict::Fails;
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
  prepared_ = false;
  if (!is_setup_ || !(qp.dims == dims_) || !solution.matches(dims_)) return false;
  ++tried_;
  if (!guess_active_set(qp, solution)) return false;
  return rounds(qp, solution, result, /*factored=*/false);
}

bool StageActiveSet::prepare(const OcpQp& qp, const OcpQpSolution& guess) {
  prepared_ = false;
  if (!is_setup_ || !(qp.dims == dims_) || !guess.matches(dims_) || options_.active_set_warm_rounds < 1) return false;
  if (!guess_active_set(qp, guess)) return false;
  prepared_ = dispatch(kind_, [&]<int NX, int NU>() { return factor<NX, NU>(qp); });
  return prepared_;
}

bool StageActiveSet::solve_prepared(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result) {
  if (!prepared_) return false;
  prepared_ = false;
  if (!(qp.dims == dims_) || !solution.matches(dims_)) return false;
  ++tried_;
  return rounds(qp, solution, result, /*factored=*/true);
}

bool StageActiveSet::rounds(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result, bool factored) {
  // Rounds of block principal pivoting on the input sides (CondensedIpm's warm start, there on the
  // dense QP): every side in the wrong state changes state while their number falls, else only
  // the last one (Murty's rule).
  const int rounds = options_.active_set_warm_rounds;
  const double scale = cost_scale(qp);  // the stationarity tolerance's, as the interior point's
  std::size_t fewest_wrong = static_cast<std::size_t>(-1);
  int stalled_rounds = 0;
  bool holds = false;
  for (int round = 0; round < rounds && !holds; ++round) {
    exchanges_.clear();
    Verdict verdict = Verdict::Fails;
    dispatch(kind_, [&]<int NX, int NU>() {
      if (!(round == 0 && factored) && !factor<NX, NU>(qp)) return false;
      substitute<NX, NU>(qp);
      verdict = answer_holds<NX, NU>(qp, scale, result);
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
    auto apply = [&](const Exchange& e) {
      fixed_[static_cast<std::size_t>(e.k)][static_cast<std::size_t>(e.j)] = e.to;
    };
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
