#include "nmpc/qp/condensed_ipm.hpp"

#include "qp/detail/dense_cholesky.hpp"
#include "qp/detail/ipm_steps.hpp"
#include "qp/detail/small_dense.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <type_traits>
#include <utility>

// Notation of docs/formulation.md and riccati_ipm.cpp. The dense QP's inequality rows are
// [box rows on U (nb); general rows of G (nr)] = ni rows with values g(U), each with a lower side
// (index i) and an upper side (ni + i):
//   lower:  g_i(U) - lb_i - t_i = 0,       upper:  ub_i - g_i(U) - t_{ni+i} = 0,      t, lam >= 0.
// An infinite side has mask 0: lam 0, t 1, residuals 0. The general rows are ordered by stage
// ([state boxes of stage k; general rows of stage k], k = 0..N), so that row r depends on the
// inputs before prefix_[r] only (and, per solve, from start_[r] on: its leading zeros); rows of
// equal prefix form a group, whose products run as one pass. G is kept as G' (each row
// contiguous). Every inner loop is an axpy over contiguous memory (independent iterations), or
// runs several independent sums (two to four columns or rows at once): at these sizes a single
// accumulator would wait on the adder at each step.

namespace nmpc {

namespace {

namespace sd = detail::small;
using detail::dense::axpy;
using detail::dense::cholesky;
using detail::dense::solve_lower;
using detail::dense::solve_lower_t;
using detail::dense::symv;

inline double nanmax(double a, double b) { return (b > a || b != b) ? b : a; }

// Stage sizes for the condensing recursions: NX, NU >= 0 fix every stage's nx and the inner
// stages' nu (the terminal stage has none), so that the loops over them have constant trip
// counts and unroll; -1 reads them from the dims. As RiccatiIpm's size-specialized kernels: at
// the paper's sizes the run-time loops cost several times their arithmetic.
template <int NX, int NU>
struct CondenseSizes {
  static constexpr int nx = NX, nu = NU;
};
constexpr int kCondenseMinNx = 2, kCondenseMaxNx = 6, kCondenseMaxNu = 3;

// Stage k's sizes: compile-time constants where Sizes fixes them, else the dims'.
template <class Sizes>
struct StageSizes {
  const OcpQpDims& dims;
  Index nx(Index k) const {
    if constexpr (Sizes::nx >= 0) {
      (void)k;
      return Sizes::nx;
    } else {
      return dims.nx[k];
    }
  }
  Index nu(Index k) const {
    if constexpr (Sizes::nu >= 0) {
      return k < dims.N ? Sizes::nu : 0;
    } else {
      return dims.nu[k];
    }
  }
};

// The kind of uniform dims (every nx equal, nu equal on stages 0..N-1, none at N) in the
// specialized range: 1 + (nx - 2) * 3 + (nu - 1); 0 for any other dims (the run-time sizes).
int condense_kind(const OcpQpDims& d) {
  const Index nx = d.nx[0], nu = d.N > 0 ? d.nu[0] : 0;
  if (nx < kCondenseMinNx || nx > kCondenseMaxNx || nu < 1 || nu > kCondenseMaxNu || d.nu[d.N] != 0) return 0;
  for (Index k = 0; k <= d.N; ++k)
    if (d.nx[k] != nx || (k < d.N && d.nu[k] != nu)) return 0;
  return 1 + static_cast<int>((nx - kCondenseMinNx) * kCondenseMaxNu + (nu - 1));
}

// Calls f(CondenseSizes<NX, NU>{}) for the kind (CondenseSizes<-1, -1> for kind 0).
template <int Kind = 1, class F>
void dispatch_condense(int kind, F&& f) {
  if constexpr (Kind > (kCondenseMaxNx - kCondenseMinNx + 1) * kCondenseMaxNu) {
    f(CondenseSizes<-1, -1>{});
  } else {
    if (kind == Kind) {
      f(CondenseSizes<kCondenseMinNx + (Kind - 1) / kCondenseMaxNu, 1 + (Kind - 1) % kCondenseMaxNu>{});
      return;
    }
    dispatch_condense<Kind + 1>(kind, std::forward<F>(f));
  }
}

// C = A B (A m x k, B k x n): gemm_nn_set where Sizes fixes m and k (rows and depth are each
// nx or nu, compile-time in the specialized kinds), else a zeroed C and gemm_nn.
template <int M, int K>
void gemm_set(Index m, Index n, Index k, const double* A, Index lda, const double* B, Index ldb, double* C,
              Index ldc) {
  if constexpr (M >= 4 && K >= 4) {  // the condensing recursions' A Gamma, W A, W B at nx 4..6
    (void)m;
    (void)k;
    if (detail::avx2::available()) {
      detail::avx2::gemm_small_set<M, K>(n, A, lda, B, ldb, C, ldc);
    } else {
      sd::gemm_nn_set<M, K>(n, A, lda, B, ldb, C, ldc);
    }
  } else if constexpr (M > 0 && K > 0) {
    (void)m;
    (void)k;
    sd::gemm_nn_set<M, K>(n, A, lda, B, ldb, C, ldc);
  } else if (m >= 4 && k >= 8 && detail::avx2::available()) {  // past the small sizes (K Gamma_k: m = nu)
    detail::avx2::gemm_set(m, n, k, A, lda, B, 1, ldb, C, ldc);
  } else {
    for (Index j = 0; j < n; ++j) std::fill(C + j * ldc, C + j * ldc + m, 0.0);
    sd::gemm_nn(m, n, k, A, lda, B, ldb, C, ldc);
  }
}

inline double dot(Index n, const double* x, const double* y) {
  if (n <= 8) {  // stage sizes: one chain, unrolled where n is a compile-time constant
    double s = 0.0;
    NMPC_UNROLL
    for (Index i = 0; i < n; ++i) s += x[i] * y[i];
    return s;
  }
  return detail::dense::dot(n, x, y);  // four chains
}

// F (lower, leading dimension n) += sum_q w_q a_q a_q' over rows and columns s .. p-1 (the rows'
// nonzeros), for R rows a_q at once (one pass over the triangle instead of R).
template <int R>
void rank_update(Index s, Index p, const double* const* a, const double* w, double* F, Index n) {
  for (Index j = s; j < p; ++j) {
    double c[R];
    for (int q = 0; q < R; ++q) c[q] = w[q] * a[q][j];
    double* f = F + j * n;
    for (Index i = j; i < p; ++i) {
      double sum = 0.0;
      for (int q = 0; q < R; ++q) sum += c[q] * a[q][i];
      f[i] += sum;
    }
  }
}

// out[s:p] += sum_q y_q a_q[s:p] for R rows a_q at once.
template <int R>
void add_rows(Index s, Index p, const double* const* a, const double* y, double* out) {
  for (Index i = s; i < p; ++i) {
    double sum = 0.0;
    for (int q = 0; q < R; ++q) sum += y[q] * a[q][i];
    out[i] += sum;
  }
}

// out[q] = a_q[s:p] . u[s:p] for R rows a_q at once.
template <int R>
void rows_dot(Index s, Index p, const double* const* a, const double* u, double* out) {
  double acc[R] = {};
  for (Index j = s; j < p; ++j) {
    const double x = u[j];
    for (int q = 0; q < R; ++q) acc[q] += a[q][j] * x;
  }
  for (int q = 0; q < R; ++q) out[q] = acc[q];
}

// Calls f(chunk size, rows, first index) over [r0, r1) in chunks of 4, 2 and 1 rows.
template <class F>
inline void in_chunks(Index r0, Index r1, F&& f) {
  Index r = r0;
  for (; r + 4 <= r1; r += 4) f(std::integral_constant<int, 4>{}, r);
  for (; r + 2 <= r1; r += 2) f(std::integral_constant<int, 2>{}, r);
  for (; r < r1; ++r) f(std::integral_constant<int, 1>{}, r);
}

}  // namespace

CondensedIpm::CondensedIpm(const RiccatiIpmOptions& options) : options_(options) {
  const std::string msg = options_.validate();
  if (!msg.empty()) throw SetupError(msg);
}

void CondensedIpm::setup(const OcpQpDims& dims) {
  dims.validate();
  if (!dims.x0_fixed) {
    throw SetupError(
        "CondensedIpm: x0 free is not supported (condensing eliminates the states from a fixed "
        "x_0); use RiccatiIpm");
  }
  dims_ = dims;
  const Index N = dims.N;
  const auto n1 = static_cast<std::size_t>(N + 2);
  ou_.assign(n1, 0);
  ox_.assign(n1, 0);
  og_.assign(n1, 0);
  ob_.assign(n1, 0);
  orow_.assign(n1, 0);
  nx_max_ = nu_max_ = ng_max_ = 0;
  for (Index k = 0; k <= N; ++k) {
    // Stage 0's state boxes are constants with x_0 fixed (ocp_qp.hpp): they are not rows.
    const Index rows = (k > 0 ? dims.nbx[k] : 0) + dims.ng[k];
    ou_[k + 1] = ou_[k] + dims.nu[k];
    ox_[k + 1] = ox_[k] + dims.nx[k];
    og_[k + 1] = og_[k] + dims.nx[k] * ou_[k];
    ob_[k + 1] = ob_[k] + dims.nbu[k];
    orow_[k + 1] = orow_[k] + rows;
    nx_max_ = std::max(nx_max_, dims.nx[k]);
    nu_max_ = std::max(nu_max_, dims.nu[k]);
    ng_max_ = std::max(ng_max_, dims.ng[k]);
  }
  n_ = ou_[N + 1];
  size_kind_ = condense_kind(dims);
  nb_ = ob_[N + 1];
  nr_ = orow_[N + 1];
  ni_ = nb_ + nr_;
  idx_u_.assign(static_cast<std::size_t>(nb_), 0);
  condensed_ = false;
  prefix_.assign(static_cast<std::size_t>(nr_), 0);
  for (Index k = 0; k <= N; ++k) {
    const Index nbx = k > 0 ? dims.nbx[k] : 0;
    for (Index i = 0; i < nbx; ++i) prefix_[orow_[k] + i] = ou_[k];  // x_k: inputs before u_k
    for (Index i = 0; i < dims.ng[k]; ++i) prefix_[orow_[k] + nbx + i] = ou_[k + 1];  // and u_k
  }
  // Rows of equal prefix (stage k's state boxes and stage k-1's general rows) form one group:
  // their rank-one updates and transposed products run as one pass.
  group_.clear();
  for (Index r = 0; r < nr_; ++r)
    if (r == 0 || prefix_[r] != prefix_[r - 1]) group_.push_back(r);
  group_.push_back(nr_);
  start_.assign(static_cast<std::size_t>(nr_), 0);
  const Index nx2 = nx_max_ * nx_max_;
  gamma_.setZero(std::max<Index>(1, og_[N + 1]));
  free_.setZero(std::max<Index>(1, ox_[N + 1]));
  hess_.setZero(std::max<Index>(1, n_ * n_));
  factor_.setZero(std::max<Index>(1, n_ * n_));
  grad_.setZero(std::max<Index>(1, n_));
  g_rows_t_.setZero(std::max<Index>(1, nr_ * n_));
  for (Vector* v : {&w_next_, &w_now_, &wa_}) v->setZero(std::max<Index>(1, nx2));
  for (Vector* v : {&wb_, &kmat_, &b_t_}) v->setZero(std::max<Index>(1, nx_max_ * nu_max_));
  a_t_.setZero(std::max<Index>(1, nx2));
  c_gamma_.setZero(std::max<Index>(1, ng_max_ * n_));
  for (Vector* v : {&adj_, &adj_next_}) v->setZero(std::max<Index>(1, nx_max_));
  for (Vector* v : {&u_, &du_, &sdu_, &res_u_, &rho_, &rhs_, &hu_, &dinv_}) v->setZero(std::max<Index>(1, n_));
  for (Vector* v : {&lam_, &t_, &tinv_, &dlam_, &dt_, &sdlam_, &sdt_, &mask_, &d_, &res_t_, &res_c_}) {
    v->setZero(std::max<Index>(1, 2 * ni_));
  }
  for (Vector* v : {&gz_, &dgz_, &w_, &v_}) v->setZero(std::max<Index>(1, ni_));
  for (Vector* v : {&as_j0_, &as_j_, &as_r_}) v->setZero(std::max<Index>(1, n_ * n_));
  for (Vector* v : {&as_dv_, &as_z_, &as_rdual_, &as_normal_, &as_mult_}) v->setZero(std::max<Index>(1, n_));
  as_row_scale_.setZero(std::max<Index>(1, nr_));
  as_active_.assign(static_cast<std::size_t>(std::max<Index>(1, n_)), 0);
  as_free_.assign(static_cast<std::size_t>(std::max<Index>(1, n_)), 0);
  as_in_.assign(static_cast<std::size_t>(std::max<Index>(1, 2 * ni_)), 0);
  as_factor_ = ActiveSetFactor::Stale;
  as_wait_ = 0;
  is_setup_ = true;
}

bool CondensedIpm::same_dims(const OcpQpDims& d) const {
  return is_setup_ && d == dims_;
}

// The dual active set's factors (condensed_active_set.cpp): J = L^{-T} for H = L L' (upper
// triangular, column-major), and 1 / the norm of each general row. False when H is not positive
// definite to working precision (a pivot^2 below 1e-14 x the largest diagonal entry of H): the
// dual method needs H^{-1}; the interior point then solves the QP. L^{-1} by forward
// substitution a column at a time (axpys down contiguous columns of L), J its transpose.
bool CondensedIpm::factor_active_set() {
  const Index n = n_;
  double* L = factor_.data();
  double* dinv = dinv_.data();
  const double* H = hess_.data();
  double hmax = 0.0;
  for (Index j = 0; j < n; ++j) {
    std::copy(H + j * n + j, H + j * n + n, L + j * n + j);
    hmax = std::max(hmax, std::abs(H[j * (n + 1)]));
  }
  as_factor_ = ActiveSetFactor::NotConvex;
  if (!cholesky(n, L, dinv)) return false;
  for (Index j = 0; j < n; ++j) {
    const double p = L[j * (n + 1)];
    if (!(p * p > 1e-14 * hmax)) return false;
  }
  // Row i of X = L^{-1} is column i of J, contiguous: from L X = I,
  //   X(i, c) = -dinv_i sum_{m < i} L(i, m) X(m, c)  (c < i),   X(i, i) = dinv_i,
  // where X(m, c) = 0 for c > m. Four rows m at a time: each pass over J's column i reads four
  // finished columns and stores once (the column-by-column forward substitution stored after
  // every multiply-add, in loops of ~n/3 entries).
  double* J = as_j0_.data();
  if (n >= 16 && detail::avx2::available()) {  // the CSTR's 30, the cart-pole's 40; not VdP's 10
    detail::avx2::inverse_lower_rows(n, L, dinv, J);
  } else {
    std::fill(J, J + n * n, 0.0);
    for (Index i = 0; i < n; ++i) {
      double* y = J + i * n;
      Index m = 0;
      for (; m + 4 <= i; m += 4) {
        const double l0 = L[i + m * n], l1 = L[i + (m + 1) * n], l2 = L[i + (m + 2) * n], l3 = L[i + (m + 3) * n];
        const double* j0 = J + m * n;
        const double* j1 = j0 + n;
        const double* j2 = j1 + n;
        const double* j3 = j2 + n;
        for (Index c = 0; c <= m + 3; ++c) y[c] += (l0 * j0[c] + l1 * j1[c]) + (l2 * j2[c] + l3 * j3[c]);
      }
      for (; m < i; ++m) axpy(m + 1, L[i + m * n], J + m * n, y);
      const double d = dinv[i];
      for (Index c = 0; c < i; ++c) y[c] *= -d;
      y[i] = d;
    }
  }
  const double* GT = g_rows_t_.data();
  for (Index r = 0; r < nr_; ++r) {
    double s = 0.0;
    const double* a = GT + r * n;
    for (Index i = 0; i < n; ++i) s += a[i] * a[i];
    as_row_scale_[r] = s > 0.0 ? 1.0 / std::sqrt(s) : 0.0;
  }
  as_factor_ = ActiveSetFactor::Ready;
  return true;
}

RiccatiIpmResult CondensedIpm::solve(const OcpQp& qp, OcpQpSolution& solution) {
  return run(qp, solution, false, false);
}

RiccatiIpmResult CondensedIpm::solve_warm(const OcpQp& qp, OcpQpSolution& solution) {
  return run(qp, solution, true, false);
}

bool CondensedIpm::prepare(const OcpQp& qp) {
  condensed_ = false;
  if (!same_dims(qp.dims)) return false;
  condense_matrices(qp);
  // The active-set solve's factor too: it depends on H only.
  if (options_.condensed_active_set && as_wait_ == 0) (void)factor_active_set();
  return true;
}

RiccatiIpmResult CondensedIpm::solve_prepared(const OcpQp& qp, OcpQpSolution& solution, bool warm) {
  return run(qp, solution, warm, true);
}

// Full condensing (docs/qp_kernels.md, "Full condensing"). Forward: Gamma_{k+1} = [A_k Gamma_k,
// B_k] and c_{k+1} = A_k c_k + b_k from c_0 = x0. Backward, with W_N = Q_N and
// W_k = Q_k + A_k' W_{k+1} A_k (the cost-to-go of a state perturbation), the blocks of H are
//   H_kk = R_k + B_k' W_{k+1} B_k,    H_kj = (S_k + B_k' W_{k+1} A_k) Gamma_k[:, j]  (j < k),
// and, with the adjoint a_k = Q_k c_k + q_k + A_k' a_{k+1}, the gradient g_k = r_k + S_k c_k +
// B_k' a_{k+1}. Every product is of stage-block size: O(N^2 nx nu^2 + N^2 nx^2 nu) in all, never
// Gamma' Q Gamma as a product of the big matrices. Then the rows of G from Gamma and the bounds less
// the free response; mask and d as in RiccatiIpm.
void CondensedIpm::condense(const OcpQp& qp) {
  condense_matrices(qp);
  condense_vectors(qp);
}

// The part that does not read x0, b, q, r or the bounds: Gamma, H, the rows of G and their
// leading zeros, and the matrices' share of the cost scale.
void CondensedIpm::condense_matrices(const OcpQp& qp) {
  as_factor_ = ActiveSetFactor::Stale;
  dispatch_condense(size_kind_, [&](auto sizes) { condense_matrices_sized<decltype(sizes)>(qp); });
}

template <class Sizes>
void CondensedIpm::condense_matrices_sized(const OcpQp& qp) {
  const Index N = dims_.N, n = n_;
  const StageSizes<Sizes> sizes{dims_};
  auto nx_of = [&](Index k) { return sizes.nx(k); };
  auto nu_of = [&](Index k) { return sizes.nu(k); };
  matrix_scale_ = 1.0;
  auto amax_m = [](const Matrix& m) { return sd::amax(m.size(), m.data()); };
  for (Index k = 0; k <= N; ++k) {
    matrix_scale_ = std::max({matrix_scale_, amax_m(qp.Q[k]), amax_m(qp.R[k]), amax_m(qp.S[k])});
  }
  double* gam = gamma_.data();
  for (Index k = 0; k < N; ++k) {
    const Index nx = nx_of(k), nx1 = nx_of(k + 1), nu = nu_of(k), m = ou_[k];
    const double* A = qp.A[k].data();
    double* g1 = gam + og_[k + 1];  // nx1 x (m + nu)
    gemm_set<Sizes::nx, Sizes::nx>(nx1, m, nx, A, nx1, gam + og_[k], nx, g1, nx1);
    std::copy(qp.B[k].data(), qp.B[k].data() + nx1 * nu, g1 + nx1 * m);
  }

  double* H = hess_.data();
  double* Wn = w_next_.data();
  double* Wk = w_now_.data();
  for (Index k = N; k >= 0; --k) {
    const Index nx = nx_of(k), nu = nu_of(k), o = ou_[k], m = ou_[k];
    const Matrix& Q = qp.Q[k];
    const Matrix& R = qp.R[k];
    const double* S = qp.S[k].data();
    double* K = kmat_.data();  // nu x nx: S_k + B_k' W_{k+1} A_k
    std::copy(S, S + nu * nx, K);
    for (Index j = 0; j < nu; ++j) {
      for (Index i = j; i < nu; ++i) H[o + i + (o + j) * n] = 0.5 * (R(i, j) + R(j, i));
    }
    if (k < N) {
      const Index nx1 = nx_of(k + 1);
      const double* A = qp.A[k].data();
      const double* B = qp.B[k].data();
      double* WA = wa_.data();
      double* WB = wb_.data();
      gemm_set<Sizes::nx, Sizes::nx>(nx1, nx, nx1, Wn, nx1, A, nx1, WA, nx1);
      gemm_set<Sizes::nx, Sizes::nx>(nx1, nu, nx1, Wn, nx1, B, nx1, WB, nx1);
      if (Sizes::nx <= 0 && nx1 >= 8 && detail::avx2::available()) {
        // Past the small sizes the dot products below as three products with A' and B' (copied
        // once): at the chain of masses' nx 21 they took 16% of its condensing.
        double* At = a_t_.data();  // nx x nx1
        double* Bt = b_t_.data();  // nu x nx1
        for (Index j = 0; j < nx; ++j)
          for (Index i = 0; i < nx1; ++i) At[j + i * nx] = A[i + j * nx1];
        for (Index j = 0; j < nu; ++j)
          for (Index i = 0; i < nx1; ++i) Bt[j + i * nu] = B[i + j * nx1];
        if (nu > 0) {
          detail::avx2::gemm(nu, nu, nx1, 1.0, Bt, nu, WB, 1, nx1, H + o + o * n, n, /*lower=*/true);
          detail::avx2::gemm(nu, nx, nx1, 1.0, Bt, nu, WA, 1, nx1, K, nu, false);
        }
        if (k > 0) {
          detail::avx2::gemm_set(nx, nx, nx1, At, nx, WA, 1, nx1, Wk, nx);
          for (Index j = 0; j < nx; ++j) {
            for (Index i = j; i < nx; ++i) {  // reads the lower triangle, writes the upper
              const double v = 0.5 * (Q(i, j) + Q(j, i)) + Wk[i + j * nx];
              Wk[i + j * nx] = v;
              Wk[j + i * nx] = v;
            }
          }
        }
      } else {
        // H_kk += B' W B (lower), K += B' W A.
        for (Index j = 0; j < nu; ++j) {
          for (Index i = j; i < nu; ++i) H[o + i + (o + j) * n] += dot(nx1, B + i * nx1, WB + j * nx1);
        }
        for (Index j = 0; j < nx; ++j) {
          for (Index i = 0; i < nu; ++i) K[i + j * nu] += dot(nx1, B + i * nx1, WA + j * nx1);
        }
        if (k > 0) {
          // W_k = sym(Q_k) + A' W A, for the next stage down.
          for (Index j = 0; j < nx; ++j) {
            for (Index i = j; i < nx; ++i) {
              const double v = 0.5 * (Q(i, j) + Q(j, i)) + dot(nx1, A + i * nx1, WA + j * nx1);
              Wk[i + j * nx] = v;
              Wk[j + i * nx] = v;
            }
          }
        }
      }
    } else if (k > 0) {
      for (Index j = 0; j < nx; ++j) {
        for (Index i = j; i < nx; ++i) {
          const double v = 0.5 * (Q(i, j) + Q(j, i));
          Wk[i + j * nx] = v;
          Wk[j + i * nx] = v;
        }
      }
    }
    // Row block k left of the diagonal: H[o + i, j] = (K Gamma_k)(i, j), j < o.
    const double* Gk = gam + og_[k];
    if (nu > 0) gemm_set<Sizes::nu, Sizes::nx>(nu, m, nx, K, nu, Gk, nx, H + o, n);  // none at k = N
    std::swap(Wn, Wk);
  }
  sd::mirror_lower(n, H, n);

  // The rows of G: state boxes of stages 1..N from Gamma, general rows [C Gamma, D].
  double* GT = g_rows_t_.data();
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k), o = ou_[k];
    for (Index i = 0; i < dims_.nbu[k]; ++i) idx_u_[ob_[k] + i] = o + qp.idxbu[ku][static_cast<std::size_t>(i)];
    const double* Gk = gam + og_[k];
    const Index nbx = k > 0 ? dims_.nbx[k] : 0;
    for (Index i = 0; i < nbx; ++i) {
      const Index ix = qp.idxbx[ku][static_cast<std::size_t>(i)];
      double* row = GT + (orow_[k] + i) * n;
      for (Index j = 0; j < o; ++j) row[j] = Gk[ix + j * nx];
    }
    const Matrix& Cm = qp.C[k];
    const Matrix& Dm = qp.D[k];
    const Index ng = dims_.ng[k];
    // Past the small sizes C Gamma_k as one product (ng x o), its rows then copied into G'.
    const bool product = Sizes::nx <= 0 && nx >= 8 && o > 0 && ng > 0 && detail::avx2::available();
    if (product) detail::avx2::gemm_set(ng, o, nx, Cm.data(), ng, Gk, 1, nx, c_gamma_.data(), ng);
    for (Index i = 0; i < ng; ++i) {
      double* row = GT + (orow_[k] + nbx + i) * n;
      if constexpr (Sizes::nx > 0) {
        // C's row in registers: the stores to row could alias C's storage, and the compiler would
        // reload it for every entry.
        double c[Sizes::nx];
        for (int l = 0; l < Sizes::nx; ++l) c[l] = Cm(i, l);
        for (Index j = 0; j < o; ++j) row[j] = dot(Sizes::nx, c, Gk + j * nx);
      } else if (product) {
        const double* cg = c_gamma_.data();
        for (Index j = 0; j < o; ++j) row[j] = cg[i + j * ng];
      } else {
        for (Index j = 0; j < o; ++j) {
          double s = 0.0;
          for (Index l = 0; l < nx; ++l) s += Cm(i, l) * Gk[l + j * nx];
          row[j] = s;
        }
      }
      for (Index j = 0; j < nu; ++j) row[o + j] = Dm(i, j);
    }
  }
  // Leading zeros of each row (a row on D u_k alone, C_k = 0, starts at u_k): the products skip
  // them. Data, not dims: recomputed with the matrices.
  for (Index r = 0; r < nr_; ++r) {
    const double* row = GT + r * n;
    Index j = 0;
    while (j < prefix_[r] && row[j] == 0.0) ++j;
    start_[r] = j;
  }
  condensed_ = true;
}

