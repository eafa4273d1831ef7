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

bool DirectCollocation::eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) {
  const int d = scheme_.d;
  const double h = problem_.Ts;
  bool ok = true;
  for (int j = 1; j <= d; ++j) {
    ok = problem_.model->eval(w.segment(point_offset(k, j), nx_), w.segment(control_offset(k), nu_), f_) && ok;
    auto row = g_block.segment((j - 1) * nx_, nx_);
    row = h * f_;
    for (int r = 0; r <= d; ++r) row -= scheme_.C(r, j) * w.segment(point_offset(k, r), nx_);
  }
  auto cont = g_block.segment(d * nx_, nx_);
  cont = w.segment(state_offset(k + 1), nx_);
  for (int r = 0; r <= d; ++r) cont -= scheme_.D[r] * w.segment(point_offset(k, r), nx_);
  return ok;
}

bool DirectCollocation::eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) {
  const int d = scheme_.d;
  const double h = problem_.Ts;
  bool ok = true;
  for (int j = 1; j <= d; ++j) {
    ok = problem_.model->jacobian(w.segment(point_offset(k, j), nx_), w.segment(control_offset(k), nu_),
                                  f_, J_) && ok;
    // The model's entries; the constant ones were written at construction.
    const int row0 = (j - 1) * nx_;
    const Index point = local_point(j), control = local_control();
    for (int c = 0; c < nx_; ++c)
      for (int i = 0; i < nx_; ++i) J(row0 + i, point + c) = h * J_(i, c) - (i == c ? scheme_.C(j, j) : 0.0);
    for (int c = 0; c < nu_; ++c)
      for (int i = 0; i < nx_; ++i) J(row0 + i, control + c) = h * J_(i, nx_ + c);
  }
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
