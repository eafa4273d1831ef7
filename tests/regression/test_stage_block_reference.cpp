// The stage-structured problem layer against the code before it (commit 1c9ca19): the NLP's
// sparsity patterns (IPOPT's Jacobian and Hessian, entry by entry in order) and our SQP's iterates
// over the first closed-loop steps, recorded by DISABLED_Record on that commit into
// tests/data/reference/stage_blocks/ (README there). A refactor that changes an entry of a pattern,
// its order, or an SQP iterate beyond rounding fails here.
#include "support/closed_loop_runs.hpp"
#include "support/tolerances.hpp"
#include "nmpc/integrate/cvodes_integrator.hpp"
#include "nmpc/nlp/sqp_solver.hpp"
#include "nmpc/transcribe/direct_collocation.hpp"
#include "nmpc/transcribe/multiple_shooting.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace nmpc {
namespace {

const std::string kDir = std::string(NMPC_SOURCE_DIR) + "/tests/data/reference/stage_blocks/";

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// examples/FILE with `keys` added at the end of its [constraints] table (and `tables` appended).
Scenario variant(const std::string& file, const std::string& keys, const std::string& tables = "") {
  std::string text = read_text(std::string(NMPC_SOURCE_DIR) + "/examples/" + file);
  const std::string header = "[constraints]\n";
  const std::size_t at = text.find(header);
  if (at == std::string::npos) throw std::runtime_error(file + " has no [constraints] table");
  text.insert(at + header.size(), keys);
  return parse_scenario(text + tables, file);
}

struct Case {
  std::string name;
  Scenario scenario;
};

// The problems whose patterns are recorded: the paper's two plants and variants with every row
// kind (rate, soft-bound, path, terminal; a soft path row).
std::vector<Case> pattern_problems() {
  std::vector<Case> cases;
  cases.push_back({"vdp", test::load_example("vdp.toml")});
  cases.push_back({"vdp_rate", variant("vdp.toml", "du_min = [-0.3]\ndu_max = [0.3]\n")});
  cases.push_back({"vdp_soft", variant("vdp.toml", "x_min = [-0.3, -0.5]\nx_max = [1.5, 1.2]\nsoft_state_bounds = true\n")});
  cases.push_back({"vdp_path_terminal",
                   variant("vdp_keep_out.toml", "x_min = [-1.0, -inf]\nx_max = [inf, 1.5]\nsoft_state_bounds = true\n",
                           "\n[constraints.path.tilt]\nexpr = \"x1 + x2 + 0.1*u^2\"\nmax = 1.2\nsoft = true\n"
                           "[constraints.terminal.near_origin]\nexpr = \"x1^2 + x2^2\"\nmax = 0.5\n")});
  cases.push_back({"cstr", test::load_example("cstr.toml")});
  cases.push_back({"cstr_soft", variant("cstr.toml", "x_min = [0.0, 300.0, 0.5]\nx_max = [1.0, 400.0, 0.8]\nsoft_state_bounds = true\n")});
  return cases;
}

std::unique_ptr<Transcription> transcription(const Scenario& s, bool collocation) {
  if (collocation) return std::make_unique<DirectCollocation>(s.problem, s.controller.collocation);
  return std::make_unique<MultipleShooting>(s.problem, s.controller.multiple_shooting);
}

// One pattern per line pair: "rows ..." then "cols ...".
std::string pattern_text(const SparsityPattern& p) {
  std::ostringstream out;
  out << "rows";
  for (const int r : p.rows) out << ' ' << r;
  out << "\ncols";
  for (const int c : p.cols) out << ' ' << c;
  out << '\n';
  return out.str();
}

std::string patterns_text(Transcription& t) {
  return "jacobian " + std::to_string(t.jacobian_pattern().nnz()) + "\n" + pattern_text(t.jacobian_pattern()) +
         "hessian " + std::to_string(t.hessian_pattern().nnz()) + "\n" + pattern_text(t.hessian_pattern());
}

// The closed loops whose SQP iterates are recorded.
struct IterateCase {
  std::string name;
  Scenario scenario;
  bool collocation;
  SqpHessian hessian;
};

std::vector<IterateCase> iterate_cases() {
  std::vector<IterateCase> cases;
  std::vector<Case> problems;
  problems.push_back({"vdp", test::load_example("vdp.toml")});
  problems.push_back({"cstr", test::load_example("cstr.toml")});
  for (Case& c : pattern_problems())
    if (c.name == "vdp_soft" || c.name == "vdp_path_terminal") problems.push_back(c);
  for (const Case& p : problems)
    for (const bool dc : {false, true})
      for (const SqpHessian h : {SqpHessian::Exact, SqpHessian::GaussNewton}) {
        if (h == SqpHessian::GaussNewton && (p.name == "vdp_soft" || p.name == "vdp_path_terminal")) continue;
        cases.push_back({p.name + (dc ? "_dc_" : "_ms_") + to_string(h), p.scenario, dc, h});
      }
  return cases;
}

constexpr int kSteps = 3;

// Every SQP iterate of the first kSteps closed-loop steps, as lines "step iteration w...": the
// controller's loop (guess, multiplier shift, solve, apply u_0, integrate the plant). The
// iterate j of a solve is the answer of the same solve capped at j iterations (a fresh solver:
// the iteration is deterministic, and the last one is checked against the uncapped solve).
std::string iterates_text(const IterateCase& c) {
  const Scenario& s = c.scenario;
  SqpOptions options = s.controller.sqp;
  options.hessian = c.hessian;
  options.max_time_s = std::numeric_limits<double>::infinity();
  options.real_time_iteration = false;
  // The recorded algorithm: the blocks always regularized (the option came after the recording;
  // it changes the steps, not how the QP is assembled from the blocks, which is what is checked).
  options.newton_near_solution = 0.0;
  options.qp_tolerance_factor = 0.0;  // and every QP to its tolerance (the inexact QPs came later)
  options.qp_solver = QpSolverKind::Riccati;  // by the Riccati recursion (condensing came later)
  options.qp.warm_start_restart_after = 0;    // warm QPs run to the end (the cold restart came later)
  options.qp.stage_active_set = false;        // by the interior point (the stage active set came later)
  auto nlp = transcription(s, c.collocation);
  SqpSolver sqp(*nlp, options);
  CvodesIntegrator plant(s.plant_or_model(), s.plant);
  Vector x = s.x0, x_next(x.size()), u_prev = s.problem.us, w, w_prev, lambda, z, lambda_prev, z_prev;
  std::ostringstream out;
  out.precision(17);
  for (int step = 0; step < kSteps; ++step) {
    nlp->set_initial_state(x, u_prev);
    nlp->initial_guess(s.controller.initial_guess, step > 0 ? &w_prev : nullptr, w);
    if (s.controller.initial_guess == InitialGuess::Shift && step > 0) {
      sqp.shift_multipliers(lambda_prev, z_prev, lambda, z);
    } else {
      lambda.setZero(nlp->num_constraints());
      z.setZero(nlp->num_variables());
    }
    const Vector w0 = w, lambda0 = lambda, z0 = z;
    const SqpResult r = sqp.solve(w, lambda, z);
    EXPECT_EQ(r.status, SolveStatus::Solved) << c.name << " step " << step;
    for (int j = 1; j <= r.iterations; ++j) {
      SqpOptions capped = options;
      capped.max_iterations = j;
      capped.gauss_newton_restart = false;  // the cap is the point here, not a failure to retry
      SqpSolver capped_sqp(*nlp, capped);
      Vector wj = w0, lj = lambda0, zj = z0;
      const SqpResult rj = capped_sqp.solve(wj, lj, zj);
      EXPECT_EQ(rj.iterations, j) << c.name;
      if (j == r.iterations) {
        EXPECT_EQ(wj, w) << c.name << ": the capped solve is not the solve";
      }
      out << step << ' ' << j;
      for (Index i = 0; i < wj.size(); ++i) out << ' ' << wj[i];
      out << '\n';
    }
    w_prev = w;
    lambda_prev = lambda;
    z_prev = z;
    const Vector u = nlp->control(w, 0);
    plant.integrate(x, u, s.problem.Ts, x_next);
    x = x_next;
    u_prev = u;
  }
  return out.str();
}

std::string pattern_file(const Case& c, bool dc) { return kDir + c.name + (dc ? "_dc" : "_ms") + ".pattern"; }
std::string iterate_file(const IterateCase& c) { return kDir + c.name + ".iterates"; }

void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
  ASSERT_TRUE(out.good()) << path;
}