// The part that reads x0, b, q, r and the bounds: the free response c, the gradient g (by the
// adjoint recursion), the rows' bounds less the free response, masks, and the cost scale.
// O(N nx^2): what the feedback phase of a real-time iteration redoes for a new x0.
void CondensedIpm::condense_vectors(const OcpQp& qp) {
  dispatch_condense(size_kind_, [&](auto sizes) { condense_vectors_sized(sizes, qp); });
}

template <class Sizes>
void CondensedIpm::condense_vectors_sized(Sizes, const OcpQp& qp) {
  const Index N = dims_.N;
  const StageSizes<Sizes> sizes{dims_};
  auto nx_of = [&](Index k) { return sizes.nx(k); };
  auto nu_of = [&](Index k) { return sizes.nu(k); };
  cost_scale_ = matrix_scale_;
  auto amax_v = [](const Vector& v) { return sd::amax(v.size(), v.data()); };
  for (Index k = 0; k <= N; ++k) cost_scale_ = std::max({cost_scale_, amax_v(qp.q[k]), amax_v(qp.r[k])});
  double* c = free_.data();
  std::copy(qp.x0.data(), qp.x0.data() + nx_of(0), c);
  for (Index k = 0; k < N; ++k) {
    const Index nx = nx_of(k), nx1 = nx_of(k + 1);
    double* c1 = c + ox_[k + 1];
    std::copy(qp.b[k].data(), qp.b[k].data() + nx1, c1);
    sd::gemv_n(nx1, nx, 1.0, qp.A[k].data(), nx1, c + ox_[k], c1);
  }
  double* g = grad_.data();
  double* a1 = adj_next_.data();
  double* ak = adj_.data();
  for (Index k = N; k >= 0; --k) {
    const Index nx = nx_of(k), nu = nu_of(k);
    const double* ck = c + ox_[k];
    double* gk = g + ou_[k];
    std::copy(qp.r[k].data(), qp.r[k].data() + nu, gk);
    sd::gemv_n(nu, nx, 1.0, qp.S[k].data(), nu, ck, gk);
    if (k < N) sd::gemv_t(nx_of(k + 1), nu, 1.0, qp.B[k].data(), nx_of(k + 1), a1, gk);
    if (k > 0) {
      // a_k = Q_k c_k + q_k + A' a_{k+1}, for the next stage down.
      std::copy(qp.q[k].data(), qp.q[k].data() + nx, ak);
      sd::gemv_n(nx, nx, 1.0, qp.Q[k].data(), nx, ck, ak);
      if (k < N) sd::gemv_t(nx_of(k + 1), nx, 1.0, qp.A[k].data(), nx_of(k + 1), a1, ak);
    }
    std::swap(a1, ak);
  }

  n_active_ = 0;
  auto set_side = [&](Index i, double lb, double ub) {
    const bool has_l = std::isfinite(lb);
    const bool has_u = std::isfinite(ub);
    mask_[i] = has_l ? 1.0 : 0.0;
    d_[i] = has_l ? lb : 0.0;
    mask_[ni_ + i] = has_u ? 1.0 : 0.0;
    d_[ni_ + i] = has_u ? ub : 0.0;
    n_active_ += (has_l ? 1 : 0) + (has_u ? 1 : 0);
  };
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k);
    for (Index i = 0; i < dims_.nbu[k]; ++i) set_side(ob_[k] + i, qp.lbu[ku][i], qp.ubu[ku][i]);
    const double* ck = c + ox_[k];
    const Index nbx = k > 0 ? dims_.nbx[k] : 0;
    for (Index i = 0; i < nbx; ++i) {
      const double off = ck[qp.idxbx[ku][static_cast<std::size_t>(i)]];
      set_side(nb_ + orow_[k] + i, qp.lbx[ku][i] - off, qp.ubx[ku][i] - off);
    }
    const Matrix& Cm = qp.C[k];
    for (Index i = 0; i < dims_.ng[k]; ++i) {
      double off = 0.0;
      for (Index l = 0; l < nx; ++l) off += Cm(i, l) * ck[l];
      // An infinite side stays infinite: inf - off.
      set_side(nb_ + orow_[k] + nbx + i, qp.lg[ku][i] - off, qp.ug[ku][i] - off);
    }
  }
}

