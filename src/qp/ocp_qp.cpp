#include "nmpc/qp/ocp_qp.hpp"

#include <cmath>
#include <string>

namespace nmpc {
namespace detail {
namespace {

std::string at_stage(const char* field, Index k) {
  return std::string(field) + "[" + std::to_string(k) + "]";
}

[[noreturn]] void fail(const std::string& what) { throw SetupError("OcpQp: " + what); }

void check_size(const Matrix& m, Index rows, Index cols, const char* field, Index k) {
  if (m.rows() != rows || m.cols() != cols) {
    fail(at_stage(field, k) + " is " + std::to_string(m.rows()) + " x " + std::to_string(m.cols()) +
         ", expected " + std::to_string(rows) + " x " + std::to_string(cols));
  }
  if (!m.allFinite()) fail(at_stage(field, k) + " has a non-finite entry");
}

void check_size(const Vector& v, Index n, const char* field, Index k) {
  if (v.size() != n) {
    fail(at_stage(field, k) + " has " + std::to_string(v.size()) + " entries, expected " +
         std::to_string(n));
  }
  if (!v.allFinite()) fail(at_stage(field, k) + " has a non-finite entry");
}

// Bounds may be infinite but never NaN, never lb > ub, and an infinite side must point outwards
// (lb = +inf or ub = -inf would be an infeasible constraint written as data).
void check_bounds(const Vector& lb, const Vector& ub, Index n, const char* lb_field,
                  const char* ub_field, Index k) {
  if (lb.size() != n) {
    fail(at_stage(lb_field, k) + " has " + std::to_string(lb.size()) + " entries, expected " +
         std::to_string(n));
  }
  if (ub.size() != n) {
    fail(at_stage(ub_field, k) + " has " + std::to_string(ub.size()) + " entries, expected " +
         std::to_string(n));
  }
  for (Index i = 0; i < n; ++i) {
    if (std::isnan(lb[i])) fail(at_stage(lb_field, k) + "(" + std::to_string(i) + ") is NaN");
    if (std::isnan(ub[i])) fail(at_stage(ub_field, k) + "(" + std::to_string(i) + ") is NaN");
    if (lb[i] == kInf) fail(at_stage(lb_field, k) + "(" + std::to_string(i) + ") is +inf");
    if (ub[i] == -kInf) fail(at_stage(ub_field, k) + "(" + std::to_string(i) + ") is -inf");
    if (lb[i] > ub[i]) {
      fail(at_stage(lb_field, k) + "(" + std::to_string(i) + ") = " + std::to_string(lb[i]) +
           " > " + at_stage(ub_field, k) + "(" + std::to_string(i) + ") = " +
           std::to_string(ub[i]));
    }
  }
}

void check_index(const std::vector<Index>& idx, Index nb, Index n, const char* field, Index k) {
  if (static_cast<Index>(idx.size()) != nb) {
    fail(at_stage(field, k) + " has " + std::to_string(idx.size()) + " entries, expected " +
         std::to_string(nb));
  }
  for (std::size_t i = 0; i < idx.size(); ++i) {
    if (idx[i] < 0 || idx[i] >= n) {
      fail(at_stage(field, k) + " entry " + std::to_string(i) + " = " + std::to_string(idx[i]) +
           " is out of range 0.." + std::to_string(n - 1));
    }
    for (std::size_t j = 0; j < i; ++j) {
      if (idx[j] == idx[i]) {
        fail(at_stage(field, k) + " repeats index " + std::to_string(idx[i]) +
             " (use a general constraint for a second bound on one component)");
      }
    }
  }
}

std::vector<Index> iota(Index n) {
  std::vector<Index> v(static_cast<std::size_t>(n));
  for (Index i = 0; i < n; ++i) v[static_cast<std::size_t>(i)] = i;
  return v;
}

}  // namespace
}  // namespace detail

OcpQpDims OcpQpDims::uniform(Index N, Index nx, Index nu, bool x0_fixed) {
  OcpQpDims d;
  const auto n = static_cast<std::size_t>(N + 1);
  d.N = N;
  d.nx.assign(n, nx);
  d.nu.assign(n, nu);
  d.nu[n - 1] = 0;
  d.nbx.assign(n, 0);
  d.nbu.assign(n, 0);
  d.ng.assign(n, 0);
  d.x0_fixed = x0_fixed;
  return d;
}

void OcpQpDims::validate() const {
  if (N < 0) throw SetupError("OcpQpDims: N = " + std::to_string(N) + " is negative");
  const auto n = static_cast<std::size_t>(N + 1);
  auto check_len = [&](const std::vector<Index>& v, const char* field) {
    if (v.size() != n) {
      throw SetupError("OcpQpDims: " + std::string(field) + " has " + std::to_string(v.size()) +
                       " entries, expected N + 1 = " + std::to_string(n));
    }
    for (std::size_t k = 0; k < n; ++k) {
      if (v[k] < 0) {
        throw SetupError("OcpQpDims: " + detail::at_stage(field, static_cast<Index>(k)) + " = " +
                         std::to_string(v[k]) + " is negative");
      }
    }
  };
  check_len(nx, "nx");
  check_len(nu, "nu");
  check_len(nbx, "nbx");
  check_len(nbu, "nbu");
  check_len(ng, "ng");
  for (std::size_t k = 0; k < n; ++k) {
    const auto ks = static_cast<Index>(k);
    if (nbx[k] > nx[k]) {
      throw SetupError("OcpQpDims: " + detail::at_stage("nbx", ks) + " = " +
                       std::to_string(nbx[k]) + " exceeds nx = " + std::to_string(nx[k]));
    }
    if (nbu[k] > nu[k]) {
      throw SetupError("OcpQpDims: " + detail::at_stage("nbu", ks) + " = " +
                       std::to_string(nbu[k]) + " exceeds nu = " + std::to_string(nu[k]));
    }
  }
}

OcpQp::OcpQp(const OcpQpDims& d) : dims(d) {
  dims.validate();
  const Index N = d.N;
  const auto n = static_cast<std::size_t>(N + 1);
  A.resize(n - 1);
  B.resize(n - 1);
  b.resize(n - 1);
  for (std::size_t k = 0; k + 1 < n; ++k) {
    A[k] = Matrix::Zero(d.nx[k + 1], d.nx[k]);
    B[k] = Matrix::Zero(d.nx[k + 1], d.nu[k]);
    b[k] = Vector::Zero(d.nx[k + 1]);
  }
  Q.resize(n);
  S.resize(n);
  R.resize(n);
  q.resize(n);
  r.resize(n);
  idxbx.resize(n);
  lbx.resize(n);
  ubx.resize(n);
  idxbu.resize(n);
  lbu.resize(n);
  ubu.resize(n);
  C.resize(n);
  D.resize(n);
  lg.resize(n);
  ug.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    Q[k] = Matrix::Zero(d.nx[k], d.nx[k]);
    S[k] = Matrix::Zero(d.nu[k], d.nx[k]);
    R[k] = Matrix::Zero(d.nu[k], d.nu[k]);
    q[k] = Vector::Zero(d.nx[k]);
    r[k] = Vector::Zero(d.nu[k]);
    idxbx[k] = detail::iota(d.nbx[k]);
    lbx[k] = Vector::Constant(d.nbx[k], -kInf);
    ubx[k] = Vector::Constant(d.nbx[k], kInf);
    idxbu[k] = detail::iota(d.nbu[k]);
    lbu[k] = Vector::Constant(d.nbu[k], -kInf);
    ubu[k] = Vector::Constant(d.nbu[k], kInf);
    C[k] = Matrix::Zero(d.ng[k], d.nx[k]);
    D[k] = Matrix::Zero(d.ng[k], d.nu[k]);
    lg[k] = Vector::Constant(d.ng[k], -kInf);
    ug[k] = Vector::Constant(d.ng[k], kInf);
  }
  x0 = Vector::Zero(d.nx[0]);
}

