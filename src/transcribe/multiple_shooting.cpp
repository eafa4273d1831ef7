#include "nmpc/transcribe/multiple_shooting.hpp"

namespace nmpc {

MultipleShooting::MultipleShooting(const OcpProblem& problem, const MultipleShootingOptions& options)
    : Transcription(problem, 0, problem.nx()), options_(options) {
  if (options_.rk4_steps < 1)
    throw SetupError("multiple_shooting.rk4_steps: must be >= 1, got " + std::to_string(options_.rk4_steps));
  phi_.resize(nx_);
  J_.resize(nx_, nx_ + nu_);
  H_.resize(nx_ + nu_, nx_ + nu_);
  hess_tables_.resize(N_);
  finish_setup();
}

void MultipleShooting::dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const {
  // Dense [dPhi/dx, dPhi/du] (x_k and u_k are adjacent), then -I on x_{k+1}.
  for (int r = 0; r < nx_; ++r)
    for (int c = 0; c < nx_ + nu_; ++c) entries.emplace_back(r, state_offset(k) + c);
  for (int r = 0; r < nx_; ++r) entries.emplace_back(r, state_offset(k + 1) + r);
}

bool MultipleShooting::eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) {
  const bool ok = problem_.model->rk4(w.segment(state_offset(k), nx_), w.segment(control_offset(k), nu_),
                                      problem_.Ts, options_.rk4_steps, phi_);
  g_block = phi_ - w.segment(state_offset(k + 1), nx_);
  return ok;
}

bool MultipleShooting::eval_dynamics_jacobian(int k, ConstVectorRef w, double* values) {
  const bool ok = problem_.model->rk4_jacobian(w.segment(state_offset(k), nx_),
                                               w.segment(control_offset(k), nu_), problem_.Ts,
                                               options_.rk4_steps, phi_, J_);
  for (int r = 0; r < nx_; ++r)
    for (int c = 0; c < nx_ + nu_; ++c) *values++ = J_(r, c);
  for (int r = 0; r < nx_; ++r) *values++ = -1.0;
  return ok;
}

void MultipleShooting::dynamics_hessian_structure(int k) {
  std::vector<Index> vars;
  for (int i = 0; i < nx_ + nu_; ++i) vars.push_back(state_offset(k) + i);
  hess_tables_[k] = hessian_block(vars);
}

bool MultipleShooting::eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda_block,
                                             VectorRef values) {
  const bool ok = problem_.model->rk4_hessian(w.segment(state_offset(k), nx_),
                                              w.segment(control_offset(k), nu_), problem_.Ts,
                                              options_.rk4_steps, lambda_block, H_);
  add_block(hess_tables_[k], H_, 1.0, values);
  return ok;
}

}  // namespace nmpc