// out = g(U): the box rows pick entries, the general rows are dot products over their nonzero
// columns, a chunk of rows at a time (one accumulator per row: independent chains).
void CondensedIpm::row_values(const double* u, double* out) const {
  for (Index i = 0; i < nb_; ++i) out[i] = u[idx_u_[i]];
  const double* GT = g_rows_t_.data();
  double* gr = out + nb_;
  for (std::size_t gi = 0; gi + 1 < group_.size(); ++gi) {
    const Index p = prefix_[group_[gi]];
    in_chunks(group_[gi], group_[gi + 1], [&](auto chunk, Index r) {
      constexpr int R = decltype(chunk)::value;
      const double* a[R];
      Index s0 = p;
      for (int q = 0; q < R; ++q) {
        a[q] = GT + (r + q) * n_;
        s0 = std::min(s0, start_[r + q]);
      }
      rows_dot<R>(s0, p, a, u, gr + r);
    });
  }
}

// out += A' y for y of size ni (A: the box rows and G), a group of rows at a time.
void CondensedIpm::add_rows_transposed(const double* y, double* out) const {
  for (Index i = 0; i < nb_; ++i) out[idx_u_[i]] += y[i];
  const double* GT = g_rows_t_.data();
  const double* yr = y + nb_;
  for (std::size_t gi = 0; gi + 1 < group_.size(); ++gi) {
    const Index p = prefix_[group_[gi]];
    in_chunks(group_[gi], group_[gi + 1], [&](auto chunk, Index r) {
      constexpr int R = decltype(chunk)::value;
      const double* a[R];
      Index s0 = p;
      for (int q = 0; q < R; ++q) {
        a[q] = GT + (r + q) * n_;
        s0 = std::min(s0, start_[r + q]);
      }
      add_rows<R>(s0, p, a, yr + r, out);
    });
  }
}

