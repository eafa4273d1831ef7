#include "nmpc/qp/ocp_qp_nlp.hpp"

#include <algorithm>
#include <string>

namespace nmpc {

namespace {

bool same_dims(const OcpQpDims& a, const OcpQpDims& b) {
  return a.N == b.N && a.nx == b.nx && a.nu == b.nu && a.nbx == b.nbx && a.nbu == b.nbu &&
         a.ng == b.ng && a.x0_fixed == b.x0_fixed;
}

int as_int(Index i) { return static_cast<int>(i); }

}  // namespace

OcpQpNlp::OcpQpNlp(const OcpQp& qp) : qp_(qp) {
  qp_.validate();
  build();
  set_bounds();
}

void OcpQpNlp::update(const OcpQp& qp) {
  if (!same_dims(qp.dims, qp_.dims)) {
    throw SetupError("OcpQpNlp::update: the QP's dims differ from those given to the constructor");
  }
  qp.validate();
  qp_ = qp;
  set_bounds();
}

void OcpQpNlp::build() {
  const OcpQpDims& d = qp_.dims;
  const Index N = d.N;
  const bool fixed = d.x0_fixed;
  ox_.assign(N + 1, -1);
  ou_.assign(N + 1, 0);
  od_.assign(N + 1, 0);
  og_.assign(N + 1, 0);
  nw_ = 0;
  nc_ = 0;
  for (Index k = 0; k <= N; ++k) {
    if (!(k == 0 && fixed)) {
      ox_[k] = nw_;
      nw_ += d.nx[k];
    }
    ou_[k] = nw_;
    nw_ += d.nu[k];
    od_[k] = nc_;
    if (k < N) nc_ += d.nx[k + 1];
    og_[k] = nc_;
    nc_ += d.ng[k];
  }
  jac_ = SparsityPattern{};
  hess_ = SparsityPattern{};
  // Entry order here is the order eval_jacobian / eval_hessian write values in.
  for (Index k = 0; k <= N; ++k) {
    const Index nx = d.nx[k], nu = d.nu[k];
    const bool has_x = ox_[k] >= 0;
    if (k < N) {
      const Index nx1 = d.nx[k + 1];
      if (has_x)
        for (Index j = 0; j < nx; ++j)
          for (Index i = 0; i < nx1; ++i) jac_.push(as_int(od_[k] + i), as_int(ox_[k] + j));
      for (Index j = 0; j < nu; ++j)
        for (Index i = 0; i < nx1; ++i) jac_.push(as_int(od_[k] + i), as_int(ou_[k] + j));
      for (Index i = 0; i < nx1; ++i) jac_.push(as_int(od_[k] + i), as_int(ox_[k + 1] + i));
    }
    if (has_x)
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < d.ng[k]; ++i) jac_.push(as_int(og_[k] + i), as_int(ox_[k] + j));
    for (Index j = 0; j < nu; ++j)
      for (Index i = 0; i < d.ng[k]; ++i) jac_.push(as_int(og_[k] + i), as_int(ou_[k] + j));
    // Hessian, lower triangle: Q (x-x), S (u-x: u follows x in w, so row > column), R (u-u).
    if (has_x) {
      for (Index j = 0; j < nx; ++j)
        for (Index i = j; i < nx; ++i) hess_.push(as_int(ox_[k] + i), as_int(ox_[k] + j));
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < nu; ++i) hess_.push(as_int(ou_[k] + i), as_int(ox_[k] + j));
    }
    for (Index j = 0; j < nu; ++j)
      for (Index i = j; i < nu; ++i) hess_.push(as_int(ou_[k] + i), as_int(ou_[k] + j));
  }
  w_lb_.resize(nw_);
  w_ub_.resize(nw_);
  g_lb_.resize(nc_);
  g_ub_.resize(nc_);
}

