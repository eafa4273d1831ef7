#include "nmpc/integrate/zoh_discretization.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc {

ZohDiscretization::ZohDiscretization(int nx, int nu) : nx_(nx), nu_(nu), lu_(2 * nx), lu_x_(nx) {
  if (nx < 1 || nu < 0) throw SetupError("ZohDiscretization: nx must be >= 1 and nu >= 0");
  const int n = 2 * nx;
  X_.setZero(n, n);
  P_.setZero(n, n);
  Q_.setZero(n, n);
  T_.setZero(n, n);
  E_.setZero(n, n);
  for (Matrix* m : {&Xs_, &Xpow_, &P11_, &P12_, &Q11_, &Q12_, &E11_, &E12_, &W_}) m->setZero(nx, nx);
}

bool ZohDiscretization::expm(const Matrix& M, Matrix& E) {
  // Scale so that ||M / 2^s||_1 <= 1/2, where the [6/6] Pade error is below 1e-16 relative.
  const double norm = M.cwiseAbs().colwise().sum().maxCoeff();
  if (!std::isfinite(norm)) return false;
  int s = 0;
  if (norm > 0.5) s = static_cast<int>(std::ceil(std::log2(norm / 0.5)));
  const double scale = std::ldexp(1.0, -s);
  // P = sum c_k X^k, Q = sum (-1)^k c_k X^k, c_k = c_{k-1} (p - k + 1) / (k (2p - k + 1)), p = 6.
  constexpr int p = 6;
  X_.noalias() = scale * M;
  T_ = X_;  // X^k
  P_.setIdentity();
  Q_.setIdentity();
  double c = 1.0;
  for (int k = 1; k <= p; ++k) {
    c *= static_cast<double>(p - k + 1) / static_cast<double>(k * (2 * p - k + 1));
    if (k > 1) {
      E_.noalias() = T_ * X_;
      T_.swap(E_);
    }
    P_.noalias() += c * T_;
    if (k % 2 == 0)
      Q_.noalias() += c * T_;
    else
      Q_.noalias() -= c * T_;
  }
  lu_.compute(Q_);
  E.noalias() = lu_.solve(P_);
  for (int i = 0; i < s; ++i) {
    T_.noalias() = E * E;
    E.swap(T_);
  }
  return E.allFinite();
}

namespace {

// expm(M) for M = Ts [[A, I], [0, 0]] by expm()'s algorithm on the blocks: every power of the
// scaled M is [[X^k, tau X^(k-1)], [0, 0]] (X = 2^-s Ts A, tau = 2^-s Ts), so P and Q are block
// upper triangular with identity in the corner, Q^-1 P = [[Q11^-1 P11, Q11^-1 (P12 - Q12)], [0, I]],
// and squaring [[E11, E12], [0, I]] gives [[E11^2, E11 E12 + E12], [0, I]]. The same scaling, Pade
// degree and squarings as expm() on the 2 nx matrix, with nx x nx products (8 times fewer flops).
// E11 = Ad, E12 = Id. Mat is a fixed-size matrix for the small nx (the workspaces on the stack,
// the products unrolled) or Matrix (the workspaces are the caller's, sized at construction).
template <class Mat, class Lu>
bool zoh_blocks(const Eigen::Ref<const Matrix>& A, double Ts, Mat& Xs, Mat& Xpow, Mat& P11, Mat& P12, Mat& Q11,
                Mat& Q12, Mat& W, Lu& lu, Mat& E11, Mat& E12) {
  // expm()'s 1-norm of M: the columns of Ts A, and those of Ts I (norm Ts).
  const double norm = Ts * std::max(A.cwiseAbs().colwise().sum().maxCoeff(), 1.0);
  if (!std::isfinite(norm)) return false;
  int s = 0;
  if (norm > 0.5) s = static_cast<int>(std::ceil(std::log2(norm / 0.5)));
  const double scale = std::ldexp(1.0, -s);
  constexpr int p = 6;
  const double tau = scale * Ts;
  Xs.noalias() = tau * A;
  Xpow.setIdentity();  // X^(k-1)
  P11.setIdentity();
  Q11.setIdentity();
  P12.setZero();
  Q12.setZero();
  double c = 1.0;
  for (int k = 1; k <= p; ++k) {
    c *= static_cast<double>(p - k + 1) / static_cast<double>(k * (2 * p - k + 1));
    const double sign = k % 2 == 0 ? 1.0 : -1.0;
    // Block (1,2) of the k-th power: tau X^(k-1); block (1,1): X^k = X^(k-1) X.
    P12.noalias() += (c * tau) * Xpow;
    Q12.noalias() += (sign * c * tau) * Xpow;
    W.noalias() = Xpow * Xs;
    Xpow.swap(W);
    P11.noalias() += c * Xpow;
    Q11.noalias() += (sign * c) * Xpow;
  }
  lu.compute(Q11);
  E11.noalias() = lu.solve(P11);
  P12 -= Q12;
  E12.noalias() = lu.solve(P12);
  for (int i = 0; i < s; ++i) {
    W = E12;
    W.noalias() += E11 * E12;
    E12.swap(W);
    W.noalias() = E11 * E11;
    E11.swap(W);
  }
  return E11.allFinite() && E12.allFinite();
}

// LU with partial pivoting at compile-time size N, as Eigen::PartialPivLU (row pivots by largest
// magnitude), whose solve() for a matrix right-hand side goes through Eigen's general triangular
// solver: at N = 3 that was 40% of zoh_blocks.
template <int N>
class SmallLu {
 public:
  using Mat = Eigen::Matrix<double, N, N>;
  void compute(const Mat& a) {
    lu_ = a;
    for (int k = 0; k < N; ++k) {
      int pivot = k;
      for (int i = k + 1; i < N; ++i)
        if (std::abs(lu_(i, k)) > std::abs(lu_(pivot, k))) pivot = i;
      perm_[k] = pivot;
      if (pivot != k) lu_.row(k).swap(lu_.row(pivot));
      const double d = lu_(k, k);
      if (d == 0.0) continue;  // singular: the solve gives non-finite values, which the caller checks
      for (int i = k + 1; i < N; ++i) {
        const double l = lu_(i, k) / d;
        lu_(i, k) = l;
        for (int j = k + 1; j < N; ++j) lu_(i, j) -= l * lu_(k, j);
      }
    }
  }
  Mat solve(const Mat& b) const {
    Mat x = b;
    for (int k = 0; k < N; ++k)
      if (perm_[k] != k) x.row(k).swap(x.row(perm_[k]));
    for (int c = 0; c < N; ++c) {
      for (int i = 1; i < N; ++i)
        for (int j = 0; j < i; ++j) x(i, c) -= lu_(i, j) * x(j, c);
      for (int i = N - 1; i >= 0; --i) {
        for (int j = i + 1; j < N; ++j) x(i, c) -= lu_(i, j) * x(j, c);
        x(i, c) /= lu_(i, i);
      }
    }
    return x;
  }