// Residuals at the current iterate: stationarity H U + g + A'(lam_u - lam_l), slacks, and the
// complementarity pairs; 1 / t for the iteration.
void CondensedIpm::residuals() {
  const Index ni = ni_;
  symv(n_, hess_.data(), u_.data(), res_u_.data());
  for (Index i = 0; i < n_; ++i) res_u_[i] += grad_[i];
  for (Index i = 0; i < ni; ++i) v_[i] = lam_[ni + i] - lam_[i];
  add_rows_transposed(v_.data(), res_u_.data());
  row_values(u_.data(), gz_.data());
  double ineq = 0.0, comp = 0.0, gap = 0.0;
  for (Index i = 0; i < ni; ++i) {
    res_t_[i] = mask_[i] * (gz_[i] - d_[i] - t_[i]);
    res_t_[ni + i] = mask_[ni + i] * (d_[ni + i] - gz_[i] - t_[ni + i]);
  }
  ineq = sd::amax(2 * ni, res_t_.data());
  for (Index i = 0; i < 2 * ni; ++i) {
    const double pair = lam_[i] * t_[i];
    if (pair > comp || pair != pair) comp = pair;  // a NaN stays (non-finite iterate)
    gap += pair;
    tinv_[i] = 1.0 / t_[i];
  }
  res_stat_ = sd::amax(n_, res_u_.data());
  res_ineq_ = ineq;
  res_comp_ = comp;
  mu_ = n_active_ > 0 ? gap / static_cast<double>(n_active_) : 0.0;
}

