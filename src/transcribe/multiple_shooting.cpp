#include "nmpc/transcribe/multiple_shooting.hpp"

namespace nmpc {

MultipleShooting::MultipleShooting(const OcpProblem& problem, const MultipleShootingOptions& options)
    : Transcription(problem, 0, problem.nx()), options_(options) {
  if (options_.rk4_steps < 1)
    throw SetupError("multiple_shooting.rk4_steps: must be >= 1, got " + std::to_string(options_.rk4_steps));
  phi_.resize(nx_);
  J_.resize(nx_, nx_ + nu_);
  H_.resize(nx_ + nu_, nx_ + nu_);
  finish_setup();
  // The defect's -I on x_{k+1}, written once (eval_dynamics_jacobian writes dPhi/dx, dPhi/du).
  for (int k = 0; k < N_; ++k)
    for (int r = 0; r < nx_; ++r) dynamics_jacobian_mut(k)(r, local_next_state() + r) = -1.0;
}

void MultipleShooting::dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const {
  // Dense [dPhi/dx, dPhi/du] (x_k and u_k are adjacent), then -I on x_{k+1}.
  (void)k;  // every interval alike
  for (int r = 0; r < nx_; ++r)
    for (int c = 0; c < nx_ + nu_; ++c) entries.emplace_back(r, c);
  for (int r = 0; r < nx_; ++r) entries.emplace_back(r, local_next_state() + r);
}

bool MultipleShooting::eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) {
  const bool ok = problem_.model->rk4(w.segment(state_offset(k), nx_), w.segment(control_offset(k), nu_),
                                      problem_.Ts, options_.rk4_steps, phi_);
  g_block = phi_ - w.segment(state_offset(k + 1), nx_);
  return ok;
}

bool MultipleShooting::eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) {
  const bool ok = problem_.model->rk4_jacobian(w.segment(state_offset(k), nx_),
                                               w.segment(control_offset(k), nu_), problem_.Ts,
                                               options_.rk4_steps, phi_, J_);
  J.leftCols(nx_ + nu_) = J_;
  return ok;
}

bool MultipleShooting::eval_dynamics_and_jacobian(int k, ConstVectorRef w, VectorRef g_block, MatrixMap J) {
  const bool ok = eval_dynamics_jacobian(k, w, J);  // phi_ holds Phi(x_k, u_k)
  g_block = phi_ - w.segment(state_offset(k + 1), nx_);
  return ok;
}

bool MultipleShooting::rollout(ConstVectorRef x, ConstVectorRef u, double fraction, VectorRef x_end) const {
  return problem_.model->rk4(x, u, fraction * problem_.Ts, options_.rk4_steps, x_end) && x_end.allFinite();
}

void MultipleShooting::dynamics_hessian_structure(int k) {
  hess_vars_ = point_and_control(0);  // (x_k, u_k): adjacent
  declare_hessian_block(k, hess_vars_);
}

bool MultipleShooting::eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda_block, MatrixMap H) {
  const bool ok = problem_.model->rk4_hessian(w.segment(state_offset(k), nx_),
                                              w.segment(control_offset(k), nu_), problem_.Ts,
                                              options_.rk4_steps, lambda_block, H_);
  add_lower(H, hess_vars_, H_, 1.0);
  return ok;
}

}  // namespace nmpc
