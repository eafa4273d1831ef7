#include "nmpc/integrate/zoh_discretization.hpp"

#include <cmath>

namespace nmpc {

ZohDiscretization::ZohDiscretization(int nx, int nu) : nx_(nx), nu_(nu), lu_(2 * nx) {
  if (nx < 1 || nu < 0) throw SetupError("ZohDiscretization: nx must be >= 1 and nu >= 0");
  const int n = 2 * nx;
  M_.setZero(n, n);
  X_.setZero(n, n);
  P_.setZero(n, n);
  Q_.setZero(n, n);
  T_.setZero(n, n);
  E_.setZero(n, n);
  R_.setZero(n, n);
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

bool ZohDiscretization::discretize(const Eigen::Ref<const Matrix>& A, const Eigen::Ref<const Matrix>& B,
                                   const Eigen::Ref<const Vector>& e, double Ts, Eigen::Ref<Matrix> Ad,
                                   Eigen::Ref<Matrix> Bd, Eigen::Ref<Vector> fd) {
  M_.setZero();
  M_.topLeftCorner(nx_, nx_) = Ts * A;
  M_.topRightCorner(nx_, nx_).setIdentity();
  M_.topRightCorner(nx_, nx_) *= Ts;
  if (!expm(M_, R_)) return false;
  Ad = R_.topLeftCorner(nx_, nx_);
  Bd.noalias() = R_.topRightCorner(nx_, nx_) * B;
  fd.noalias() = R_.topRightCorner(nx_, nx_) * e;
  return Ad.allFinite() && Bd.allFinite() && fd.allFinite();
}

}  // namespace nmpc