void OcpQp::validate() const {
  dims.validate();
  const Index N = dims.N;
  const auto n = static_cast<std::size_t>(N + 1);
  auto check_count = [&](std::size_t have, std::size_t want, const char* field) {
    if (have != want) {
      throw SetupError("OcpQp: " + std::string(field) + " has " + std::to_string(have) +
                       " stages, expected " + std::to_string(want));
    }
  };
  check_count(A.size(), n - 1, "A");
  check_count(B.size(), n - 1, "B");
  check_count(b.size(), n - 1, "b");
  check_count(Q.size(), n, "Q");
  check_count(S.size(), n, "S");
  check_count(R.size(), n, "R");
  check_count(q.size(), n, "q");
  check_count(r.size(), n, "r");
  check_count(idxbx.size(), n, "idxbx");
  check_count(lbx.size(), n, "lbx");
  check_count(ubx.size(), n, "ubx");
  check_count(idxbu.size(), n, "idxbu");
  check_count(lbu.size(), n, "lbu");
  check_count(ubu.size(), n, "ubu");
  check_count(C.size(), n, "C");
  check_count(D.size(), n, "D");
  check_count(lg.size(), n, "lg");
  check_count(ug.size(), n, "ug");
  for (std::size_t kk = 0; kk < n; ++kk) {
    const auto k = static_cast<Index>(kk);
    const Index nx = dims.nx[kk], nu = dims.nu[kk], ng = dims.ng[kk];
    if (kk + 1 < n) {
      const Index nx1 = dims.nx[kk + 1];
      detail::check_size(A[kk], nx1, nx, "A", k);
      detail::check_size(B[kk], nx1, nu, "B", k);
      detail::check_size(b[kk], nx1, "b", k);
    }
    detail::check_size(Q[kk], nx, nx, "Q", k);
    detail::check_size(S[kk], nu, nx, "S", k);
    detail::check_size(R[kk], nu, nu, "R", k);
    detail::check_size(q[kk], nx, "q", k);
    detail::check_size(r[kk], nu, "r", k);
    // Symmetry is checked relative to the entries' size: a Riccati recursion on an asymmetric Q
    // silently solves the problem of (Q + Q')/2, which is almost never what the caller meant.
    if (nx > 0 && (Q[kk] - Q[kk].transpose()).cwiseAbs().maxCoeff() >
                      1e-9 * (1.0 + Q[kk].cwiseAbs().maxCoeff())) {
      detail::fail(detail::at_stage("Q", k) + " is not symmetric");
    }
    if (nu > 0 && (R[kk] - R[kk].transpose()).cwiseAbs().maxCoeff() >
                      1e-9 * (1.0 + R[kk].cwiseAbs().maxCoeff())) {
      detail::fail(detail::at_stage("R", k) + " is not symmetric");
    }
    detail::check_index(idxbx[kk], dims.nbx[kk], nx, "idxbx", k);
    detail::check_bounds(lbx[kk], ubx[kk], dims.nbx[kk], "lbx", "ubx", k);
    detail::check_index(idxbu[kk], dims.nbu[kk], nu, "idxbu", k);
    detail::check_bounds(lbu[kk], ubu[kk], dims.nbu[kk], "lbu", "ubu", k);
    detail::check_size(C[kk], ng, nx, "C", k);
    detail::check_size(D[kk], ng, nu, "D", k);
    detail::check_bounds(lg[kk], ug[kk], ng, "lg", "ug", k);
  }
  if (dims.x0_fixed) detail::check_size(x0, dims.nx[0], "x0", 0);
}

