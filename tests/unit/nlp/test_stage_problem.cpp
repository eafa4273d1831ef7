// The stage-structured problem layer (nlp/stage_problem.hpp): the transcriptions' block
// evaluations and the sparse gathers allocate nothing after setup, the layout's kinds are checked,
// and a row the SQP's QP cannot hold is refused when the SQP is built (never dropped).
#include "nmpc/nlp/sqp_solver.hpp"
#include "nmpc/scenario/scenario.hpp"
#include "nmpc/transcribe/direct_collocation.hpp"
#include "nmpc/transcribe/multiple_shooting.hpp"
#include "support/no_alloc_guard.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <fstream>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace nmpc {
namespace {

// examples/vdp_keep_out.toml with soft state bounds, a soft path row and a terminal row: every row kind.
Scenario every_row_kind() {
  std::ifstream in(std::string(NMPC_SOURCE_DIR) + "/examples/vdp_keep_out.toml");
  std::stringstream s;
  s << in.rdbuf();
  std::string text = s.str();
  const std::string header = "[constraints]\n";
  text.insert(text.find(header) + header.size(),
              "du_min = [-0.3]\ndu_max = [0.3]\nx_min = [-1.0, -inf]\nx_max = [inf, 1.5]\nsoft_state_bounds = true\n");
  text += "\n[constraints.path.tilt]\nexpr = \"x1 + x2 + 0.1*u^2\"\nmax = 1.2\nsoft = true\n"
          "[constraints.terminal.near_origin]\nexpr = \"x1^2 + x2^2\"\nmax = 0.5\n";
  return parse_scenario(text, "every_row_kind");
}

TEST(StageStructuredNlp, BlockEvaluationsAndTheirGathersAllocateNothingAfterSetup) {
  if (!test::counts_malloc()) GTEST_SKIP() << "allocation counting is not available in this build";
  const Scenario s = every_row_kind();
  std::unique_ptr<Transcription> methods[] = {
      std::make_unique<MultipleShooting>(s.problem, s.controller.multiple_shooting),
      std::make_unique<DirectCollocation>(s.problem, s.controller.collocation)};
  for (auto& t : methods) {
    const auto& rows = t->stage_rows();
    int kinds[5] = {};
    for (const StageRow& r : rows) ++kinds[static_cast<int>(r.kind)];
    EXPECT_EQ(kinds[static_cast<int>(RowKind::Rate)], 1) << t->method_name();
    EXPECT_GT(kinds[static_cast<int>(RowKind::SoftBound)], 0) << t->method_name();
    EXPECT_GT(kinds[static_cast<int>(RowKind::Path)], 0) << t->method_name();
    EXPECT_EQ(t->terminal_row_count(), 1) << t->method_name();
    Vector w, jac(t->jacobian_pattern().nnz()), hess(t->hessian_pattern().nnz());
    t->initial_guess(InitialGuess::Reference, nullptr, w);
    w.array() += 0.1;
    const Vector lambda = Vector::Constant(t->num_constraints(), 0.5);
    test::NoAllocGuard guard;
    EXPECT_TRUE(t->eval_blocks(w, {.jacobian = true, .hessian = true, .obj_factor = 1.0, .lambda = lambda.data()}));
    EXPECT_TRUE(t->eval_blocks(w, {.hessian = true}));
    EXPECT_TRUE(t->eval_jacobian(w, jac));
    EXPECT_TRUE(t->eval_hessian(w, 1.0, lambda, hess));
    EXPECT_EQ(guard.allocations(), 0) << t->method_name();
  }
}

// A stage-structured problem with a chosen row layout and nothing else: the SQP refuses it at
// construction, before any evaluation.
class LayoutOnly final : public StageStructuredNlp {
 public:
  LayoutOnly(int nu, std::vector<StageRow> rows) {
    StageLayout layout;
    layout.nx = 1;
    layout.nu = nu;
    layout.N = 2;
    layout.dynamics_rows = 1;
    layout.rows = std::move(rows);
    set_layout(layout);
    finish_stage_setup();
    lb_ = Vector::Constant(num_variables(), -kInf);
    ub_ = Vector::Constant(num_variables(), kInf);
    glb_ = Vector::Zero(num_constraints());
    gub_ = Vector::Zero(num_constraints());
  }
  const Vector& variable_lower() const override { return lb_; }
  const Vector& variable_upper() const override { return ub_; }
  const Vector& constraint_lower() const override { return glb_; }
  const Vector& constraint_upper() const override { return gub_; }
  bool eval_objective(ConstVectorRef, double&) override { return false; }
  bool eval_gradient(ConstVectorRef, VectorRef) override { return false; }
  bool eval_constraints(ConstVectorRef, VectorRef) override { return false; }
  bool eval_blocks(ConstVectorRef, const BlockRequest&) override { return false; }
  double slack_l1_weight() const override { return 0.0; }

