// OcpQpNlp: an OcpQp presented as an NlpProblem, so that a general NLP solver (IPOPT) can solve
// the same QP that RiccatiIpm solves: as a solver option of the successive-linearization method,
// and as the test oracle of RiccatiIpm.
//
// Variables w, stage by stage: [x_0, u_0, x_1, u_1, ..., x_N, u_N], without x_0 when x0 is fixed.
// Constraints, stage by stage: [dynamics_k (nx[k+1] rows, k < N), general_k (ng[k] rows)], with
//   dynamics_k(w) = A_k x_k + B_k u_k - x_{k+1}   in [-b_k, -b_k]   (A_0 x0 moved to the bound)
//   general_k(w)  = C_k x_k + D_k u_k             in [lg_k, ug_k]   (C_0 x0 moved to the bounds)
// Box bounds are variable bounds. Jacobian and Hessian patterns hold every entry of the dense
// stage blocks (zeros included), so the pattern does not depend on the data.
//
//     OcpQpNlp nlp(qp);
//     IpoptSolver ipopt({.tolerance = 1e-10});
//     NlpResult r = ipopt.solve(nlp, nlp.pack(guess));
//     OcpQpSolution sol(qp.dims);
//     nlp.solution_from_nlp(r.w, r.lambda, sol);   // x, u, pi, all lam_*
//
// Common mistakes: IPOPT's lambda for a two-sided constraint is lam_u - lam_l (positive when the
// upper side is active); solution_from_nlp splits it, and recovers the box multipliers, which an
// NlpResult does not carry, from the stationarity of the Lagrangian. update() takes new data of
// the same dims; a QP of other dims needs a new OcpQpNlp.
#pragma once

#include "nmpc/nlp/nlp_problem.hpp"
#include "nmpc/qp/ocp_qp.hpp"

#include <vector>

namespace nmpc {

class OcpQpNlp : public NlpProblem {
 public:
  /// Copies and validates `qp` (SetupError if invalid) and builds the patterns and bounds.
  explicit OcpQpNlp(const OcpQp& qp);

  /// Replaces the data by `qp`, which must have the same dims (SetupError otherwise).
  void update(const OcpQp& qp);

  const OcpQp& qp() const { return qp_; }

  Index num_variables() const override { return nw_; }
  Index num_constraints() const override { return nc_; }
  const Vector& variable_lower() const override { return w_lb_; }
  const Vector& variable_upper() const override { return w_ub_; }
  const Vector& constraint_lower() const override { return g_lb_; }
  const Vector& constraint_upper() const override { return g_ub_; }
  bool eval_objective(ConstVectorRef w, double& f) override;
  bool eval_gradient(ConstVectorRef w, VectorRef grad) override;
  bool eval_constraints(ConstVectorRef w, VectorRef g) override;
  const SparsityPattern& jacobian_pattern() const override { return jac_; }
  bool eval_jacobian(ConstVectorRef w, VectorRef values) override;
  const SparsityPattern& hessian_pattern() const override { return hess_; }
  bool eval_hessian(ConstVectorRef w, double obj_factor, ConstVectorRef lambda,
                    VectorRef values) override;

  /// The NLP vector w (num_variables()) of the primal part of `sol` (sized for the QP's dims).
  Vector pack(const OcpQpSolution& sol) const;

  /// Fills `sol` (resized to the QP's dims) from an NLP primal-dual point: x, u from w (x_0 = x0
  /// when fixed); pi and lam_lg / lam_ug from lambda (num_constraints()); lam_lbx ... lam_ubu
  /// from the stationarity residual grad f + J' lambda at the box-bounded components.
  void solution_from_nlp(const Vector& w, const Vector& lambda, OcpQpSolution& sol) const;

 private:
  void build();
  void set_bounds();
  // Stage views of w: x_k (the fixed x0 for k = 0 when x0 is fixed) and u_k.
  Vector stage_x(const ConstVectorRef& w, Index k) const;
  void gradient(const ConstVectorRef& w, VectorRef grad) const;

  OcpQp qp_;
  Index nw_ = 0, nc_ = 0;
  std::vector<Index> ox_, ou_;  // offsets of x_k (-1 when fixed) and u_k in w
  std::vector<Index> od_, og_;  // offsets of dynamics_k and general_k rows in g
  Vector w_lb_, w_ub_, g_lb_, g_ub_;
  SparsityPattern jac_, hess_;
};

}  // namespace nmpc