double OcpQp::objective(const std::vector<Vector>& x, const std::vector<Vector>& u) const {
  double f = 0.0;
  for (std::size_t k = 0; k < Q.size(); ++k) {
    f += 0.5 * x[k].dot(Q[k] * x[k]) + u[k].dot(S[k] * x[k]) + 0.5 * u[k].dot(R[k] * u[k]) +
         q[k].dot(x[k]) + r[k].dot(u[k]);
  }
  return f;
}

OcpQpSolution::OcpQpSolution(const OcpQpDims& dims) { resize(dims); }

void OcpQpSolution::resize(const OcpQpDims& d) {
  const auto n = static_cast<std::size_t>(d.N + 1);
  x.resize(n);
  u.resize(n);
  pi.resize(n - 1);
  lam_lbx.resize(n);
  lam_ubx.resize(n);
  lam_lbu.resize(n);
  lam_ubu.resize(n);
  lam_lg.resize(n);
  lam_ug.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    x[k].setZero(d.nx[k]);
    u[k].setZero(d.nu[k]);
    if (k + 1 < n) pi[k].setZero(d.nx[k + 1]);
    lam_lbx[k].setZero(d.nbx[k]);
    lam_ubx[k].setZero(d.nbx[k]);
    lam_lbu[k].setZero(d.nbu[k]);
    lam_ubu[k].setZero(d.nbu[k]);
    lam_lg[k].setZero(d.ng[k]);
    lam_ug[k].setZero(d.ng[k]);
  }
}

bool OcpQpSolution::matches(const OcpQpDims& d) const {
  const auto n = static_cast<std::size_t>(d.N + 1);
  if (x.size() != n || u.size() != n || pi.size() != n - 1 || lam_lbx.size() != n ||
      lam_ubx.size() != n || lam_lbu.size() != n || lam_ubu.size() != n || lam_lg.size() != n ||
      lam_ug.size() != n) {
    return false;
  }
  for (std::size_t k = 0; k < n; ++k) {
    if (x[k].size() != d.nx[k] || u[k].size() != d.nu[k]) return false;
    if (k + 1 < n && pi[k].size() != d.nx[k + 1]) return false;
    if (lam_lbx[k].size() != d.nbx[k] || lam_ubx[k].size() != d.nbx[k]) return false;
    if (lam_lbu[k].size() != d.nbu[k] || lam_ubu[k].size() != d.nbu[k]) return false;
    if (lam_lg[k].size() != d.ng[k] || lam_ug[k].size() != d.ng[k]) return false;
  }
  return true;
}

}  // namespace nmpc
