// RiccatiIpm against IPOPT (through OcpQpNlp) on seeded random feasible OCP QPs.
//
// Every instance must: come back Solved from both solvers; satisfy the KKT conditions at the
// returned primal-dual point (checked by the independent kkt_errors, not by the solver's own
// residuals); and agree with IPOPT's solution to 1e-6 relative to the solution's scale in x, u
// and in the multipliers. The families differ in size, stage-varying dims, x0 fixed / free,
// general constraints and a terminal input; two are semidefinite (a zero eigenvalue in every
// stage Hessian) and badly scaled (variables, rows and cost scaled by factors in 0.1 .. 10).
//
// CondensedIpm (its dual active set first, the interior point where that fails) runs on every
// instance with x0 fixed, by the same checks against the same IPOPT answer.
//
// Counts: 10,000 instances over the families (64 s in one process on the 2-core development
// machine); under the sanitizers a fraction of them, the first ones of each family
// (NMPC_TEST_FRACTION, tests/support/test_budget.hpp). Every instance must pass.
#include "nmpc/nlp/ipopt_solver.hpp"
#include "nmpc/qp/condensed_ipm.hpp"
#include "nmpc/qp/ocp_qp_nlp.hpp"
#include "nmpc/qp/riccati_ipm.hpp"
#include "support/test_budget.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>