// factor_ = lower triangle of H + A' W A (+ reg * diag(max(1, its diagonal)) for reg > 0): the
// box weights on the diagonal, each general row a rank-one update w_r a_r a_r' over its nonzero
// prefix (axpys down the columns).
void CondensedIpm::assemble(double reg) {
  const Index n = n_;
  double* F = factor_.data();
  const double* H = hess_.data();
  for (Index j = 0; j < n; ++j) std::copy(H + j * n + j, H + j * n + n, F + j * n + j);
  for (Index i = 0; i < nb_; ++i) F[idx_u_[i] * (n + 1)] += w_[i];
  const double* GT = g_rows_t_.data();
  const double* wr = w_.data() + nb_;
  for (std::size_t gi = 0; gi + 1 < group_.size(); ++gi) {
    const Index p = prefix_[group_[gi]];
    in_chunks(group_[gi], group_[gi + 1], [&](auto chunk, Index r) {
      constexpr int R = decltype(chunk)::value;
      const double* a[R];
      Index s0 = p;
      for (int q = 0; q < R; ++q) {
        a[q] = GT + (r + q) * n;
        s0 = std::min(s0, start_[r + q]);
      }
      rank_update<R>(s0, p, a, wr + r, F, n);
    });
  }
  if (reg > 0.0) {
    for (Index j = 0; j < n; ++j) F[j * (n + 1)] += reg * std::max(1.0, std::abs(F[j * (n + 1)]));
  }
}

// The Newton matrix's Cholesky, with the smallest shift of RiccatiIpm's sequence (0, reg0,
// 10 reg0, ... <= reg_max) that makes it succeed. Each diagonal entry is shifted relative to
// itself: one dense matrix holds the whole horizon, whose diagonal spans the stage Hessians'
// range times the barrier weights' (1e-6 .. 1e15); a shift relative to its largest entry (what a
// stage block of RiccatiIpm gets) would swamp the directions of small curvature.
bool CondensedIpm::factor(double& reg_used) {
  const Index ni = ni_;
  for (Index i = 0; i < ni; ++i) w_[i] = lam_[i] * tinv_[i] + lam_[ni + i] * tinv_[ni + i];
  assemble(0.0);
  if (cholesky(n_, factor_.data(), dinv_.data())) return true;
  // Not positive definite: a semidefinite H whose null space the active rows do not cover yet,
  // or rounding at large W = lam / t. The residuals stay the unshifted problem's, so convergence
  // is still to the true KKT point.
  for (double reg = options_.regularization; reg <= options_.max_regularization; reg *= 10.0) {
    assemble(reg);
    if (cholesky(n_, factor_.data(), dinv_.data())) {
      reg_used = std::max(reg_used, reg);
      return true;
    }
  }
  return false;
}

// The Newton step for the right-hand side (res_u, res_t, res_c) or, for `correction`, for the
// refinement residual (rho, 0, 0):  (H + A'WA) dU = -(r + A'v), then dt and dlam.
void CondensedIpm::newton_step(bool correction) {
  const Index ni = ni_;
  double* rhs = rhs_.data();
  if (correction) {
    std::copy(rho_.data(), rho_.data() + n_, rhs);
  } else {
    // v = (rc_l + lam_l r_tl) / t_l - (rc_u + lam_u r_tu) / t_u; absent sides give 0.
    for (Index i = 0; i < ni; ++i) {
      v_[i] = (res_c_[i] + lam_[i] * res_t_[i]) * tinv_[i] -
              (res_c_[ni + i] + lam_[ni + i] * res_t_[ni + i]) * tinv_[ni + i];
    }
    std::copy(res_u_.data(), res_u_.data() + n_, rhs);
    add_rows_transposed(v_.data(), rhs);
  }
  solve_lower(n_, factor_.data(), dinv_.data(), rhs);
  solve_lower_t(n_, factor_.data(), dinv_.data(), rhs);
  for (Index i = 0; i < n_; ++i) du_[i] = -rhs[i];
  row_values(du_.data(), dgz_.data());
  if (correction) {
    for (Index i = 0; i < ni; ++i) {
      dt_[i] = mask_[i] * dgz_[i];
      dt_[ni + i] = -mask_[ni + i] * dgz_[i];
    }
    for (Index i = 0; i < 2 * ni; ++i) dlam_[i] = -(lam_[i] * dt_[i]) * tinv_[i];
  } else {
    for (Index i = 0; i < ni; ++i) {
      dt_[i] = mask_[i] * (dgz_[i] + res_t_[i]);
      dt_[ni + i] = mask_[ni + i] * (res_t_[ni + i] - dgz_[i]);
    }
    for (Index i = 0; i < 2 * ni; ++i) dlam_[i] = -(res_c_[i] + lam_[i] * dt_[i]) * tinv_[i];
  }
}

