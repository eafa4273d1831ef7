// Our SQP against IPOPT on the same NLPs: multiple shooting and direct collocation (mesh-point and
// quadrature cost), Van der Pol and CSTR, seeded random initial states around each scenario's
// operating region, and a case with active state bounds (collocation-state bounds included).
//
// Both must come back Solved; the SQP's primal solution must equal IPOPT's to 1e-6, scaled per
// variable class (state i, input i) by that class's largest magnitude, and its constraint
// multipliers likewise to 1e-6 of their largest magnitude. Both Hessian options are run. IPOPT
// runs with exact bounds (bound_relax_factor 0) at tolerance 1e-10, so that the difference
// measures our solver, not IPOPT's relaxation.
#include "nmpc/nlp/ipopt_solver.hpp"
#include "nmpc/nlp/sqp_solver.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <gtest/gtest.h>

#include <memory>
#include <random>

namespace nmpc {
namespace {

constexpr double kAgree = 1e-6;

Scenario scenario(const std::string& file) {
  return load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/" + file);
}

std::unique_ptr<Transcription> make(const Scenario& s, int kind) {
  if (kind == 0) return std::make_unique<MultipleShooting>(s.problem, s.controller.multiple_shooting);
  DirectCollocationOptions o = s.controller.collocation;
  o.cost = kind == 1 ? CollocationCost::MeshPoints : CollocationCost::Quadrature;
  return std::make_unique<DirectCollocation>(s.problem, o);
}

// Largest difference of a and b per variable class (each state and input component over every
// point of the horizon, collocation states included), relative to the class's largest |b|.
double scaled_difference(const Transcription& t, const Vector& a, const Vector& b) {
  double worst = 0.0;
  const int points = 1 + t.extra_states();
  for (int i = 0; i < t.nx(); ++i) {
    double scale = 0.0, diff = 0.0;
    for (int k = 0; k <= t.horizon(); ++k) {
      for (int j = 0; j < (k < t.horizon() ? points : 1); ++j) {
        const Index v = t.state_offset(k) + static_cast<Index>(j) * t.nx() + i;
        scale = std::max(scale, std::abs(b[v]));
        diff = std::max(diff, std::abs(a[v] - b[v]));
      }
    }
    worst = std::max(worst, diff / std::max(scale, 1e-300));
  }
  for (int i = 0; i < t.nu(); ++i) {
    double scale = 0.0, diff = 0.0;
    for (int k = 0; k < t.horizon(); ++k) {
      const Index v = t.control_offset(k) + i;
      scale = std::max(scale, std::abs(b[v]));
      diff = std::max(diff, std::abs(a[v] - b[v]));
    }
    worst = std::max(worst, diff / std::max(scale, 1e-300));
  }
  return worst;
}

struct Case {
  const char* file;
  double spread;  // relative perturbation of x0 (absolute for components near zero)
};

// Largest |a - b| over the slacks of the soft state bounds, relative to max(1, largest |b|).
double slack_difference(const Transcription& t, const Vector& a, const Vector& b) {
  double diff = 0.0, scale = 1.0;
  for (int k = 0; k < t.horizon(); ++k) {
    for (int j = 0; j < t.slacks(); ++j) {
      const Index v = t.slack_offset(k) + j;
      diff = std::max(diff, std::abs(a[v] - b[v]));
      scale = std::max(scale, std::abs(b[v]));
    }
  }
  return diff / scale;
}

void compare(const Scenario& s, int kind, SqpHessian hessian, const Vector& x0, const std::string& label) {
  SCOPED_TRACE(label);
  std::unique_ptr<Transcription> t = make(s, kind);
  SqpOptions options;
  options.hessian = hessian;
  SqpSolver sqp(*t, options);
  IpoptSolver ipopt(IpoptOptions{.tolerance = 1e-10, .max_iterations = 300, .bound_relax_factor = 0.0});
  t->set_initial_state(x0, s.problem.us);
  Vector w, lambda, z;
  t->initial_guess(s.controller.initial_guess, nullptr, w);
  const Vector w0 = w;
  const SqpResult r = sqp.solve(w, lambda, z);
  ASSERT_EQ(r.status, SolveStatus::Solved) << r.message;
  EXPECT_LE(r.res_stationarity, options.tol_stationarity);
  EXPECT_LE(r.res_equality, options.tol_equality);
  EXPECT_LE(r.res_inequality, options.tol_inequality);
  EXPECT_LE(r.res_complementarity, options.tol_complementarity);
  const NlpResult ri = ipopt.solve(*t, w0);
  ASSERT_EQ(ri.status, SolveStatus::Solved) << ri.message;
  EXPECT_LT(scaled_difference(*t, w, ri.w), kAgree);
  EXPECT_LT(slack_difference(*t, w, ri.w), kAgree);
  const double lscale = std::max(1.0, ri.lambda.cwiseAbs().maxCoeff());
  EXPECT_LT((lambda - ri.lambda).cwiseAbs().maxCoeff() / lscale, kAgree);
  EXPECT_NEAR(r.objective, ri.objective, kAgree * std::max(1.0, std::abs(ri.objective)));
}

// Our SQP alone from the zero guess at the scenario's x0 (default options); null unless Solved.
std::unique_ptr<Transcription> solve_from_zeros(const Scenario& s, int kind, Vector& w, Vector& lambda, Vector& z) {
  std::unique_ptr<Transcription> t = make(s, kind);
  SqpSolver sqp(*t, {});
  t->set_initial_state(s.x0, s.problem.us);
  t->initial_guess(InitialGuess::Zeros, nullptr, w);
  const SqpResult r = sqp.solve(w, lambda, z);
  EXPECT_EQ(r.status, SolveStatus::Solved) << r.message;
  return r.status == SolveStatus::Solved ? std::move(t) : nullptr;
}

TEST(SqpVsIpopt, SameSolutionOnRandomInitialStates) {
  for (const Case& c : {Case{"vdp.toml", 0.5}, Case{"cstr.toml", 0.1}}) {
    const Scenario s = scenario(c.file);
    std::mt19937 rng(20240611);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    for (int n = 0; n < 3; ++n) {
      Vector x0 = s.x0;
      for (Index i = 0; i < x0.size(); ++i) x0[i] += c.spread * unit(rng) * std::max(1.0, std::abs(x0[i]));
      for (int kind = 0; kind < 3; ++kind)
        for (SqpHessian h : {SqpHessian::Exact, SqpHessian::GaussNewton})
          compare(s, kind, h, x0,
                  std::string(c.file) + " instance " + std::to_string(n) + " kind " + std::to_string(kind) +
                      " " + to_string(h));
    }
  }
}

TEST(SqpVsIpopt, SameSolutionWithActiveStateBounds) {
  // x1 >= -0.15 cuts into the VdP's unconstrained optimum (x1 reaches -0.24 in the first
  // samples), at mesh points and, for collocation, at the collocation points.
  Scenario s = scenario("vdp.toml");
  s.problem.x_min = Vector::Constant(2, -kInf);
  s.problem.x_min[0] = -0.15;
  for (int kind = 0; kind < 3; ++kind) {
    compare(s, kind, SqpHessian::Exact, s.x0, "state bounds, kind " + std::to_string(kind));
    Vector w, lambda, z;
    const std::unique_ptr<Transcription> t = solve_from_zeros(s, kind, w, lambda, z);
    ASSERT_TRUE(t);
    EXPECT_LT(z.minCoeff(), -1e-3) << "a lower state bound is active (z = z_upper - z_lower)";
  }
}

// The VdP with x1 >= -0.2 from x1 = -0.8: infeasible with hard bounds (no input brings x1 inside
// within one sample), solvable with soft ones; every soft row sign and the collocation points'
// rows are exercised (x_max on x2 gives upper rows).
Scenario soft_vdp() {
  Scenario s = scenario("vdp.toml");
  s.problem.x_min = (Vector(2) << -0.2, -kInf).finished();
  s.problem.x_max = (Vector(2) << kInf, 1.5).finished();
  s.problem.soft_state_bounds = true;
  s.x0 << -0.8, 1.0;
  return s;
}

TEST(SqpVsIpopt, SameSolutionWithSoftStateBoundsFromAnInfeasibleStart) {
  const Scenario s = soft_vdp();
  for (int kind = 0; kind < 3; ++kind) {
    for (SqpHessian h : {SqpHessian::Exact, SqpHessian::GaussNewton})
      compare(s, kind, h, s.x0, "soft bounds, kind " + std::to_string(kind) + " " + to_string(h));
    Vector w, lambda, z;
    const std::unique_ptr<Transcription> t = solve_from_zeros(s, kind, w, lambda, z);
    ASSERT_TRUE(t);
    // The bound is violated after the first sample: the slack says by how much.
    const double violation = -0.2 - t->state(w, 1)[0];
    EXPECT_GT(violation, 0.01);
    EXPECT_GE(w[t->slack_offset(0)] + 1e-9, violation);
  }
}

TEST(SqpVsIpopt, SoftStateBoundsGiveTheHardSolutionWhenItIsFeasible) {
  // The active-bound case above (x1 >= -0.15 from the scenario's x0): the exact L1 penalty
  // (1e3, far above the bound's multiplier) recovers the hard solution with zero slacks.
  Scenario hard = scenario("vdp.toml");
  hard.problem.x_min = (Vector(2) << -0.15, -kInf).finished();
  Scenario soft = hard;
  soft.problem.soft_state_bounds = true;
  for (int kind = 0; kind < 3; ++kind) {
    SCOPED_TRACE("kind " + std::to_string(kind));
    Vector wh, ws, lh, ls, zh, zs;
    const std::unique_ptr<Transcription> th = solve_from_zeros(hard, kind, wh, lh, zh);
    const std::unique_ptr<Transcription> ts = solve_from_zeros(soft, kind, ws, ls, zs);
    ASSERT_TRUE(th && ts);
    Matrix Xh, Uh, Xs, Us;
    th->trajectory(wh, Xh, Uh);
    ts->trajectory(ws, Xs, Us);
    EXPECT_LT((Xh - Xs).cwiseAbs().maxCoeff(), kAgree);
    EXPECT_LT((Uh - Us).cwiseAbs().maxCoeff(), kAgree);
    EXPECT_LT(Xh.col(0).minCoeff(), -0.15 + 1e-6) << "the bound is active";
    for (int k = 0; k < ts->horizon(); ++k) EXPECT_LT(ws[ts->slack_offset(k)], 1e-7) << "interval " << k;
  }
}

// Multiple shooting with every defect doubled, 2 (Phi(x_k, u_k) - x_{k+1}) = 0: the same NLP
// solution, its dynamics multipliers halved, and K_k = -2 I, neither multiple shooting's -I nor
// collocation's [J_cc, 0; J_kc, I], so the SQP eliminates through a full factorization of K
// (SqpSolver's Elimination::General, which no built-in transcription reaches).
class DoubledDefectShooting final : public Transcription {
 public:
  explicit DoubledDefectShooting(const OcpProblem& problem) : Transcription(problem, 0, problem.nx()) {
    phi_.resize(nx_);
    J_.resize(nx_, nx_ + nu_);
    H_.resize(nx_ + nu_, nx_ + nu_);
    finish_setup();
  }
  const char* method_name() const override { return "doubled-defect-shooting"; }

