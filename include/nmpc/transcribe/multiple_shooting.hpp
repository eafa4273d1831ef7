// MultipleShooting: direct multiple shooting (paper, 3.1). The state at every grid point is a
// decision variable and each interval contributes the defect  Phi(x_k, u_k) - x_{k+1} = 0, where
// Phi is M classical RK4 steps of size Ts / M (the authors' code: M = 1). Derivatives of Phi come
// from automatic differentiation through the integrator (Model::rk4_jacobian / rk4_hessian).
//
//     MultipleShooting ms(problem, {.rk4_steps = 1});
//
// Common mistakes: a too coarse integrator (Ts large against the plant's time constants) makes
// Phi unstable and the NLP unsolvable: raise rk4_steps rather than loosen the solver.
#pragma once

#include "nmpc/transcribe/transcription.hpp"

namespace nmpc {

struct MultipleShootingOptions {
  int rk4_steps = 1;  ///< M: RK4 steps per sampling interval
};

class MultipleShooting final : public Transcription {
 public:
  MultipleShooting(const OcpProblem& problem, const MultipleShootingOptions& options);
  const char* method_name() const override { return "multiple-shooting"; }
  const MultipleShootingOptions& options() const { return options_; }

 protected:
  void dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const override;
  bool eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) override;
  bool eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) override;
  /// One RK4 pass with derivatives: its values are those of eval_dynamics' pass (Dual's value).
  bool eval_dynamics_and_jacobian(int k, ConstVectorRef w, VectorRef g_block, MatrixMap J) override;
  void dynamics_hessian_structure(int k) override;
  bool eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda_block, MatrixMap H) override;
  /// Phi itself (rk4_steps over fraction x Ts): the rollout guess has zero defects.
  bool rollout(ConstVectorRef x, ConstVectorRef u, double fraction, VectorRef x_end) const override;

 private:
  MultipleShootingOptions options_;
  std::vector<Index> hess_vars_;  ///< (x_k, u_k) in the interval's columns
  Vector phi_;
  Matrix J_, H_;
};

}  // namespace nmpc