// One step of iterative refinement on the unreduced Newton system (as RiccatiIpm::refine): its
// stationarity row r + H dU + A'(dlam_u - dlam_l) from the unscaled data, solved for with the
// same factor (the slack and complementarity rows hold exactly by construction of dt, dlam).
double CondensedIpm::refine() {
  const Index ni = ni_;
  symv(n_, hess_.data(), du_.data(), rho_.data());
  for (Index i = 0; i < n_; ++i) rho_[i] += res_u_[i];
  for (Index i = 0; i < ni; ++i) v_[i] = dlam_[ni + i] - dlam_[i];
  add_rows_transposed(v_.data(), rho_.data());
  const double rho_max = sd::amax(n_, rho_.data());
  du_.swap(sdu_);
  dlam_.swap(sdlam_);
  dt_.swap(sdt_);
  newton_step(true);
  du_ += sdu_;
  dlam_ += sdlam_;
  dt_ += sdt_;
  return rho_max;
}

double CondensedIpm::max_step(double cap) const {
  return detail::ipm::max_step(2 * ni_, lam_.data(), t_.data(), dlam_.data(), dt_.data(), cap);
}

double CondensedIpm::centred_step(double alpha) const {
  return detail::ipm::centred_step(2 * ni_, n_active_, lam_.data(), t_.data(), dlam_.data(), dt_.data(), mask_.data(),
                                   options_.centrality, alpha);
}

// Farkas on the dense QP: lam >= 0 with A'(lam_l - lam_u) = 0 and lam_l'lb - lam_u'ub > 0 (the
// bounds less the free response, which carries x0 and b) proves that no U satisfies the rows, so
// no (x, u) satisfies the OCP QP's constraints. The value for a feasible Uf is at most
// ||Uf||_1 ||A'(lam_l - lam_u)||_inf: it must beat that with the current iterate standing in for Uf.
bool CondensedIpm::infeasibility_certificate(bool use_step) {
  const Index ni = ni_;
  const double* LAM = use_step ? dlam_.data() : lam_.data();
  const double ny = sd::amax(2 * ni, LAM);
  if (!(ny > 0.0) || !std::isfinite(ny)) return false;
  double neg = 0.0, value = 0.0;
  for (Index i = 0; i < 2 * ni; ++i) neg = std::max(neg, -LAM[i]);
  for (Index i = 0; i < ni; ++i) {
    v_[i] = LAM[ni + i] - LAM[i];
    value += LAM[i] * d_[i] - LAM[ni + i] * d_[ni + i];
  }
  double* s = hu_.data();
  std::fill(s, s + n_, 0.0);
  add_rows_transposed(v_.data(), s);
  double z1 = 0.0;
  for (Index i = 0; i < n_; ++i) z1 += std::abs(u_[i]);
  const double sn = sd::amax(n_, s) / ny;
  value /= ny;
  neg /= ny;
  const double tol = options_.infeasibility_tolerance;
  return sn <= tol && neg <= tol && value > std::max(tol, 10.0 * z1 * sn);
}

// A recession direction d (the Newton step, normalized): H d ~ 0, A d >= 0 on the finite lower
// sides and <= 0 on the finite upper sides, and a negative slope g'd.
bool CondensedIpm::unboundedness_certificate() {
  const double nd = sd::amax(n_, du_.data());
  if (!(nd > 0.0) || !std::isfinite(nd)) return false;
  double slope = 0.0;
  for (Index i = 0; i < n_; ++i) slope += grad_[i] * du_[i];
  const double tol = options_.unboundedness_tolerance;
  if (!(slope / nd < -std::sqrt(tol))) return false;
  const Index ni = ni_;
  row_values(du_.data(), dgz_.data());
  double rec = 0.0;
  for (Index i = 0; i < ni; ++i) {
    if (mask_[i] > 0.0) rec = std::max(rec, -dgz_[i]);
    if (mask_[ni + i] > 0.0) rec = std::max(rec, dgz_[i]);
  }
  symv(n_, hess_.data(), du_.data(), hu_.data());
  const double hn = sd::amax(n_, hu_.data());
  return hn / nd <= tol && rec / nd <= tol;
}

void CondensedIpm::init_cold() {
  // Multipliers scale with the cost (RiccatiIpm::init_cold). U = 0 is the free response.
  const double mu0 = options_.mu0 * cost_scale_;
  std::fill(u_.data(), u_.data() + n_, 0.0);
  row_values(u_.data(), gz_.data());
  const Index ni = ni_;
  for (Index i = 0; i < ni; ++i) {
    const double sl = gz_[i] - d_[i], su = d_[ni + i] - gz_[i];
    t_[i] = mask_[i] > 0.0 ? std::max(sl, options_.initial_slack) : 1.0;
    t_[ni + i] = mask_[ni + i] > 0.0 ? std::max(su, options_.initial_slack) : 1.0;
  }
  for (Index i = 0; i < 2 * ni; ++i) lam_[i] = mask_[i] * (mu0 / t_[i]);
}

// lam_ = the guess's multipliers in the dense layout (sides [lower; upper], box rows first).
void CondensedIpm::load_guess_multipliers(const OcpQpSolution& guess) {
  const Index N = dims_.N, ni = ni_;
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    auto put = [](const Vector& src, double* dst) { std::copy(src.data(), src.data() + src.size(), dst); };
    put(guess.lam_lbu[ku], lam_.data() + ob_[k]);
    put(guess.lam_ubu[ku], lam_.data() + ni + ob_[k]);
    const Index nbx = k > 0 ? dims_.nbx[k] : 0;
    if (nbx > 0) {
      put(guess.lam_lbx[ku], lam_.data() + nb_ + orow_[k]);
      put(guess.lam_ubx[ku], lam_.data() + ni + nb_ + orow_[k]);
    }
    put(guess.lam_lg[ku], lam_.data() + nb_ + orow_[k] + nbx);
    put(guess.lam_ug[ku], lam_.data() + ni + nb_ + orow_[k] + nbx);
  }
}

void CondensedIpm::init_warm(const OcpQpSolution& guess) {
  const Index N = dims_.N, ni = ni_;
  const double push = options_.warm_start_push;
  const double push_lam = options_.warm_start_multiplier_push;
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    std::copy(guess.u[ku].data(), guess.u[ku].data() + dims_.nu[k], u_.data() + ou_[k]);
  }
  load_guess_multipliers(guess);
  row_values(u_.data(), gz_.data());
  // Pushed into the interior (RiccatiIpm::init_warm): t = 0 or lam = 0 would freeze a side.
  for (Index i = 0; i < ni; ++i) {
    const double sl = gz_[i] - d_[i], su = d_[ni + i] - gz_[i];
    const bool al = mask_[i] > 0.0, au = mask_[ni + i] > 0.0;
    t_[i] = al ? std::max(sl, push) : 1.0;
    t_[ni + i] = au ? std::max(su, push) : 1.0;
    lam_[i] = al && std::isfinite(lam_[i]) ? std::max(lam_[i], push_lam) : (al ? push_lam : 0.0);
    lam_[ni + i] =
        au && std::isfinite(lam_[ni + i]) ? std::max(lam_[ni + i], push_lam) : (au ? push_lam : 0.0);
  }
}

