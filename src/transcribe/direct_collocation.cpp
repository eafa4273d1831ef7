#include "nmpc/transcribe/direct_collocation.hpp"

namespace nmpc {

CollocationCost parse_collocation_cost(const std::string& word) {
  if (word == "mesh-points") return CollocationCost::MeshPoints;
  if (word == "quadrature") return CollocationCost::Quadrature;
  throw SetupError("collocation cost must be \"mesh-points\" or \"quadrature\", got \"" + word + "\"");
}

const char* to_string(CollocationCost cost) {
  return cost == CollocationCost::MeshPoints ? "mesh-points" : "quadrature";
}

DirectCollocation::DirectCollocation(const OcpProblem& problem, const DirectCollocationOptions& options)
    : Transcription(problem, options.degree, (options.degree + 1) * problem.nx()),
      options_(options),
      scheme_(options.degree, options.points) {
  f_.resize(nx_);
  J_.resize(nx_, nx_ + nu_);
  H_.resize(nx_ + nu_, nx_ + nu_);
  for (int j = 1; j <= scheme_.d; ++j) hess_vars_.push_back(point_and_control(local_point(j)));
  finish_setup();
  // The dynamics Jacobian's constant entries, written once (as finish_setup writes the linear
  // rows'): -C(r, j) I on the points other than x_kj, and the continuity rows
  // x_{k+1} - sum_r D_r x_kr. eval_dynamics_jacobian writes the model's entries only.
  const int d = scheme_.d;
  for (int k = 0; k < N_; ++k) {
    MatrixMap J = dynamics_jacobian_mut(k);
    for (int j = 1; j <= d; ++j)
      for (int i = 0; i < nx_; ++i)
        for (int r = 0; r <= d; ++r)
          if (r != j) J((j - 1) * nx_ + i, local_point(r) + i) = -scheme_.C(r, j);
    for (int i = 0; i < nx_; ++i) {
      J(d * nx_ + i, local_next_state() + i) = 1.0;
      for (int r = 0; r <= d; ++r) J(d * nx_ + i, local_point(r) + i) = -scheme_.D[r];
    }
  }
}

double DirectCollocation::cost_weight(int j) const {
  if (options_.cost == CollocationCost::MeshPoints) return j == 0 ? 1.0 : 0.0;
  return scheme_.B[j];
}

double DirectCollocation::extra_state_time(int j) const { return scheme_.tau[j + 1]; }

void DirectCollocation::dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const {
  (void)k;  // every interval alike
  const int d = scheme_.d;
  for (int j = 1; j <= d; ++j) {
    const int row0 = (j - 1) * nx_;
    for (int i = 0; i < nx_; ++i) {
      // h df/dx - C(j, j) I on x_kj, h df/du on u_k, then -C(r, j) I on the other points.
      for (int c = 0; c < nx_; ++c) entries.emplace_back(row0 + i, local_point(j) + c);
      for (int c = 0; c < nu_; ++c) entries.emplace_back(row0 + i, local_control() + c);
      for (int r = 0; r <= d; ++r)
        if (r != j) entries.emplace_back(row0 + i, local_point(r) + i);
    }
  }
  const int row0 = d * nx_;
  for (int i = 0; i < nx_; ++i) {
    entries.emplace_back(row0 + i, local_next_state() + i);
    for (int r = 0; r <= d; ++r) entries.emplace_back(row0 + i, local_point(r) + i);
  }
}

void DirectCollocation::collocation_rows(int k, int j, ConstVectorRef w, VectorRef g_block) const {
  // h f(x_kj, u_k) - sum_r C(r, j) x_kr, entry by entry (the order of Eigen's expression).
  double* row = g_block.data() + (j - 1) * nx_;
  const double h = problem_.Ts;
  for (int i = 0; i < nx_; ++i) row[i] = h * f_[i];
  for (int r = 0; r <= scheme_.d; ++r) {
    const double c = scheme_.C(r, j);
    const double* x = w.data() + point_offset(k, r);
    for (int i = 0; i < nx_; ++i) row[i] -= c * x[i];
  }
}

void DirectCollocation::continuity_rows(int k, ConstVectorRef w, VectorRef g_block) const {
  // x_{k+1} - sum_r D_r x_kr.
  double* cont = g_block.data() + scheme_.d * nx_;
  const double* next = w.data() + state_offset(k + 1);
  for (int i = 0; i < nx_; ++i) cont[i] = next[i];
  for (int r = 0; r <= scheme_.d; ++r) {
    const double dr = scheme_.D[r];
    const double* x = w.data() + point_offset(k, r);
    for (int i = 0; i < nx_; ++i) cont[i] -= dr * x[i];
  }
}

void DirectCollocation::jacobian_rows(int j, MatrixMap J) const {
  // The model's entries; the constant ones were written at construction.
  const double h = problem_.Ts;
  const int row0 = (j - 1) * nx_;
  const Index point = local_point(j), control = local_control();
  for (int c = 0; c < nx_; ++c)
    for (int i = 0; i < nx_; ++i) J(row0 + i, point + c) = h * J_(i, c) - (i == c ? scheme_.C(j, j) : 0.0);
  for (int c = 0; c < nu_; ++c)
    for (int i = 0; i < nx_; ++i) J(row0 + i, control + c) = h * J_(i, nx_ + c);
}

bool DirectCollocation::eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) {
  bool ok = true;
  for (int j = 1; j <= scheme_.d; ++j) {
    ok = problem_.model->eval(w.segment(point_offset(k, j), nx_), w.segment(control_offset(k), nu_), f_) && ok;
    collocation_rows(k, j, w, g_block);
  }
  continuity_rows(k, w, g_block);
  return ok;
}

bool DirectCollocation::eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) {
  bool ok = true;
  for (int j = 1; j <= scheme_.d; ++j) {
    ok = problem_.model->jacobian(w.segment(point_offset(k, j), nx_), w.segment(control_offset(k), nu_),
                                  f_, J_) && ok;
    jacobian_rows(j, J);
  }
  return ok;
}

bool DirectCollocation::eval_dynamics_and_jacobian(int k, ConstVectorRef w, VectorRef g_block, MatrixMap J) {
  bool ok = true;
  for (int j = 1; j <= scheme_.d; ++j) {
    ok = problem_.model->jacobian(w.segment(point_offset(k, j), nx_), w.segment(control_offset(k), nu_),
                                  f_, J_) && ok;
    jacobian_rows(j, J);
    collocation_rows(k, j, w, g_block);
  }
  continuity_rows(k, w, g_block);
  return ok;
}

void DirectCollocation::dynamics_hessian_structure(int k) {
  for (const std::vector<Index>& vars : hess_vars_) declare_hessian_block(k, vars);
}

bool DirectCollocation::eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda_block, MatrixMap H) {
  bool ok = true;
  for (int j = 1; j <= scheme_.d; ++j) {
    ok = problem_.model->hessian(w.segment(point_offset(k, j), nx_), w.segment(control_offset(k), nu_),
                                 lambda_block.segment((j - 1) * nx_, nx_), H_) && ok;
    add_lower(H, hess_vars_[static_cast<std::size_t>(j - 1)], H_, problem_.Ts);
  }
  return ok;
}

}  // namespace nmpc
