// NlpProblem: the general sparse nonlinear program that a transcription hands to an NLP solver.
//
//     minimize  f(w)   subject to   g_lb <= g(w) <= g_ub,   w_lb <= w <= w_ub
//
// It sits between a transcription (multiple shooting, collocation, ...) and a solver (IPOPT, our
// SQP): the transcription implements this interface, the solver consumes it. Derivatives are exact
// (automatic differentiation inside the transcription); the sparsity patterns are fixed after setup
// and given as coordinate (row, col) lists; the Hessian pattern holds the lower triangle only.
//
// Usage sketch:
//     MultipleShooting ms(problem, options);       // implements NlpProblem
//     IpoptSolver ipopt(ipopt_options);
//     NlpResult result = ipopt.solve(ms, w0);
//
// Common mistakes: eval_* return false when the model cannot be evaluated at w (a non-finite value);
// the solver then treats the point as rejected. They never throw.
#pragma once

#include "nmpc/core/types.hpp"

#include <vector>

namespace nmpc {

/// A fixed coordinate-format sparsity pattern: entry i sits at (rows[i], cols[i]).
struct SparsityPattern {
  std::vector<int> rows;
  std::vector<int> cols;
  Index nnz() const { return static_cast<Index>(rows.size()); }
  void push(int row, int col) {
    rows.push_back(row);
    cols.push_back(col);
  }
};

using ConstVectorRef = Eigen::Ref<const Vector>;
using VectorRef = Eigen::Ref<Vector>;

class NlpProblem {
 public:
  virtual ~NlpProblem() = default;

  virtual Index num_variables() const = 0;
  virtual Index num_constraints() const = 0;

  /// Bounds on the variables and on the constraints; -kInf / +kInf where absent, lb == ub fixes.
  virtual const Vector& variable_lower() const = 0;
  virtual const Vector& variable_upper() const = 0;
  virtual const Vector& constraint_lower() const = 0;
  virtual const Vector& constraint_upper() const = 0;

  /// f(w). Returns false if it cannot be evaluated at w.
  virtual bool eval_objective(ConstVectorRef w, double& f) = 0;
  /// grad f(w), of size num_variables().
  virtual bool eval_gradient(ConstVectorRef w, VectorRef grad) = 0;
  /// g(w), of size num_constraints().
  virtual bool eval_constraints(ConstVectorRef w, VectorRef g) = 0;

  /// Pattern of the constraint Jacobian dg/dw.
  virtual const SparsityPattern& jacobian_pattern() const = 0;
  /// Values of dg/dw in the order of jacobian_pattern().
  virtual bool eval_jacobian(ConstVectorRef w, VectorRef values) = 0;

  /// Pattern of the lower triangle of the Hessian of the Lagrangian.
  virtual const SparsityPattern& hessian_pattern() const = 0;
  /// Values of obj_factor * hess f(w) + sum_i lambda_i hess g_i(w), in the order of hessian_pattern().
  virtual bool eval_hessian(ConstVectorRef w, double obj_factor, ConstVectorRef lambda,
                            VectorRef values) = 0;
};

}  // namespace nmpc