 private:
  Mat lu_;
  int perm_[N] = {};
};

// zoh_blocks at compile-time size N, its result copied into the caller's E11, E12.
template <int N>
bool zoh_blocks_fixed(const Eigen::Ref<const Matrix>& A, double Ts, Matrix& E11, Matrix& E12) {
  using Mat = Eigen::Matrix<double, N, N>;
  Mat Xs, Xpow, P11, P12, Q11, Q12, W, e11, e12;
  SmallLu<N> lu;
  const bool ok = zoh_blocks(A, Ts, Xs, Xpow, P11, P12, Q11, Q12, W, lu, e11, e12);
  E11 = e11;
  E12 = e12;
  return ok;
}

}  // namespace

bool ZohDiscretization::zoh_exponential(const Eigen::Ref<const Matrix>& A, double Ts) {
  // Dynamic-size Eigen products of 2 x 2 blocks cost more in dispatch than in flops: the small
  // sizes take fixed-size blocks (the CSTR's successive linearization, nx = 3: see the header).
  switch (nx_) {
    case 2: return zoh_blocks_fixed<2>(A, Ts, E11_, E12_);
    case 3: return zoh_blocks_fixed<3>(A, Ts, E11_, E12_);
    case 4: return zoh_blocks_fixed<4>(A, Ts, E11_, E12_);
    case 5: return zoh_blocks_fixed<5>(A, Ts, E11_, E12_);
    case 6: return zoh_blocks_fixed<6>(A, Ts, E11_, E12_);
    default: return zoh_blocks(A, Ts, Xs_, Xpow_, P11_, P12_, Q11_, Q12_, W_, lu_x_, E11_, E12_);
  }
}

bool ZohDiscretization::discretize(const Eigen::Ref<const Matrix>& A, const Eigen::Ref<const Matrix>& B,
                                   const Eigen::Ref<const Vector>& e, double Ts, Eigen::Ref<Matrix> Ad,
                                   Eigen::Ref<Matrix> Bd, Eigen::Ref<Vector> fd) {
  if (!zoh_exponential(A, Ts)) return false;
  Ad = E11_;
  Bd.noalias() = E12_ * B;
  fd.noalias() = E12_ * e;
  return Ad.allFinite() && Bd.allFinite() && fd.allFinite();
}

}  // namespace nmpc