 protected:
  void dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const override {
    (void)k;
    for (int r = 0; r < nx_; ++r)
      for (int c = 0; c < nx_ + nu_; ++c) entries.emplace_back(r, c);
    for (int r = 0; r < nx_; ++r) entries.emplace_back(r, local_next_state() + r);
  }
  bool eval_dynamics(int k, ConstVectorRef w, VectorRef g) override {
    const bool ok = problem_.model->rk4(w.segment(state_offset(k), nx_), w.segment(control_offset(k), nu_),
                                        problem_.Ts, 1, phi_);
    g = 2.0 * (phi_ - w.segment(state_offset(k + 1), nx_));
    return ok;
  }
  bool eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) override {
    const bool ok = problem_.model->rk4_jacobian(w.segment(state_offset(k), nx_),
                                                 w.segment(control_offset(k), nu_), problem_.Ts, 1, phi_, J_);
    J.leftCols(nx_ + nu_) = 2.0 * J_;
    for (int r = 0; r < nx_; ++r) J(r, local_next_state() + r) = -2.0;
    return ok;
  }
  void dynamics_hessian_structure(int k) override {
    vars_ = point_and_control(0);
    declare_hessian_block(k, vars_);
  }
  bool eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda, MatrixMap H) override {
    const bool ok = problem_.model->rk4_hessian(w.segment(state_offset(k), nx_),
                                                w.segment(control_offset(k), nu_), problem_.Ts, 1, lambda, H_);
    add_lower(H, vars_, H_, 2.0);
    return ok;
  }

