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

// expm(M) for M = Ts [[A, I], [0, 0]] by expm()'s algorithm on the blocks: every power of the
// scaled M is [[X^k, tau X^(k-1)], [0, 0]] (X = 2^-s Ts A, tau = 2^-s Ts), so P and Q are block
// upper triangular with identity in the corner, Q^-1 P = [[Q11^-1 P11, Q11^-1 (P12 - Q12)], [0, I]],
// and squaring [[E11, E12], [0, I]] gives [[E11^2, E11 E12 + E12], [0, I]]. The same scaling, Pade
// degree and squarings as expm() on the 2 nx matrix, with nx x nx products (8 times fewer flops).
// E11 = Ad, E12 = Id.
bool ZohDiscretization::zoh_exponential(const Eigen::Ref<const Matrix>& A, double Ts) {
  // expm()'s 1-norm of M: the columns of Ts A, and those of Ts I (norm Ts).
  const double norm = Ts * std::max(A.cwiseAbs().colwise().sum().maxCoeff(), 1.0);
  if (!std::isfinite(norm)) return false;
  int s = 0;
  if (norm > 0.5) s = static_cast<int>(std::ceil(std::log2(norm / 0.5)));
  const double scale = std::ldexp(1.0, -s);
  constexpr int p = 6;
  const double tau = scale * Ts;
  Xs_.noalias() = tau * A;
  Xpow_.setIdentity();  // X^(k-1)
  P11_.setIdentity();
  Q11_.setIdentity();
  P12_.setZero();
  Q12_.setZero();
  double c = 1.0;
  for (int k = 1; k <= p; ++k) {
    c *= static_cast<double>(p - k + 1) / static_cast<double>(k * (2 * p - k + 1));
    const double sign = k % 2 == 0 ? 1.0 : -1.0;
    // Block (1,2) of the k-th power: tau X^(k-1); block (1,1): X^k = X^(k-1) X.
    P12_.noalias() += (c * tau) * Xpow_;
    Q12_.noalias() += (sign * c * tau) * Xpow_;
    W_.noalias() = Xpow_ * Xs_;
    Xpow_.swap(W_);
    P11_.noalias() += c * Xpow_;
    Q11_.noalias() += (sign * c) * Xpow_;
  }
  lu_x_.compute(Q11_);
  E11_.noalias() = lu_x_.solve(P11_);
  P12_ -= Q12_;
  E12_.noalias() = lu_x_.solve(P12_);
  for (int i = 0; i < s; ++i) {
    W_ = E12_;
    W_.noalias() += E11_ * E12_;
    E12_.swap(W_);
    W_.noalias() = E11_ * E11_;
    E11_.swap(W_);
  }
  return E11_.allFinite() && E12_.allFinite();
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