void OcpQpNlp::set_bounds() {
  const OcpQpDims& d = qp_.dims;
  const Index N = d.N;
  w_lb_.setConstant(-kInf);
  w_ub_.setConstant(kInf);
  for (Index k = 0; k <= N; ++k) {
    for (Index i = 0; i < d.nbu[k]; ++i) {
      w_lb_[ou_[k] + qp_.idxbu[k][i]] = qp_.lbu[k][i];
      w_ub_[ou_[k] + qp_.idxbu[k][i]] = qp_.ubu[k][i];
    }
    // With x0 fixed, x_0 is not a variable and its bounds are dropped (ocp_qp.hpp).
    if (ox_[k] >= 0) {
      for (Index i = 0; i < d.nbx[k]; ++i) {
        w_lb_[ox_[k] + qp_.idxbx[k][i]] = qp_.lbx[k][i];
        w_ub_[ox_[k] + qp_.idxbx[k][i]] = qp_.ubx[k][i];
      }
    }
    const bool fixed0 = ox_[k] < 0;
    if (k < N) {
      Vector c = -qp_.b[k];
      if (fixed0) c.noalias() -= qp_.A[k] * qp_.x0;
      g_lb_.segment(od_[k], d.nx[k + 1]) = c;
      g_ub_.segment(od_[k], d.nx[k + 1]) = c;
    }
    if (d.ng[k] > 0) {
      Vector shift = Vector::Zero(d.ng[k]);
      if (fixed0) shift = qp_.C[k] * qp_.x0;
      g_lb_.segment(og_[k], d.ng[k]) = qp_.lg[k] - shift;  // -inf - finite stays -inf
      g_ub_.segment(og_[k], d.ng[k]) = qp_.ug[k] - shift;
    }
  }
}

Vector OcpQpNlp::stage_x(const ConstVectorRef& w, Index k) const {
  if (ox_[k] < 0) return qp_.x0;
  return w.segment(ox_[k], qp_.dims.nx[k]);
}

bool OcpQpNlp::eval_objective(ConstVectorRef w, double& f) {
  f = 0.0;
  for (Index k = 0; k <= qp_.dims.N; ++k) {
    const Vector x = stage_x(w, k);
    const auto u = w.segment(ou_[k], qp_.dims.nu[k]);
    f += 0.5 * x.dot(qp_.Q[k] * x) + u.dot(qp_.S[k] * x) + 0.5 * u.dot(qp_.R[k] * u) +
         qp_.q[k].dot(x) + qp_.r[k].dot(u);
  }
  return std::isfinite(f);
}

bool OcpQpNlp::eval_gradient(ConstVectorRef w, VectorRef grad) {
  gradient(w, grad);
  return grad.allFinite();
}

void OcpQpNlp::gradient(const ConstVectorRef& w, VectorRef grad) const {
  for (Index k = 0; k <= qp_.dims.N; ++k) {
    const Vector x = stage_x(w, k);
    const auto u = w.segment(ou_[k], qp_.dims.nu[k]);
    if (ox_[k] >= 0) {
      grad.segment(ox_[k], qp_.dims.nx[k]) =
          qp_.Q[k] * x + qp_.S[k].transpose() * u + qp_.q[k];
    }
    grad.segment(ou_[k], qp_.dims.nu[k]) = qp_.R[k] * u + qp_.S[k] * x + qp_.r[k];
  }
}

bool OcpQpNlp::eval_constraints(ConstVectorRef w, VectorRef g) {
  const OcpQpDims& d = qp_.dims;
  for (Index k = 0; k <= d.N; ++k) {
    const auto u = w.segment(ou_[k], d.nu[k]);
    const bool has_x = ox_[k] >= 0;
    if (k < d.N) {
      Vector c = qp_.B[k] * u - w.segment(ox_[k + 1], d.nx[k + 1]);
      if (has_x) c.noalias() += qp_.A[k] * w.segment(ox_[k], d.nx[k]);
      g.segment(od_[k], d.nx[k + 1]) = c;
    }
    if (d.ng[k] > 0) {
      Vector c = qp_.D[k] * u;
      if (has_x) c.noalias() += qp_.C[k] * w.segment(ox_[k], d.nx[k]);
      g.segment(og_[k], d.ng[k]) = c;
    }
  }
  return g.allFinite();
}

bool OcpQpNlp::eval_jacobian(ConstVectorRef, VectorRef values) {
  const OcpQpDims& d = qp_.dims;
  Index n = 0;
  auto put = [&](const Matrix& m) {
    for (Index j = 0; j < m.cols(); ++j)
      for (Index i = 0; i < m.rows(); ++i) values[n++] = m(i, j);
  };
  for (Index k = 0; k <= d.N; ++k) {
    const bool has_x = ox_[k] >= 0;
    if (k < d.N) {
      if (has_x) put(qp_.A[k]);
      put(qp_.B[k]);
      for (Index i = 0; i < d.nx[k + 1]; ++i) values[n++] = -1.0;
    }
    if (has_x) put(qp_.C[k]);
    put(qp_.D[k]);
  }
  return true;
}