 private:
  std::vector<Index> vars_;
  Vector phi_;
  Matrix J_, H_;
};

TEST(SqpVsIpopt, AGeneralEliminationGivesTheSameSolution) {
  for (const char* file : {"vdp.toml", "cstr.toml"}) {
    SCOPED_TRACE(file);
    const Scenario s = scenario(file);
    MultipleShootingOptions ms_options;
    ms_options.rk4_steps = 1;
    MultipleShooting ms(s.problem, ms_options);
    DoubledDefectShooting doubled(s.problem);
    for (SqpHessian h : {SqpHessian::Exact, SqpHessian::GaussNewton}) {
      SCOPED_TRACE(to_string(h));
      SqpOptions options;
      options.hessian = h;
      Vector w_ms, l_ms, z_ms, w_2, l_2, z_2;
      for (Transcription* t : {static_cast<Transcription*>(&ms), static_cast<Transcription*>(&doubled)}) {
        t->set_initial_state(s.x0, s.problem.us);
        t->initial_guess(s.controller.initial_guess, nullptr, t == &ms ? w_ms : w_2);
      }
      const Vector w0 = w_2;
      SqpSolver sqp_ms(ms, options), sqp_2(doubled, options);
      ASSERT_EQ(sqp_ms.solve(w_ms, l_ms, z_ms).status, SolveStatus::Solved);
      const SqpResult r = sqp_2.solve(w_2, l_2, z_2);
      ASSERT_EQ(r.status, SolveStatus::Solved) << r.message;
      EXPECT_LT(scaled_difference(doubled, w_2, w_ms), kAgree);
      // The doubled rows' multipliers are half multiple shooting's (the rate rows' the same).
      Vector halved = l_ms;
      for (int k = 0; k < doubled.horizon(); ++k) halved.segment(doubled.constraint_offset(k), doubled.nx()) *= 0.5;
      const double lscale = std::max(1.0, halved.cwiseAbs().maxCoeff());
      EXPECT_LT((l_2 - halved).cwiseAbs().maxCoeff() / lscale, kAgree);
      // And IPOPT on the doubled NLP.
      IpoptSolver ipopt(IpoptOptions{.tolerance = 1e-10, .max_iterations = 300, .bound_relax_factor = 0.0});
      const NlpResult ri = ipopt.solve(doubled, w0);
      ASSERT_EQ(ri.status, SolveStatus::Solved) << ri.message;
      EXPECT_LT(scaled_difference(doubled, w_2, ri.w), kAgree);
    }
  }
}

}  // namespace
}  // namespace nmpc
