// DirectCollocation: direct collocation with a Lagrange basis (paper, 3.2). Interval k holds the
// mesh state x_k = x_{k,0} and d collocation states x_{k,1..d}; its dynamics block is
//     h f(x_{k,j}, u_k) - sum_r C(r, j) x_{k,r} = 0,   j = 1..d        (collocation)
//     x_{k+1} - sum_r D(r) x_{k,r} = 0                                (continuity)
// with h = Ts and C, D from CollocationScheme. The stage cost sits at the mesh points (the authors'
// code) or, as an option, is the quadrature sum_j B(j) l(x_{k,j}, u_k) over the interval's points.
// State bounds apply at the collocation points too.
//
//     DirectCollocation dc(problem, {.degree = 3, .points = CollocationPoints::Legendre});
//
// Common mistakes: the quadrature cost is an average over the interval, not an integral: it keeps
// the same scale as the mesh-point cost, so the weights need no rescaling between the two.
#pragma once

#include "nmpc/transcribe/collocation_scheme.hpp"
#include "nmpc/transcribe/transcription.hpp"

namespace nmpc {

enum class CollocationCost {
  MeshPoints,  ///< l(x_k, u_k) per interval (the authors' code)
  Quadrature,  ///< sum_j B(j) l(x_{k,j}, u_k) per interval
};
CollocationCost parse_collocation_cost(const std::string& word);
const char* to_string(CollocationCost cost);

struct DirectCollocationOptions {
  int degree = 3;                                     ///< d, 1..9
  CollocationPoints points = CollocationPoints::Legendre;
  CollocationCost cost = CollocationCost::MeshPoints;
};

class DirectCollocation final : public Transcription {
 public:
  DirectCollocation(const OcpProblem& problem, const DirectCollocationOptions& options);
  const char* method_name() const override { return "collocation"; }
  const CollocationScheme& scheme() const { return scheme_; }
  const DirectCollocationOptions& options() const { return options_; }
  /// Offset of point j (0 = mesh state, 1..d = collocation states) of interval k.
  Index point_offset(int k, int j) const { return j == 0 ? state_offset(k) : extra_state_offset(k, j - 1); }

 protected:
  void dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const override;
  bool eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) override;
  bool eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) override;
  /// The model's Jacobian at each collocation point gives its value too: one pass for both.
  bool eval_dynamics_and_jacobian(int k, ConstVectorRef w, VectorRef g_block, MatrixMap J) override;
  void dynamics_hessian_structure(int k) override;
  bool eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda_block, MatrixMap H) override;
  double cost_weight(int j) const override;
  double extra_state_time(int j) const override;

 private:
  DirectCollocationOptions options_;
  CollocationScheme scheme_;
  std::vector<std::vector<Index>> hess_vars_;  ///< [j - 1]: (x_{k,j}, u_k) in the interval's columns
  Vector f_;
  Matrix J_, H_;
  /// Collocation row block j (1..d) of interval k from f_ = f(x_kj, u_k); the continuity rows.
  void collocation_rows(int k, int j, ConstVectorRef w, VectorRef g_block) const;
  void continuity_rows(int k, ConstVectorRef w, VectorRef g_block) const;
  /// The model's entries of collocation row block j from J_ = df/d(x, u) at x_kj.
  void jacobian_rows(int j, MatrixMap J) const;
};

}  // namespace nmpc
