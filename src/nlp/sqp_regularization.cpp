#include "nmpc/nlp/sqp_solver.hpp"

#include "qp/detail/small_dense.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

// The QP Hessian's stage blocks made positive definite (docs/formulation.md, "Positive
// definiteness"): a Cholesky test, then eigenvalues below the floor raised by a relative rule.

namespace nmpc {

namespace detail {

void clip_eigenvalues(Matrix& H, double floor, Matrix& V, Matrix& work, double relative) {
  // Cyclic Jacobi: rotations J with J'AJ zeroing A(p, q), sweeps until the off-diagonal part is
  // at rounding level. Eigen's SelfAdjointEigenSolver allocates a workspace for the eigenvectors;
  // the blocks here are small (nx + nu), where Jacobi is as fast and needs no workspace.
  const Index n = H.rows();
  work = H;
  V.setIdentity();
  const double scale = std::max(work.cwiseAbs().maxCoeff(), std::numeric_limits<double>::min());
  for (int sweep = 0; sweep < 60; ++sweep) {
    double off = 0.0;
    for (Index q = 1; q < n; ++q)
      for (Index p = 0; p < q; ++p) off = std::max(off, std::abs(work(p, q)));
    if (off <= 1e-17 * scale) break;
    for (Index q = 1; q < n; ++q) {
      for (Index p = 0; p < q; ++p) {
        const double apq = work(p, q);
        if (std::abs(apq) <= 1e-300) continue;
        const double theta = (work(q, q) - work(p, p)) / (2.0 * apq);
        const double t = (theta >= 0.0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1.0));
        const double c = 1.0 / std::sqrt(t * t + 1.0);
        const double s = t * c;
        for (Index r = 0; r < n; ++r) {  // columns: A J
          const double arp = work(r, p), arq = work(r, q);
          work(r, p) = c * arp - s * arq;
          work(r, q) = s * arp + c * arq;
        }
        for (Index r = 0; r < n; ++r) {  // rows: J' (A J)
          const double apr = work(p, r), aqr = work(q, r);
          work(p, r) = c * apr - s * aqr;
          work(q, r) = s * apr + c * aqr;
        }
        work(p, q) = 0.0;
        work(q, p) = 0.0;
        for (Index r = 0; r < n; ++r) {  // V J
          const double vrp = V(r, p), vrq = V(r, q);
          V(r, p) = c * vrp - s * vrq;
          V(r, q) = s * vrp + c * vrq;
        }
      }
    }
  }
  // H = V D' V', column by column (no temporaries): each eigenvalue below the floor is replaced
  // by the larger of the floor and `relative` x the block's largest |eigenvalue|.
  double largest = 0.0;
  for (Index j = 0; j < n; ++j) largest = std::max(largest, std::abs(work(j, j)));
  const double raised = std::max(floor, relative * largest);
  H.setZero();
  for (Index j = 0; j < n; ++j) {
    const double d = work(j, j) < floor ? raised : work(j, j);
    for (Index b = 0; b < n; ++b)
      for (Index a = 0; a < n; ++a) H(a, b) += d * V(a, j) * V(b, j);
  }
}

}  // namespace detail

void SqpSolver::clip(Matrix& H, Matrix& V, Matrix& work) {
  if (block_shift_ > 0.0) {  // SqpOptions::hessian_shift_initial's trials: every block shifted
    H.diagonal().array() += block_shift_;
    return;
  }
  if (above_min_eigenvalue(H.data(), H.rows(), H.rows(), work)) return;
  blocks_indefinite_ = true;
  if (!regularize_blocks_) return;
  detail::clip_eigenvalues(H, options_.min_eigenvalue, V, work, options_.min_eigenvalue_relative);
}

namespace {

// H - e I positive definite for a block of N < 8 rows: the same Cholesky as below on a copy in
// a local array, its loops unrolled at the compile-time size.
template <int N>
bool shifted_cholesky_passes(const double* H, Index ldh, double e) {
  double a[N * N];
  for (Index j = 0; j < N; ++j) {
    for (Index i = j; i < N; ++i) a[i + j * N] = H[i + j * ldh];
    a[j + j * N] -= e;
  }
  return detail::small::potrf_lower(N, N, a, N);
}

}  // namespace

bool SqpSolver::above_min_eigenvalue(const double* H, Index ldh, Index n, Matrix& work) const {
  // Cheap test first: H - e I positive definite means every eigenvalue is above e already. A
  // plain-loop Cholesky (Eigen's LLT on a dynamic 3 x 3 block cost 8 times the arithmetic) on a
  // copy of the lower triangle, the only part it reads.
  const double e = options_.min_eigenvalue;
  switch (n) {
    case 1: return shifted_cholesky_passes<1>(H, ldh, e);
    case 2: return shifted_cholesky_passes<2>(H, ldh, e);
    case 3: return shifted_cholesky_passes<3>(H, ldh, e);
    case 4: return shifted_cholesky_passes<4>(H, ldh, e);
    case 5: return shifted_cholesky_passes<5>(H, ldh, e);
    case 6: return shifted_cholesky_passes<6>(H, ldh, e);
    case 7: return shifted_cholesky_passes<7>(H, ldh, e);
    default: break;
  }
  double* a = work.data();
  for (Index j = 0; j < n; ++j) {
    for (Index i = j; i < n; ++i) a[i + j * n] = H[i + j * ldh];
    a[j + j * n] -= e;
  }
  return detail::small::potrf_lower_any(n, n, a, n);
}

const double* SqpSolver::qp_hessian_source(const double* H, Index n, Matrix& Hc, Matrix& V, Matrix& work) {
  if (block_shift_ == 0.0 && above_min_eigenvalue(H, n, n, work)) return H;
  Hc = Eigen::Map<const Matrix>(H, n, n);
  clip(Hc, V, work);
  return Hc.data();
}

}  // namespace nmpc