 private:
  Vector lb_, ub_, glb_, gub_;
};

void build_sqp(int nu, const std::vector<StageRow>& rows) {
  LayoutOnly problem(nu, rows);
  SqpSolver sqp(problem, {});
}

// eval_blocks with `constraints` writes what eval_constraints writes, to the bit (the dynamics'
// values from the derivative pass: a Dual's value is the double computation's), with the Jacobian
// blocks of a plain Jacobian request: every row kind here (VdP), the CSTR's exp and divisions and
// the cart-pole's text model (sin, cos, divisions), at points from a fixed seed.
TEST(StageStructuredNlp, ConstraintValuesFromTheJacobianPassAreThoseOfTheValuePass) {
  std::vector<Scenario> scenarios;
  scenarios.push_back(every_row_kind());
  for (const char* file : {"cstr.toml", "cartpole.toml"}) scenarios.push_back(load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/" + file));
  std::mt19937 rng(20261225);
  std::uniform_real_distribution<double> uniform(-0.01, 0.01);
  for (const Scenario& s : scenarios) {
    std::unique_ptr<Transcription> methods[] = {
        std::make_unique<MultipleShooting>(s.problem, s.controller.multiple_shooting),
        std::make_unique<DirectCollocation>(s.problem, s.controller.collocation)};
    for (auto& t : methods) {
      const std::string name = s.name + " " + t->method_name();
      t->set_initial_state(s.x0, s.problem.us);
      Vector w;
      t->initial_guess(InitialGuess::Reference, nullptr, w);
      for (int trial = 0; trial < 5; ++trial) {
        Vector wt = w;
        for (Index i = 0; i < wt.size(); ++i) wt[i] += uniform(rng) * (1.0 + std::abs(wt[i]));
        Vector g(t->num_constraints()), fused = Vector::Constant(t->num_constraints(), -7.0);
        ASSERT_TRUE(t->eval_constraints(wt, g)) << name;
        ASSERT_TRUE(t->eval_blocks(wt, {.jacobian = true}));
        Vector jac(t->jacobian_pattern().nnz()), jac_fused(t->jacobian_pattern().nnz());
        ASSERT_TRUE(t->eval_jacobian(wt, jac)) << name;
        ASSERT_TRUE(t->eval_blocks(wt, {.jacobian = true, .constraints = fused.data()})) << name;
        EXPECT_EQ(fused, g) << name << ", trial " << trial;
        ASSERT_TRUE(t->eval_jacobian(wt, jac_fused)) << name;
        EXPECT_EQ(jac_fused, jac) << name << ", trial " << trial;
      }
    }
  }
}

// The Gauss-Newton request (no multipliers) is the quadratic cost's Hessian alone, the same at
// every w, so eval_blocks keeps it from the last such request: what it keeps must be what a fresh
// evaluation writes, at another w, after an exact Hessian has overwritten the blocks, and with
// another obj_factor.
TEST(StageStructuredNlp, TheCostOnlyHessianIsKeptOnlyWhileItIsTheSame) {
  const Scenario s = every_row_kind();
  const auto both = [&] {
    std::vector<std::unique_ptr<Transcription>> t;
    t.push_back(std::make_unique<MultipleShooting>(s.problem, s.controller.multiple_shooting));
    t.push_back(std::make_unique<DirectCollocation>(s.problem, s.controller.collocation));
    return t;
  };
  auto kept = both();
  const auto blocks = [](const Transcription& t) {
    std::vector<Matrix> b;
    for (int k = 0; k <= t.horizon(); ++k) b.emplace_back(t.hessian_block(k));
    return b;
  };
  for (std::size_t m = 0; m < kept.size(); ++m) {
    Transcription& t = *kept[m];
    const std::string name = t.method_name();
    Vector w1, w2;
    t.initial_guess(InitialGuess::Reference, nullptr, w1);
    w1.array() += 0.1;
    w2 = w1;
    w2.array() += 0.7;
    const Vector lambda = Vector::Constant(t.num_constraints(), 0.5);
    // What a transcription that never kept anything writes for each request.
    const auto reference = [&](const Vector& w, const BlockRequest& r) {
      auto f = both();
      EXPECT_TRUE(f[m]->eval_blocks(w, r));
      return blocks(*f[m]);
    };
    const auto gauss_newton = reference(w1, {.hessian = true});
    const auto exact = reference(w2, {.hessian = true, .lambda = lambda.data()});
    const auto halved = reference(w2, {.hessian = true, .obj_factor = 0.5});
    ASSERT_NE(gauss_newton, exact) << name << ": the exact Hessian must differ for this test to mean anything";
    ASSERT_NE(gauss_newton, halved) << name;

    // hessian_generation() (the SQP skips its positive-definiteness test where it is unchanged)
    // moves exactly when the blocks are rewritten.
    ASSERT_TRUE(t.eval_blocks(w1, {.hessian = true}));
    EXPECT_EQ(blocks(t), gauss_newton) << name;
    std::uint64_t generation = t.hessian_generation();
    ASSERT_TRUE(t.eval_blocks(w2, {.hessian = true}));  // kept: the same blocks at another w
    EXPECT_EQ(blocks(t), reference(w2, {.hessian = true})) << name;
    EXPECT_EQ(blocks(t), gauss_newton) << name;
    EXPECT_EQ(t.hessian_generation(), generation) << name;
    ASSERT_TRUE(t.eval_blocks(w2, {.hessian = true, .lambda = lambda.data()}));
    EXPECT_EQ(blocks(t), exact) << name;
    EXPECT_NE(t.hessian_generation(), generation) << name;
    generation = t.hessian_generation();
    ASSERT_TRUE(t.eval_blocks(w2, {.hessian = true}));  // rebuilt over the exact one
    EXPECT_EQ(blocks(t), gauss_newton) << name;
    EXPECT_NE(t.hessian_generation(), generation) << name;
    generation = t.hessian_generation();
    ASSERT_TRUE(t.eval_blocks(w2, {.hessian = true, .obj_factor = 0.5}));
    EXPECT_EQ(blocks(t), halved) << name;
    EXPECT_NE(t.hessian_generation(), generation) << name;
    generation = t.hessian_generation();
    ASSERT_TRUE(t.eval_blocks(w1, {.jacobian = true}));  // a Jacobian request leaves them alone
    EXPECT_EQ(blocks(t), halved) << name;
    EXPECT_EQ(t.hessian_generation(), generation) << name;
  }
}

TEST(SqpSolver, ARowTheQpCannotHoldIsASetupErrorNotADroppedRow) {
  using R = std::vector<StageRow>;
  // The QP's rate rows are one per input in order, ahead of the soft-bound and path rows.
  EXPECT_NO_THROW(build_sqp(2, R{{RowKind::Rate, 0}, {RowKind::Rate, 1}, {RowKind::SoftBound}, {RowKind::Path}}));
  EXPECT_THROW(build_sqp(1, R{{RowKind::SoftBound}, {RowKind::Rate, 0}}), SetupError);
  EXPECT_THROW(build_sqp(2, R{{RowKind::Rate, 1}, {RowKind::Rate, 0}}), SetupError);
  EXPECT_THROW(build_sqp(2, R{{RowKind::Rate, 0}}), SetupError);
  // The layout itself refuses dynamics and terminal rows among an interval's other rows, and a
  // rate row that names no input.
  EXPECT_THROW(build_sqp(1, R{{RowKind::Terminal}}), SetupError);
  EXPECT_THROW(build_sqp(1, R{{RowKind::Dynamics}}), SetupError);
  EXPECT_THROW(build_sqp(1, R{{RowKind::Rate}}), SetupError);
}

}  // namespace
}  // namespace nmpc