bool OcpQpNlp::eval_hessian(ConstVectorRef, double obj_factor, ConstVectorRef, VectorRef values) {
  // The constraints are linear: only the objective contributes.
  const OcpQpDims& d = qp_.dims;
  Index n = 0;
  for (Index k = 0; k <= d.N; ++k) {
    const Index nx = d.nx[k], nu = d.nu[k];
    if (ox_[k] >= 0) {
      for (Index j = 0; j < nx; ++j)
        for (Index i = j; i < nx; ++i) values[n++] = obj_factor * qp_.Q[k](i, j);
      for (Index j = 0; j < nx; ++j)
        for (Index i = 0; i < nu; ++i) values[n++] = obj_factor * qp_.S[k](i, j);
    }
    for (Index j = 0; j < nu; ++j)
      for (Index i = j; i < nu; ++i) values[n++] = obj_factor * qp_.R[k](i, j);
  }
  return true;
}

Vector OcpQpNlp::pack(const OcpQpSolution& sol) const {
  if (!sol.matches(qp_.dims)) throw SetupError("OcpQpNlp::pack: solution does not match dims");
  Vector w(nw_);
  for (Index k = 0; k <= qp_.dims.N; ++k) {
    if (ox_[k] >= 0) w.segment(ox_[k], qp_.dims.nx[k]) = sol.x[k];
    w.segment(ou_[k], qp_.dims.nu[k]) = sol.u[k];
  }
  return w;
}

void OcpQpNlp::solution_from_nlp(const Vector& w, const Vector& lambda, OcpQpSolution& sol) const {
  const OcpQpDims& d = qp_.dims;
  if (w.size() != nw_ || lambda.size() != nc_) {
    throw SetupError("OcpQpNlp::solution_from_nlp: w has " + std::to_string(w.size()) +
                     " entries (expected " + std::to_string(nw_) + "), lambda " +
                     std::to_string(lambda.size()) + " (expected " + std::to_string(nc_) + ")");
  }
  if (!sol.matches(d)) sol.resize(d);
  const ConstVectorRef wr(w);
  for (Index k = 0; k <= d.N; ++k) {
    sol.x[k] = stage_x(wr, k);
    sol.u[k] = w.segment(ou_[k], d.nu[k]);
    if (k < d.N) sol.pi[k] = lambda.segment(od_[k], d.nx[k + 1]);
    for (Index i = 0; i < d.ng[k]; ++i) {
      const double l = lambda[og_[k] + i];
      sol.lam_lg[k][i] = std::max(-l, 0.0);
      sol.lam_ug[k][i] = std::max(l, 0.0);
    }
  }
  // IPOPT's stationarity is grad f + J' lambda - z_L + z_U = 0; z_L - z_U at a box-bounded
  // component is therefore the residual grad f + J' lambda there (= lam_l - lam_u).
  Vector res(nw_);
  gradient(wr, res);
  for (Index k = 0; k <= d.N; ++k) {
    const bool has_x = ox_[k] >= 0;
    if (k < d.N) {
      const auto pk = lambda.segment(od_[k], d.nx[k + 1]);
      if (has_x) res.segment(ox_[k], d.nx[k]).noalias() += qp_.A[k].transpose() * pk;
      res.segment(ou_[k], d.nu[k]).noalias() += qp_.B[k].transpose() * pk;
      res.segment(ox_[k + 1], d.nx[k + 1]) -= pk;
    }
    if (d.ng[k] > 0) {
      const auto lk = lambda.segment(og_[k], d.ng[k]);
      if (has_x) res.segment(ox_[k], d.nx[k]).noalias() += qp_.C[k].transpose() * lk;
      res.segment(ou_[k], d.nu[k]).noalias() += qp_.D[k].transpose() * lk;
    }
  }
  auto split = [](double r, double lb, double ub, double& lam_l, double& lam_u) {
    lam_l = std::isfinite(lb) ? std::max(r, 0.0) : 0.0;
    lam_u = std::isfinite(ub) ? std::max(-r, 0.0) : 0.0;
  };
  for (Index k = 0; k <= d.N; ++k) {
    for (Index i = 0; i < d.nbu[k]; ++i) {
      split(res[ou_[k] + qp_.idxbu[k][i]], qp_.lbu[k][i], qp_.ubu[k][i], sol.lam_lbu[k][i],
            sol.lam_ubu[k][i]);
    }
    for (Index i = 0; i < d.nbx[k]; ++i) {
      if (ox_[k] < 0) {
        sol.lam_lbx[k][i] = 0.0;
        sol.lam_ubx[k][i] = 0.0;
        continue;
      }
      split(res[ox_[k] + qp_.idxbx[k][i]], qp_.lbx[k][i], qp_.ubx[k][i], sol.lam_lbx[k][i],
            sol.lam_ubx[k][i]);
    }
  }
}

}  // namespace nmpc