// Run once on the code the references describe: --gtest_also_run_disabled_tests
// --gtest_filter=StageBlockReference.DISABLED_Record
TEST(StageBlockReference, DISABLED_Record) {
  for (const Case& c : pattern_problems())
    for (const bool dc : {false, true}) write_text(pattern_file(c, dc), patterns_text(*transcription(c.scenario, dc)));
  for (const IterateCase& c : iterate_cases()) write_text(iterate_file(c), iterates_text(c));
}

TEST(StageBlockReference, SparsityPatternsAreTheRecordedOnesEntryByEntry) {
  for (const Case& c : pattern_problems())
    for (const bool dc : {false, true}) {
      const std::string recorded = read_text(pattern_file(c, dc));
      ASSERT_FALSE(recorded.empty()) << pattern_file(c, dc);
      EXPECT_EQ(patterns_text(*transcription(c.scenario, dc)), recorded) << pattern_file(c, dc);
    }
}

std::vector<std::vector<double>> parse_lines(const std::string& text) {
  std::vector<std::vector<double>> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream l(line);
    std::vector<double> values;
    double v = 0.0;
    while (l >> v) values.push_back(v);
    lines.push_back(values);
  }
  return lines;
}

TEST(StageBlockReference, SqpIteratesAreTheRecordedOnes) {
  for (const IterateCase& c : iterate_cases()) {
    const auto recorded = parse_lines(read_text(iterate_file(c)));
    ASSERT_FALSE(recorded.empty()) << iterate_file(c);
    const auto now = parse_lines(iterates_text(c));
    ASSERT_EQ(now.size(), recorded.size()) << c.name << ": a different number of iterations";
    double worst = 0.0;
    for (std::size_t i = 0; i < now.size(); ++i) {
      ASSERT_EQ(now[i].size(), recorded[i].size()) << c.name;
      EXPECT_EQ(now[i][0], recorded[i][0]) << c.name;  // step
      EXPECT_EQ(now[i][1], recorded[i][1]) << c.name;  // iteration
      for (std::size_t j = 2; j < now[i].size(); ++j)
        worst = std::max(worst, std::abs(now[i][j] - recorded[i][j]) / std::max(1.0, std::abs(recorded[i][j])));
    }
    EXPECT_LE(worst, test::kStageBlockIterates) << c.name;
  }
}

}  // namespace
}  // namespace nmpc