// Expansion: u_k from U, x_k by the dynamics from x0, the multipliers of the rows to their
// bounds, and pi by the backward recursion of stationarity in x_k,
//   pi_{k-1} = Q_k x_k + S_k' u_k + q_k + A_k' pi_k + G_x,k' (lam_u - lam_l),   k = N .. 1,
// (G_x,k: the state boxes' selections and C_k), which makes the x-rows of the KKT system hold.
void CondensedIpm::expand(const OcpQp& qp, OcpQpSolution& sol) const {
  // At compile-time stage sizes where the dims allow (as condense_matrices_sized): the stage
  // products then unroll.
  dispatch_condense(size_kind_, [&](auto sizes) { expand_sized(sizes, qp, sol); });
}

template <class Sizes>
void CondensedIpm::expand_sized(Sizes, const OcpQp& qp, OcpQpSolution& sol) const {
  const Index N = dims_.N, ni = ni_;
  const StageSizes<Sizes> sizes{dims_};
  auto nx_of = [&](Index k) { return sizes.nx(k); };
  auto nu_of = [&](Index k) { return sizes.nu(k); };
  std::copy(qp.x0.data(), qp.x0.data() + nx_of(0), sol.x[0].data());
  for (Index k = 0; k <= N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nu = nu_of(k);
    std::copy(u_.data() + ou_[k], u_.data() + ou_[k] + nu, sol.u[ku].data());
    if (k < N) {
      const Index nx = nx_of(k), nx1 = nx_of(k + 1);
      double* x1 = sol.x[ku + 1].data();
      std::copy(qp.b[ku].data(), qp.b[ku].data() + nx1, x1);
      sd::gemv_n(nx1, nx, 1.0, qp.A[ku].data(), nx1, sol.x[ku].data(), x1);
      sd::gemv_n(nx1, nu, 1.0, qp.B[ku].data(), nx1, sol.u[ku].data(), x1);
    }
    auto get = [](const double* src, Vector& dst) { std::copy(src, src + dst.size(), dst.data()); };
    get(lam_.data() + ob_[k], sol.lam_lbu[ku]);
    get(lam_.data() + ni + ob_[k], sol.lam_ubu[ku]);
    const Index nbx = k > 0 ? dims_.nbx[k] : 0;
    if (nbx > 0) {
      get(lam_.data() + nb_ + orow_[k], sol.lam_lbx[ku]);
      get(lam_.data() + ni + nb_ + orow_[k], sol.lam_ubx[ku]);
    } else {
      sol.lam_lbx[ku].setZero();  // stage 0's state boxes are constants: no multiplier
      sol.lam_ubx[ku].setZero();
    }
    get(lam_.data() + nb_ + orow_[k] + nbx, sol.lam_lg[ku]);
    get(lam_.data() + ni + nb_ + orow_[k] + nbx, sol.lam_ug[ku]);
  }
  for (Index k = N; k >= 1; --k) {
    const auto ku = static_cast<std::size_t>(k);
    const Index nx = nx_of(k), nu = nu_of(k);
    double* p = sol.pi[ku - 1].data();  // nx[k] entries
    std::copy(qp.q[ku].data(), qp.q[ku].data() + nx, p);
    sd::gemv_n(nx, nx, 1.0, qp.Q[ku].data(), nx, sol.x[ku].data(), p);
    sd::gemv_t(nu, nx, 1.0, qp.S[ku].data(), nu, sol.u[ku].data(), p);
    if (k < N) sd::gemv_t(nx_of(k + 1), nx, 1.0, qp.A[ku].data(), nx_of(k + 1), sol.pi[ku].data(), p);
    for (Index i = 0; i < dims_.nbx[k]; ++i) {
      p[qp.idxbx[ku][static_cast<std::size_t>(i)]] += sol.lam_ubx[ku][i] - sol.lam_lbx[ku][i];
    }
    const Index ng = dims_.ng[k];
    if (ng > 0) {
      const Matrix& Cm = qp.C[ku];
      for (Index j = 0; j < nx; ++j) {
        double s = 0.0;
        for (Index i = 0; i < ng; ++i) s += Cm(i, j) * (sol.lam_ug[ku][i] - sol.lam_lg[ku][i]);
        p[j] += s;
      }
    }
  }
}

// The cost at a solution, with loops (OcpQp::objective allocates).
double CondensedIpm::objective_of(const OcpQp& qp, const OcpQpSolution& sol) {
  double f = 0.0;
  for (std::size_t k = 0; k < sol.x.size(); ++k) {
    const Vector& x = sol.x[k];
    const Vector& u = sol.u[k];
    const Matrix& Q = qp.Q[k];
    const Matrix& R = qp.R[k];
    const Matrix& S = qp.S[k];
    for (Index j = 0; j < x.size(); ++j) {
      double qx = 0.0;
      for (Index i = 0; i < x.size(); ++i) qx += Q(i, j) * x[i];
      f += x[j] * (0.5 * qx + qp.q[k][j]);
    }
    for (Index j = 0; j < u.size(); ++j) {
      double ru = 0.0, sx = 0.0;
      for (Index i = 0; i < u.size(); ++i) ru += R(i, j) * u[i];
      for (Index i = 0; i < x.size(); ++i) sx += S(j, i) * x[i];
      f += u[j] * (0.5 * ru + sx + qp.r[k][j]);
    }
  }
  return f;
}