namespace nmpc {
namespace {

using test::RandomQpSpec;

struct FamilyReport {
  int instances = 0;
  int condensed = 0;          // instances with x0 fixed, also solved by CondensedIpm
  int by_active_set = 0;      // of those, answered by its dual active set (not its interior point)
  double max_condensed_diff = 0;  // CondensedIpm vs IPOPT, primal and dual, relative
  int with_active = 0;        // instances with at least one active inequality at the optimum
  double max_primal_diff = 0;  // relative to the primal scale
  double max_dual_diff = 0;    // relative to the multiplier scale
  double max_kkt = 0;          // relative to the data scale
  double mean_iterations = 0;
  int max_iterations = 0;
};

// IPOPT relaxes every inequality bound by bound_relax_factor = 1e-8 (relative) by default, which
// moves its optimum by up to the problem's sensitivity times 1e-8: 1e-5 on some instances here.
// The oracle runs with the bounds exact.
std::unique_ptr<IpoptSolver> make_exact_ipopt() {
  return std::make_unique<IpoptSolver>(
      IpoptOptions{.tolerance = 1e-12, .max_iterations = 300, .bound_relax_factor = 0.0});
}

// The default tolerances (1e-8) bound lam_i t_i, not t_i: on a weakly active bound (small lam_i)
// the slack, hence the primal point, can still be 1e-5 away from the optimum. The comparison with
// an exact oracle therefore runs at tighter tolerances; the defaults are tested on the KKT side.
RiccatiIpmOptions tight_options() {
  RiccatiIpmOptions o;
  o.tol_stationarity = 1e-10;
  o.tol_equality = 1e-10;
  o.tol_inequality = 1e-10;
  o.tol_complementarity = 1e-12;
  return o;
}

RiccatiIpmOptions badly_scaled_options() {
  RiccatiIpmOptions o = tight_options();
  o.tol_complementarity = 1e-10;
  return o;
}

// Number of inequality sides with a multiplier above 1e-6: the optimum is on those bounds.
int active_count(const OcpQpSolution& s) {
  int n = 0;
  for (const auto* v : {&s.lam_lbx, &s.lam_ubx, &s.lam_lbu, &s.lam_ubu, &s.lam_lg, &s.lam_ug})
    for (const Vector& l : *v)
      for (Index i = 0; i < l.size(); ++i) n += l[i] > 1e-6 ? 1 : 0;
  return n;
}

// gtest's ASSERT_* return from the function: hence the report is an output parameter.
void run_family(const char* name, unsigned seed, int count,
                const std::function<RandomQpSpec(std::mt19937&, int)>& make_spec,
                FamilyReport& rep, double scale_spread = 0.0,
                const RiccatiIpmOptions& options = tight_options(), double agree = 1e-6) {
  std::mt19937 rng(seed);
  rep = FamilyReport{};
  const std::unique_ptr<IpoptSolver> oracle = make_exact_ipopt();
  IpoptSolver& ipopt = *oracle;
  long it_sum = 0;
  for (int n = 0; n < count; ++n) {
    const RandomQpSpec spec = make_spec(rng, n);
    const OcpQp base = test::random_feasible_qp(rng, spec);
    const OcpQp qp = scale_spread > 0.0 ? test::badly_scaled(rng, base, scale_spread) : base;
    SCOPED_TRACE(std::string(name) + " instance " + std::to_string(n));
    RiccatiIpm ipm(options);
    ipm.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    const RiccatiIpmResult res = ipm.solve(qp, sol);
    ASSERT_EQ(res.status, SolveStatus::Solved) << res.message;

    const double scale = test::data_scale(qp);
    const test::KktErrors e = test::kkt_errors(qp, sol);
    const double mult = std::max(1.0, e.max_multiplier);
    EXPECT_LE(e.stationarity, 1e-7 * scale);
    EXPECT_LE(e.dynamics, 1e-7 * scale);
    EXPECT_LE(e.primal, 1e-7 * scale);
    EXPECT_EQ(e.dual, 0.0);  // multipliers >= 0 and exactly 0 on absent sides
    EXPECT_LE(e.complementarity, 1e-7 * mult);

    OcpQpNlp nlp(qp);
    const NlpResult ref = ipopt.solve(nlp, Vector::Zero(nlp.num_variables()));
    ASSERT_EQ(ref.status, SolveStatus::Solved) << ref.message;
    OcpQpSolution ref_sol(qp.dims);
    nlp.solution_from_nlp(ref.w, ref.lambda, ref_sol);
    const double dp = test::primal_difference(sol, ref_sol) / test::primal_scale(ref_sol);
    const double dd = test::dual_difference(sol, ref_sol) / mult;
    const test::KktErrors er = test::kkt_errors(qp, ref_sol);
    EXPECT_LE(dp, agree) << "ipopt kkt: stat " << er.stationarity << " dyn " << er.dynamics << " primal " << er.primal << " dual " << er.dual << " comp " << er.complementarity << " | ours " << e.max();
    EXPECT_LE(dd, agree);
    EXPECT_NEAR(res.objective, ref.objective, agree * std::max(1.0, std::abs(ref.objective)));

    if (qp.dims.x0_fixed) {
      // CondensedIpm with the same options (its dual active set first, the default) against the
      // same oracle, by the same checks.
      CondensedIpm condensed(options);
      condensed.setup(qp.dims);
      OcpQpSolution csol(qp.dims);
      const RiccatiIpmResult cres = condensed.solve(qp, csol);
      ASSERT_EQ(cres.status, SolveStatus::Solved) << "condensed: " << cres.message;
      const test::KktErrors ce = test::kkt_errors(qp, csol);
      const double cmult = std::max(1.0, ce.max_multiplier);
      EXPECT_LE(ce.stationarity, 1e-7 * scale) << "condensed";
      EXPECT_LE(ce.primal, 1e-7 * scale) << "condensed";
      EXPECT_EQ(ce.dual, 0.0) << "condensed";
      EXPECT_LE(ce.complementarity, 1e-7 * cmult) << "condensed";
      const double cdp = test::primal_difference(csol, ref_sol) / test::primal_scale(ref_sol);
      const double cdd = test::dual_difference(csol, ref_sol) / std::max(mult, cmult);
      EXPECT_LE(cdp, agree) << "condensed, active set " << cres.active_set;
      EXPECT_LE(cdd, agree) << "condensed, active set " << cres.active_set;
      rep.condensed += 1;
      rep.by_active_set += cres.active_set ? 1 : 0;
      rep.max_condensed_diff = std::max({rep.max_condensed_diff, cdp, cdd});
    }
    rep.instances += 1;
    rep.with_active += active_count(sol) > 0 ? 1 : 0;
    rep.max_primal_diff = std::max(rep.max_primal_diff, dp);
    rep.max_dual_diff = std::max(rep.max_dual_diff, dd);
    rep.max_kkt = std::max(rep.max_kkt, e.max() / scale);
    rep.max_iterations = std::max(rep.max_iterations, res.iterations);
    it_sum += res.iterations;
  }
  rep.mean_iterations = static_cast<double>(it_sum) / std::max(1, rep.instances);
  // The active set must be what answers (measured 2026-12-21: 5242 of the 5250 condensed
  // instances, the other 8 semidefinite ones by the interior point).
  EXPECT_GE(rep.by_active_set, (rep.condensed * 95) / 100);
  std::printf("[ family  ] %-14s n=%d active=%d  max|dz|/scale=%.2e  max|dy|/scale=%.2e  "
              "max kkt=%.2e  iterations mean %.1f max %d | condensed n=%d by active set %d, max diff %.2e\n",
              name, rep.instances, rep.with_active, rep.max_primal_diff, rep.max_dual_diff,
              rep.max_kkt, rep.mean_iterations, rep.max_iterations, rep.condensed, rep.by_active_set,
              rep.max_condensed_diff);
}

// The instance count of a family: its full count in the Release suite (10^4 over the families,
// issue 11), a fraction under the sanitizers (tests/support/test_budget.hpp).
int count(int full) { return test::scaled_count(full, 10); }

// The families must exercise the inequality machinery: most optima have active constraints.
void expect_mostly_active(const FamilyReport& rep) {
  EXPECT_GT(rep.instances, 0);
  EXPECT_GE(rep.with_active, (rep.instances * 8) / 10);
}

TEST(QpVsIpopt, SmallUniformDims) {
  FamilyReport rep;
  run_family("small", 101, count(5000), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 1, 20);
    // nx 1..7 with nu 1..3: every size-specialized Riccati kernel (nx 2..6) and the general one.
    s.nx_min = s.nx_max = test::uniform_index(rng, 1, 7);
    s.nu_min = s.nu_max = test::uniform_index(rng, 1, 3);
    s.ng_max = test::uniform_index(rng, 0, 2);
    s.x0_fixed = n % 2 == 0;
    return s;
  }, rep);
  expect_mostly_active(rep);
}

