// IpoptSolver's reading of IPOPT's return status on two one-variable NLPs: an infeasible one
// with a stationary point of the violation (LOCAL_INFEASIBILITY, which the controller's
// least-violation input relies on) and a feasible one.
#include "nmpc/nlp/ipopt_solver.hpp"

#include <gtest/gtest.h>

namespace nmpc {
namespace {

// min (w - 2)^2  s.t.  w^2 + c = 0: infeasible for c > 0 (the violation w^2 + c is least at w = 0),
// feasible at w = +-sqrt(-c) for c < 0.
class OneVariable final : public NlpProblem {
 public:
  explicit OneVariable(double c) : c_(c), lo_(Vector::Constant(1, -10.0)), hi_(Vector::Constant(1, 10.0)),
                                   gz_(Vector::Zero(1)) {
    jac_.push(0, 0);
    hess_.push(0, 0);
  }
  Index num_variables() const override { return 1; }
  Index num_constraints() const override { return 1; }
  const Vector& variable_lower() const override { return lo_; }
  const Vector& variable_upper() const override { return hi_; }
  const Vector& constraint_lower() const override { return gz_; }
  const Vector& constraint_upper() const override { return gz_; }
  bool eval_objective(ConstVectorRef w, double& f) override {
    f = (w[0] - 2.0) * (w[0] - 2.0);
    return true;
  }
  bool eval_gradient(ConstVectorRef w, VectorRef grad) override {
    grad[0] = 2.0 * (w[0] - 2.0);
    return true;
  }
  bool eval_constraints(ConstVectorRef w, VectorRef g) override {
    g[0] = w[0] * w[0] + c_;
    return true;
  }
  const SparsityPattern& jacobian_pattern() const override { return jac_; }
  bool eval_jacobian(ConstVectorRef w, VectorRef values) override {
    values[0] = 2.0 * w[0];
    return true;
  }
  const SparsityPattern& hessian_pattern() const override { return hess_; }
  bool eval_hessian(ConstVectorRef, double obj_factor, ConstVectorRef lambda, VectorRef values) override {
    values[0] = 2.0 * obj_factor + 2.0 * lambda[0];
    return true;
  }

 private:
  double c_;
  Vector lo_, hi_, gz_;
  SparsityPattern jac_, hess_;
};

TEST(IpoptSolver, APointOfLocalInfeasibilityIsMarked) {
  OneVariable infeasible(1.0);
  IpoptSolver ipopt{IpoptOptions{}};
  NlpResult r;
  ipopt.solve(infeasible, Vector::Constant(1, 1.0), r);
  EXPECT_EQ(r.status, SolveStatus::Infeasible);
  EXPECT_TRUE(r.local_infeasibility);
  EXPECT_EQ(r.message, "Infeasible_Problem_Detected");
  EXPECT_NEAR(r.w[0], 0.0, 1e-4);  // the least violation

  OneVariable feasible(-1.0);
  ipopt.solve(feasible, Vector::Constant(1, 1.0), r);
  EXPECT_EQ(r.status, SolveStatus::Solved);
  EXPECT_FALSE(r.local_infeasibility);  // reset by every solve
  EXPECT_NEAR(r.w[0], 1.0, 1e-8);
}

}  // namespace
}  // namespace nmpc