// RiccatiIpm::run's loop on the dense QP: the same stopping test, Mehrotra predictor-corrector,
// step rules, refinement rule and certificates.
RiccatiIpmResult CondensedIpm::run(const OcpQp& qp, OcpQpSolution& solution, bool warm, bool prepared) {
  const auto start = std::isfinite(options_.max_time_s) ? std::chrono::steady_clock::now()
                                                        : std::chrono::steady_clock::time_point{};
  RiccatiIpmResult res;
  if (!same_dims(qp.dims) || !solution.matches(dims_)) {
    res.status = SolveStatus::Failed;
    res.message = "dims differ from setup";
    return res;
  }
  if (prepared) {
    if (!condensed_) {
      res.status = SolveStatus::Failed;
      res.message = "solve_prepared without prepare";
      return res;
    }
    condense_vectors(qp);
  } else {
    condense(qp);
  }
  const RiccatiIpmOptions& o = options_;
  const Index ns = 2 * ni_;
  const double m = static_cast<double>(n_active_);
  int active_set_changes = 0;  // counted in the iterations, also when the interior point follows
  double final_reg = 0.0;  // the last factorization's shift (none for the active set's answer)
  auto finish = [&](SolveStatus status, const char* message) {
    res.status = status;
    res.message = message;
    res.iterations += active_set_changes;
    res.final_regularization = final_reg;
    res.max_multiplier = lam_.size() > 0 ? lam_.cwiseAbs().maxCoeff() : 0.0;
    res.res_stationarity = res_stat_;
    res.res_equality = 0.0;  // the states come from the dynamics
    res.res_inequality = res_ineq_;
    res.res_complementarity = res_comp_;
    expand(qp, solution);
    res.objective = objective_of(qp, solution);
    return res;
  };
  // An active-set answer is kept when it passes the interior point's own stopping test.
  auto passes = [&]() {
    residuals();
    return std::isfinite(res_stat_) && res_stat_ <= o.tol_stationarity * cost_scale_ &&
           res_ineq_ <= o.tol_inequality && res_comp_ <= o.tol_complementarity;
  };
  // The guess's active set, held as equalities (a few factorizations of the reduced Hessian at
  // most): in an SQP or a closed loop the last QP's set is mostly this one's. Not where the
  // preparation has factored H already (the real-time iteration's feedback): the cold dual steps
  // from that factor cost less than a new factorization (measured: VdP and CSTR real-time
  // iterations 17% and 23% more instructions with the warm start, the cart-pole's feedback QP 16%).
  const bool factored = prepared && as_factor_ == ActiveSetFactor::Ready;
  if (o.condensed_active_set && warm && o.active_set_warm_rounds > 0 && !factored) {
    int solves = 0;
    const bool found = solve_guessed_active_set(solution, solves);
    active_set_changes += solves;
    if (found && passes()) {
      res.active_set = true;
      return finish(SolveStatus::Solved, "solved (active set, warm start)");
    }
  }
  if (o.condensed_active_set && as_wait_ > 0) {
    --as_wait_;
  } else if (o.condensed_active_set) {
    // The dual active-set method from the unconstrained minimum (condensed_active_set.cpp); where
    // it gives no answer the interior point solves the QP (an H not positive definite; an
    // infeasible QP, whose certificate is the interior point's). Over its budget, or without an
    // answer, the next solves skip it for a while.
    int changes = 0;
    const ActiveSetOutcome outcome = solve_active_set(changes, start);
    active_set_changes += changes;
    const double budget = std::max(10.0, o.active_set_changes_per_variable * static_cast<double>(n_));
    const bool answered = outcome == ActiveSetOutcome::Solved && passes();
    if (outcome != ActiveSetOutcome::TimeLimit && (!answered || changes > budget)) {
      as_wait_ = o.active_set_retry_after;
    }
    if (outcome == ActiveSetOutcome::TimeLimit) {
      residuals();
      return finish(SolveStatus::TimeLimit, "time budget exhausted");
    }
    if (answered) {
      res.active_set = true;
      return finish(SolveStatus::Solved, "solved (active set)");
    }
  }
  if (warm) {
    init_warm(solution);
  } else {
    init_cold();
  }
  // The certificates are trusted only while their residual stalls (detail::ipm::StallMonitor). The
  // dense QP has no equality rows: its primal residual is the slack residual.
  detail::ipm::StallMonitor stall;
  auto dual_stalled = [&]() { return stall.dual_stalled(res_stat_, o.tol_stationarity * cost_scale_); };
  auto stalled = [&]() { return stall.primal_stalled(res_ineq_, o.tol_inequality); };
  // A warm solve not finished after warm_start_restart_after iterations, or whose warm iterate
  // fails numerically, starts again from the cold point (detail::ipm::WarmRestart).
  detail::ipm::WarmRestart restart(warm, o.warm_start_restart_after);
  auto restart_cold = [&](int it) {
    init_cold();
    restart.begin_cold(it, stall, res.cold_restart);
  };
  for (int it = 0;; ++it) {
    residuals();
    res.iterations = it;
    stall.record(res_ineq_, res_stat_);
    if (!(std::isfinite(res_stat_) && std::isfinite(res_ineq_) && std::isfinite(res_comp_))) {
      if (restart.warm()) {
        restart_cold(it--);  // the loop's ++it: the cold point is iterate `it` again
        continue;
      }
      return finish(SolveStatus::NumericalFailure, "non-finite iterate");
    }
    if (res_stat_ <= o.tol_stationarity * cost_scale_ && res_ineq_ <= o.tol_inequality &&
        res_comp_ <= o.tol_complementarity) {
      return finish(SolveStatus::Solved, "solved");
    }
    if (stalled() && infeasibility_certificate(false)) {
      return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
    }
    if (restart.due(it)) {
      restart_cold(it--);
      continue;
    }
    if (restart.capped(it, o.max_iterations)) return finish(SolveStatus::MaxIterations, "iteration limit");
    if (std::isfinite(o.max_time_s) &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > o.max_time_s)
      return finish(SolveStatus::TimeLimit, "time budget exhausted");
    // Factored only now: a converged or stopped iterate needs no factor.
    double reg_now = 0.0;
    if (!factor(reg_now)) {
      if (restart.warm()) {
        restart_cold(it--);
        continue;
      }
      return finish(SolveStatus::NumericalFailure, "dense Newton matrix indefinite after regularization");
    }
    res.max_regularization = std::max(res.max_regularization, reg_now);
    final_reg = reg_now;
    if (n_active_ > 0) {
      // Predictor (affine scaling, target lam_i t_i = 0).
      for (Index i = 0; i < ns; ++i) res_c_[i] = lam_[i] * t_[i];
      newton_step(false);
      const double a_aff = max_step(1.0);
      double gap_aff = 0.0;
      for (Index i = 0; i < ns; ++i) gap_aff += (lam_[i] + a_aff * dlam_[i]) * (t_[i] + a_aff * dt_[i]);
      const double mu_aff = gap_aff / m;
      const double ratio = mu_aff / mu_;
      const double sigma = mu_ > 0.0 ? std::clamp(ratio * ratio * ratio, 0.0, 1.0) : 0.0;
      // Corrector: centring plus Mehrotra's second-order term, the target at least a tenth of
      // the complementarity tolerance (RiccatiIpm::run says why).
      const double target = std::max(sigma * mu_, 0.1 * o.tol_complementarity);
      for (Index i = 0; i < ns; ++i) res_c_[i] = mask_[i] * ((lam_[i] * t_[i] + dlam_[i] * dt_[i]) - target);
    } else {
      std::fill(res_c_.data(), res_c_.data() + ns, 0.0);
    }
    newton_step(false);
    // RiccatiIpm's rule: 1 + extra_refinement_steps after a regularized factor; one step when
    // the barrier weights exceed refine_weight_ratio x the cost's scale (or always, ratio 0).
    // The dense H + A'WA loses more digits at such weights than a stage factor of RiccatiIpm
    // (one row's 1e13 weight reaches every input before it), so there the steps go on, up to
    // 1 + extra_refinement_steps, while the residual they remove is above a tenth of the
    // stationarity tolerance.
    int refinements = 0;
    bool until_small = false;
    if (reg_now > 0.0) {
      refinements = 1 + o.extra_refinement_steps;
    } else if (o.refine_weight_ratio > 0.0) {
      const double wmax = sd::amax(ni_, w_.data());
      if (!(wmax <= o.refine_weight_ratio * cost_scale_)) {
        refinements = 1 + o.extra_refinement_steps;
        until_small = true;
      }
    } else {
      refinements = 1;
    }
    const double small = 0.1 * o.tol_stationarity * cost_scale_;
    for (int r = 0; r < refinements; ++r) {
      if (refine() <= small && until_small) break;
    }
    if (stalled() && infeasibility_certificate(true)) {
      return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
    }
    if ((reg_now > 0.0 || dual_stalled()) && unboundedness_certificate()) {
      return finish(SolveStatus::Unbounded, "dual infeasible (unbounded direction)");
    }
    double alpha = o.step_fraction * max_step(1.0 / o.step_fraction);
    alpha = std::min(1.0, alpha);
    if (n_active_ > 0) alpha = centred_step(alpha);
    for (Index i = 0; i < n_; ++i) u_[i] += alpha * du_[i];
    for (Index i = 0; i < ns; ++i) {
      lam_[i] += alpha * dlam_[i];
      t_[i] += alpha * dt_[i];
    }
    const double zmax = nanmax(sd::amax(n_, u_.data()), sd::amax(ns, lam_.data()));
    if (!(zmax <= o.divergence_limit)) {
      if (restart.warm()) {
        restart_cold(it + 1);
        continue;
      }
      res.iterations = it + 1;
      residuals();
      if (stalled() && infeasibility_certificate(false)) {
        return finish(SolveStatus::Infeasible, "primal infeasible (Farkas certificate)");
      }
      res.diverged = true;
      return finish(SolveStatus::NumericalFailure, "iterates diverge without a certificate");
    }
  }
}

}  // namespace nmpc