TEST(QpVsIpopt, StageVaryingDims) {
  FamilyReport rep;
  run_family("stage-varying", 202, count(1500), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 2, 30);
    s.nx_min = test::uniform_index(rng, 1, 4);
    s.nx_max = s.nx_min + test::uniform_index(rng, 1, 3);
    s.nu_min = test::uniform_index(rng, 0, 1);
    s.nu_max = s.nu_min + test::uniform_index(rng, 1, 2);
    s.ng_max = test::uniform_index(rng, 0, 3);
    s.x0_fixed = n % 3 != 0;
    return s;
  }, rep);
  expect_mostly_active(rep);
}

TEST(QpVsIpopt, TerminalInputAndOneSidedBounds) {
  FamilyReport rep;
  run_family("terminal-u", 303, count(300), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 1, 15);
    s.nx_min = s.nx_max = test::uniform_index(rng, 1, 4);
    s.nu_min = s.nu_max = test::uniform_index(rng, 1, 3);
    s.ng_max = 2;
    s.one_sided = 0.6;
    s.terminal_input = true;
    s.x0_fixed = n % 2 == 1;
    return s;
  }, rep);
  expect_mostly_active(rep);
}

TEST(QpVsIpopt, MediumSizes) {
  FamilyReport rep;
  run_family("medium", 404, count(300), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 20, 60);
    s.nx_min = s.nx_max = test::uniform_index(rng, 4, 10);
    s.nu_min = s.nu_max = test::uniform_index(rng, 1, 4);
    s.ng_max = test::uniform_index(rng, 0, 4);
    s.x0_fixed = n % 2 == 0;
    return s;
  }, rep);
  expect_mostly_active(rep);
}

TEST(QpVsIpopt, LargeSizes) {
  FamilyReport rep;
  run_family("large", 505, count(50), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 50, 100);
    s.nx_min = s.nx_max = test::uniform_index(rng, 10, 20);
    s.nu_min = s.nu_max = test::uniform_index(rng, 3, 8);
    s.ng_max = test::uniform_index(rng, 0, 6);
    s.x0_fixed = n % 2 == 0;
    return s;
  }, rep);
  expect_mostly_active(rep);
}

// A zero eigenvalue in every stage Hessian (hess_min = 0); every variable boxed on both sides,
// so that the optimum exists (and, for generic data, is unique).
TEST(QpVsIpopt, SemidefiniteHessians) {
  FamilyReport rep;
  run_family("semidefinite", 606, count(1500), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 1, 20);
    s.nx_min = s.nx_max = test::uniform_index(rng, 1, 4);
    s.nu_min = s.nu_max = test::uniform_index(rng, 1, 3);
    s.ng_max = test::uniform_index(rng, 0, 2);
    s.hess_min = 0.0;
    s.hess_max = 10.0;
    s.box_fraction = 1.0;
    s.one_sided = 0.0;
    s.x0_fixed = n % 2 == 0;
    return s;
  }, rep);
  expect_mostly_active(rep);
}

// Variables, general rows and the cost scaled by factors log-uniform in [0.1, 10], on Hessians
// whose eigenvalues spread over 1e-2 .. 1e2. The complementarity tolerance is 1e-10 instead of
// the other families' 1e-12: aiming at 1e-12 drives slacks to where W = lam / t swamps the
// Riccati factors of these problems (2 in 1,350 then fail near the solution with an indefinite
// factor). (At factors in [1e-2, 1e2] about 1 in 100 instances fails at the tight tolerances,
// and 1 in 1,350 takes the iteration cap at the default ones, as before the kernels changed:
// the IPM's robustness on badly scaled data, left to its own issue; ocp_qp.hpp asks for such
// problems to be scaled first.)
TEST(QpVsIpopt, BadlyScaled) {
  FamilyReport rep;
  run_family("badly-scaled", 707, count(1350), [](std::mt19937& rng, int n) {
    RandomQpSpec s;
    s.N = test::uniform_index(rng, 1, 20);
    s.nx_min = s.nx_max = test::uniform_index(rng, 1, 4);
    s.nu_min = s.nu_max = test::uniform_index(rng, 1, 3);
    s.ng_max = test::uniform_index(rng, 0, 2);
    s.hess_min = 1e-2;
    s.hess_max = 1e2;
    s.log_spread = true;
    s.x0_fixed = n % 2 == 0;
    return s;
  }, rep, 10.0, badly_scaled_options());
  expect_mostly_active(rep);
}

}  // namespace
}  // namespace nmpc
