// CondensedIpm against RiccatiIpm on seeded random OCP QPs with x0 fixed (primal point and every
// multiplier), the KKT conditions by the independent checker, the statuses of infeasible, capped
// and unbounded problems, the prepared (real-time iteration) solve against the full one, and zero
// heap allocation in solve() / solve_warm() / prepare() + solve_prepared().
#include "nmpc/qp/condensed_ipm.hpp"
#include "nmpc/qp/riccati_ipm.hpp"
#include "qp/detail/avx2_kernels.hpp"
#include "support/no_alloc_guard.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace nmpc {
namespace {

using test::RandomQpSpec;

void expect_kkt(const OcpQp& qp, const OcpQpSolution& sol, double rel = 1e-7) {
  const test::KktErrors e = test::kkt_errors(qp, sol);
  const double scale = test::data_scale(qp);
  EXPECT_LE(e.stationarity, rel * scale);
  EXPECT_LE(e.dynamics, rel * scale);
  EXPECT_LE(e.primal, rel * scale);
  EXPECT_EQ(e.dual, 0.0);
  EXPECT_LE(e.complementarity, rel * std::max(1.0, e.max_multiplier));
}

// Tighter than the defaults, so that both solvers sit within 1e-6 of the same KKT point even
// where a bound is only weakly active (lam t <= tol puts lam and t at sqrt(tol) at worst). Not
// tighter: at a complementarity target of 1e-13 the barrier weights reach 1e13 and the dense
// Newton matrix's factor, whose small-curvature directions then come out of cancellations of
// 1e13-sized entries, can stall stationarity near 1e-9 (instance 307 at 1e-11 / 1e-12: 12
// iterations to 6.7e-11 with these kernels, the iteration cap with another summation order;
// RiccatiIpm's stage factors reach 1e-14).
RiccatiIpmOptions tight() {
  RiccatiIpmOptions o;
  o.tol_stationarity = o.tol_equality = o.tol_inequality = 1e-10;
  o.tol_complementarity = 1e-11;
  return o;
}

// The interior point alone (the mechanism tests of its caps, warm start and certificates).
RiccatiIpmOptions interior_point_only(RiccatiIpmOptions o = {}) {
  o.condensed_active_set = false;
  return o;
}

struct Pair {
  RiccatiIpmResult riccati, condensed;
  OcpQpSolution ref, sol;
};

Pair solve_both(const OcpQp& qp, const RiccatiIpmOptions& o, const RiccatiIpmOptions& condensed_options) {
  Pair p;
  RiccatiIpm ric(o);
  ric.setup(qp.dims);
  CondensedIpm con(condensed_options);
  con.setup(qp.dims);
  p.ref.resize(qp.dims);
  p.sol.resize(qp.dims);
  p.riccati = ric.solve(qp, p.ref);
  p.condensed = con.solve(qp, p.sol);
  return p;
}

// Primal point and all multipliers (pi and every bound and row) within `rel` of RiccatiIpm's,
// relative to the larger of 1 and the largest entry of each.
void expect_same_answer(const Pair& p, double rel = 1e-6) {
  const double ps = test::primal_scale(p.ref);
  double ds = 1.0;
  auto upd = [&](const std::vector<Vector>& v) {
    for (const Vector& e : v)
      if (e.size() > 0) ds = std::max(ds, e.cwiseAbs().maxCoeff());
  };
  for (const auto* v : {&p.ref.pi, &p.ref.lam_lbx, &p.ref.lam_ubx, &p.ref.lam_lbu, &p.ref.lam_ubu,
                        &p.ref.lam_lg, &p.ref.lam_ug}) {
    upd(*v);
  }
  EXPECT_LE(test::primal_difference(p.sol, p.ref), rel * ps);
  EXPECT_LE(test::dual_difference(p.sol, p.ref), rel * ds);
}

TEST(CondensedIpm, FreeInitialStateIsASetupError) {
  OcpQpDims d = OcpQpDims::uniform(5, 2, 1, /*x0_fixed=*/false);
  CondensedIpm ipm;
  try {
    ipm.setup(d);
    FAIL() << "setup accepted x0 free";
  } catch (const SetupError& e) {
    EXPECT_NE(std::string(e.what()).find("x0 free"), std::string::npos) << e.what();
  }
  RiccatiIpmOptions bad;
  bad.max_iterations = 0;
  EXPECT_THROW(CondensedIpm{bad}, SetupError);
}

TEST(CondensedIpm, SolveWithOtherDimsThanSetupFails) {
  std::mt19937 rng(7);
  const OcpQp qp = test::random_feasible_qp(rng, RandomQpSpec{});
  OcpQpDims other = OcpQpDims::uniform(qp.dims.N + 1, 2, 1);
  CondensedIpm ipm;
  ipm.setup(other);
  OcpQpSolution sol(qp.dims);
  const RiccatiIpmResult res = ipm.solve(qp, sol);
  EXPECT_EQ(res.status, SolveStatus::Failed);
  EXPECT_STREQ(res.message, "dims differ from setup");
}

// Without inequalities one Newton step is exact, as for RiccatiIpm.
TEST(CondensedIpm, UnconstrainedLqIsOneStepAndMatchesRiccati) {
  std::mt19937 rng(11);
  for (int n = 0; n < 30; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 12);
    sp.nx_min = 1;
    sp.nx_max = 4;
    sp.nu_min = 0;
    sp.nu_max = 2;
    sp.box_fraction = 0.0;
    sp.terminal_input = n % 3 == 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    const Pair p = solve_both(qp, RiccatiIpmOptions{}, RiccatiIpmOptions{});
    ASSERT_EQ(p.riccati.status, SolveStatus::Solved);
    ASSERT_EQ(p.condensed.status, SolveStatus::Solved) << p.condensed.message;
    EXPECT_TRUE(p.condensed.active_set);  // the unconstrained minimum, no active side
    EXPECT_LE(p.condensed.iterations, 1);
    expect_same_answer(p, 1e-8);
    expect_kkt(qp, p.sol, 1e-9);
  }
}

// The main comparison: several hundred random feasible QPs with box bounds on x and u, general
// rows, stage-varying nx and nu, terminal inputs, and (one family in three) semidefinite stage
// Hessians with every variable boxed.
// Both dense methods: the dual active set (the default, with the interior point where it fails)
// and the interior point alone.
class CondensedBothMethods : public ::testing::TestWithParam<bool> {
 protected:
  RiccatiIpmOptions with_method(RiccatiIpmOptions o) const {
    o.condensed_active_set = GetParam();
    return o;
  }
};

TEST_P(CondensedBothMethods, AgreesWithRiccatiOnRandomFamilies) {
  std::mt19937 rng(21);
  int by_active_set = 0;
  int compared = 0, semidefinite = 0, state_bounded = 0, fixed_sizes = 0;
  long it_riccati = 0, it_condensed = 0;
  for (int n = 0; n < 450; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 30);
    sp.nx_min = test::uniform_index(rng, 1, 6);
    sp.nx_max = sp.nx_min + (n % 4 == 0 ? test::uniform_index(rng, 1, 3) : 0);
    sp.nu_min = test::uniform_index(rng, n % 5 == 0 ? 0 : 1, 2);
    sp.nu_max = sp.nu_min + test::uniform_index(rng, 0, 2);
    sp.ng_max = test::uniform_index(rng, 0, 3);
    sp.terminal_input = n % 7 == 0;
    const bool semidef = n % 3 == 2;
    if (semidef) {
      // A zero eigenvalue in every stage Hessian [Q S'; S R]; R stays positive definite (a
      // principal block), so the condensed Hessian is positive definite too.
      sp.hess_min = 0.0;
      sp.box_fraction = 1.0;
      sp.one_sided = 0.0;
    }
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    const Pair p = solve_both(qp, tight(), with_method(tight()));
    if (p.riccati.status != SolveStatus::Solved) continue;  // the reference must have converged
    ASSERT_EQ(p.condensed.status, SolveStatus::Solved) << p.condensed.message;
    expect_same_answer(p);
    expect_kkt(qp, p.sol);
    EXPECT_NEAR(p.condensed.objective, qp.objective(p.sol.x, p.sol.u),
                1e-10 * (1 + std::abs(p.condensed.objective)));
    EXPECT_NEAR(p.condensed.objective, p.riccati.objective, 1e-7 * (1 + std::abs(p.riccati.objective)));
    ++compared;
    semidefinite += semidef ? 1 : 0;
    Index nbx = 0;
    for (Index k = 1; k <= qp.dims.N; ++k) nbx += qp.dims.nbx[k];
    state_bounded += nbx > 0 ? 1 : 0;
    // Uniform dims with nx 2..6, nu 1..3 and no terminal input take the condensing at
    // compile-time sizes; the others the run-time sizes: both must be compared.
    bool uniform = qp.dims.nu[qp.dims.N] == 0 && qp.dims.nx[0] >= 2 && qp.dims.nx[0] <= 6 && qp.dims.nu[0] >= 1 &&
                   qp.dims.nu[0] <= 3;
    for (Index k = 0; k <= qp.dims.N; ++k)
      uniform = uniform && qp.dims.nx[k] == qp.dims.nx[0] && (k == qp.dims.N || qp.dims.nu[k] == qp.dims.nu[0]);
    fixed_sizes += uniform ? 1 : 0;
    by_active_set += p.condensed.active_set ? 1 : 0;
    it_riccati += p.riccati.iterations;
    it_condensed += p.condensed.iterations;
  }
  std::printf("[ cond    ] %s: %d compared (%d semidefinite, %d state-bounded, %d at compile-time sizes, %d by "
              "the active set); mean iterations riccati %.2f condensed %.2f\n",
              GetParam() ? "active set" : "interior point", compared, semidefinite, state_bounded, fixed_sizes,
              by_active_set, static_cast<double>(it_riccati) / compared, static_cast<double>(it_condensed) / compared);
  EXPECT_GE(compared, 430);
  EXPECT_GE(semidefinite, 140);
  EXPECT_GE(state_bounded, 350);
  EXPECT_GE(fixed_sizes, 40);
  EXPECT_GE(compared - fixed_sizes, 200);
  if (GetParam()) {
    // Every instance has a positive definite condensed Hessian: the active set must answer
    // (measured: 450 of 450).
    EXPECT_EQ(by_active_set, compared);
  } else {
    EXPECT_EQ(by_active_set, 0);
    EXPECT_LT(it_condensed, 2 * it_riccati);  // the same method: comparable iteration counts
  }
}

// Past the small sizes (nx >= 8, with AVX2) the condensing forms A' W A, B' W A, B' W B and the
// general rows' C Gamma_k as products: random QPs with nx 8..16 (stage-varying in one of two),
// general rows at every stage, against RiccatiIpm and against the condensing's portable loops.
TEST(CondensedIpm, PastTheSmallSizesTheCondensingAgreesWithRiccatiAndThePortableLoops) {
  struct KernelsOn {
    ~KernelsOn() { detail::avx2::set_enabled(true); }
  } restore;
  std::mt19937 rng(2026);
  int compared = 0, with_kernels = 0;
  for (int n = 0; n < 40; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 15);
    sp.nx_min = test::uniform_index(rng, 8, 16);
    sp.nx_max = sp.nx_min + (n % 2 == 0 ? test::uniform_index(rng, 1, 4) : 0);
    sp.nu_min = test::uniform_index(rng, 1, 4);
    sp.nu_max = sp.nu_min + test::uniform_index(rng, 0, 3);
    sp.ng_max = test::uniform_index(rng, 1, 4);
    sp.terminal_input = n % 5 == 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    detail::avx2::set_enabled(true);
    with_kernels += detail::avx2::available() ? 1 : 0;
    const Pair p = solve_both(qp, tight(), tight());
    if (p.riccati.status != SolveStatus::Solved) continue;
    ASSERT_EQ(p.condensed.status, SolveStatus::Solved) << p.condensed.message;
    expect_same_answer(p);
    expect_kkt(qp, p.sol);
    detail::avx2::set_enabled(false);
    const Pair q = solve_both(qp, tight(), tight());
    ASSERT_EQ(q.condensed.status, SolveStatus::Solved) << q.condensed.message;
    expect_same_answer({p.condensed, q.condensed, p.sol, q.sol}, 1e-7);
    ++compared;
  }
  std::printf("[ cond    ] nx 8..20: %d compared, %d with the AVX2 kernels\n", compared, with_kernels);
  EXPECT_GE(compared, 35);
}

// At the default tolerances (what a caller uses) the answer satisfies KKT and the statuses agree.
TEST_P(CondensedBothMethods, DefaultTolerancesSatisfyKktAndAgreeWithRiccati) {
  std::mt19937 rng(23);
  for (int n = 0; n < 150; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 25);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    sp.box_fraction = 0.9;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    const Pair p = solve_both(qp, RiccatiIpmOptions{}, with_method(RiccatiIpmOptions{}));
    ASSERT_EQ(p.riccati.status, SolveStatus::Solved);
    ASSERT_EQ(p.condensed.status, SolveStatus::Solved) << p.condensed.message;
    EXPECT_LE(p.condensed.res_stationarity, 1e-8 * std::max(1.0, test::data_scale(qp)));
    EXPECT_LE(p.condensed.res_complementarity, 1e-8);
    expect_kkt(qp, p.sol);
    expect_same_answer(p, 1e-4);  // both within the default tolerances of the same point
  }
}

// Hessian eigenvalues over 1e-6 .. 1e6 in every stage.
TEST_P(CondensedBothMethods, IllConditionedFamilySolves) {
  std::mt19937 rng(51);
  int solved = 0;
  for (int n = 0; n < 80; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 20);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    sp.hess_min = 1e-6;
    sp.hess_max = 1e6;
    sp.log_spread = true;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    CondensedIpm ipm(with_method({}));
    ipm.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    const RiccatiIpmResult res = ipm.solve(qp, sol);
    EXPECT_EQ(res.status, SolveStatus::Solved) << res.message;
    if (res.status == SolveStatus::Solved) {
      expect_kkt(qp, sol);
      ++solved;
    }
  }
  EXPECT_EQ(solved, 80);
}

INSTANTIATE_TEST_SUITE_P(CondensedIpm, CondensedBothMethods, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& method) {
                           return method.param ? "ActiveSet" : "InteriorPoint";
                         });

// A QP whose inputs saturate over most of the horizon takes more active-set changes than the
// budget (max(10, n / 3)): the next active_set_retry_after solves go to the interior point, then
// the active set is tried again; every answer is the same.
TEST(CondensedIpm, AnActiveSetOverItsBudgetIsSkippedForTheNextSolves) {
  const OcpQp qp = test::tight_input_lq(24);
  const OcpQpDims& dims = qp.dims;
  RiccatiIpmOptions o = tight();
  o.active_set_retry_after = 2;
  CondensedIpm solver(o);
  solver.setup(dims);
  OcpQpSolution first(dims), sol(dims);
  const RiccatiIpmResult r0 = solver.solve(qp, first);
  ASSERT_EQ(r0.status, SolveStatus::Solved) << r0.message;
  EXPECT_TRUE(r0.active_set);
  EXPECT_GT(r0.iterations, 10);  // over the budget: max(10, 24 / 3)
  std::vector<bool> by_active_set;
  for (int i = 0; i < 4; ++i) {
    const RiccatiIpmResult r = solver.solve(qp, sol);
    ASSERT_EQ(r.status, SolveStatus::Solved) << r.message;
    by_active_set.push_back(r.active_set);
    EXPECT_LE(test::primal_difference(sol, first), 1e-6 * test::primal_scale(first));
  }
  EXPECT_EQ(by_active_set, (std::vector<bool>{false, false, true, false}));
  // With a budget it meets, the active set answers every time.
  o.active_set_changes_per_variable = 2.0;
  CondensedIpm generous(o);
  generous.setup(dims);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(generous.solve(qp, sol).active_set);
}

// Infeasible: two general rows on the same combination with disjoint intervals.
TEST(CondensedIpm, ConflictingConstraintsAreInfeasible) {
  std::mt19937 rng(31);
  int tested = 0;
  for (int n = 0; n < 40; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 20);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = 3;
    OcpQp qp = test::random_feasible_qp(rng, sp);
    Index k = -1;
    for (Index j = 0; j <= qp.dims.N; ++j)
      if (qp.dims.ng[j] >= 2 && qp.dims.nu[j] > 0) k = j;
    if (k < 0) continue;
    qp.C[k].row(1) = qp.C[k].row(0);
    qp.D[k].row(1) = qp.D[k].row(0);
    qp.lg[k][0] = 1.0;
    qp.ug[k][0] = 2.0;
    qp.lg[k][1] = -2.0;
    qp.ug[k][1] = -1.0;
    qp.validate();
    CondensedIpm ipm;
    ipm.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    const RiccatiIpmResult res = ipm.solve(qp, sol);
    EXPECT_EQ(res.status, SolveStatus::Infeasible) << "instance " << n << ": " << res.message;
    ++tested;
  }
  EXPECT_GE(tested, 20);
}

// Infeasible through the dynamics (a state bound, a row of the dense QP): x_{k+1} = x_k + u_k,
// |u_k| <= 1 from x_0 = 0 cannot reach x_N >= N + 1; just reachable, the bound is active.
TEST(CondensedIpm, UnreachableTerminalBoundIsInfeasible) {
  for (Index N : {1, 3, 10, 30}) {
    OcpQp qp = test::integrator_with_terminal_bound(N, static_cast<double>(N) + 1.0);
    const OcpQpDims& d = qp.dims;
    CondensedIpm ipm;
    ipm.setup(d);
    OcpQpSolution sol(d);
    EXPECT_EQ(ipm.solve(qp, sol).status, SolveStatus::Infeasible) << "N = " << N;
    qp.lbx[N][0] = static_cast<double>(N) - 1e-3;
    const RiccatiIpmResult ok = ipm.solve(qp, sol);
    ASSERT_EQ(ok.status, SolveStatus::Solved) << "N = " << N;
    EXPECT_GE(sol.x[N][0], static_cast<double>(N) - 1e-3 - 1e-8);
    EXPECT_GT(sol.lam_lbx[N][0], 1e-3);  // the active terminal bound carries the multiplier
    expect_kkt(qp, sol);
  }
}

TEST(CondensedIpm, IterationCapGivesMaxIterations) {
  std::mt19937 rng(33);
  RandomQpSpec sp;
  sp.N = 15;
  sp.nx_min = sp.nx_max = 3;
  sp.ng_max = 1;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  RiccatiIpmOptions o = interior_point_only();
  o.max_iterations = 2;
  CondensedIpm ipm(o);
  ipm.setup(qp.dims);
  OcpQpSolution sol(qp.dims);
  const RiccatiIpmResult res = ipm.solve(qp, sol);
  EXPECT_EQ(res.status, SolveStatus::MaxIterations);
  EXPECT_EQ(res.iterations, 2);
  EXPECT_GT(std::max(res.res_complementarity, res.res_stationarity), 1e-8);
  // Uncapped, the same solver solves it.
  CondensedIpm full;
  full.setup(qp.dims);
  EXPECT_EQ(full.solve(qp, sol).status, SolveStatus::Solved);
}

// Unbounded: an input that enters nothing but a negative linear cost term.
TEST(CondensedIpm, FreeDirectionWithLinearCostIsUnbounded) {
  std::mt19937 rng(41);
  for (int n = 0; n < 20; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 15);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 2, 3);
    sp.box_fraction = 0.0;
    OcpQp qp = test::random_feasible_qp(rng, sp);
    const Index k = test::uniform_index(rng, 0, qp.dims.N - 1);
    qp.R[k].row(0).setZero();
    qp.R[k].col(0).setZero();
    qp.S[k].row(0).setZero();
    qp.B[k].col(0).setZero();
    qp.r[k][0] = -1.0;
    CondensedIpm ipm;
    ipm.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    const RiccatiIpmResult res = ipm.solve(qp, sol);
    EXPECT_EQ(res.status, SolveStatus::Unbounded) << "instance " << n << ": " << res.message;
  }
}

// Warm start from the previous solution on the next MPC step's QP (x0 moved, cost perturbed):
// the same answer as a cold start, in fewer iterations on average.
TEST(CondensedIpm, WarmStartOnPerturbedProblems) {
  std::mt19937 rng(71);
  long cold = 0, warm = 0;
  const int count = 60;
  for (int n = 0; n < count; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 5, 25);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    CondensedIpm ipm(interior_point_only());  // the active set starts cold whatever the guess
    ipm.setup(qp.dims);
    OcpQpSolution prev(qp.dims);
    ASSERT_EQ(ipm.solve(qp, prev).status, SolveStatus::Solved);
    const OcpQp next = test::perturbed(rng, qp, 0.05, 0.01);
    OcpQpSolution sol_cold(qp.dims), sol_warm = prev;
    const RiccatiIpmResult rc = ipm.solve(next, sol_cold);
    const RiccatiIpmResult rw = ipm.solve_warm(next, sol_warm);
    ASSERT_EQ(rc.status, SolveStatus::Solved);
    ASSERT_EQ(rw.status, SolveStatus::Solved);
    EXPECT_LE(test::primal_difference(sol_cold, sol_warm), 1e-5 * test::primal_scale(sol_cold));
    cold += rc.iterations;
    warm += rw.iterations;
  }
  std::printf("[ cond    ] warm start: mean iterations cold %.2f warm %.2f over %d problems\n",
              static_cast<double>(cold) / count, static_cast<double>(warm) / count, count);
  EXPECT_LT(warm, cold);
}

// RiccatiIpm's cold restart of a warm solve (warm_start_restart_after) in the dense interior
// point: from a far guess (the solution shifted one stage) every warm solve is solved, at the cold
// answer; the dense interior point reaches no cap here without the restart either, but takes more
// iterations in all (289 against 250 with it when written).
TEST(CondensedIpm, WarmSolveFromAFarGuessRestartsCold) {
  std::mt19937 rng(84);
  int capped_without = 0, restarted = 0, its_without = 0, its_with = 0;
  const int count = 12;
  for (int n = 0; n < count; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 10, 25);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 2);
    sp.ng_max = test::uniform_index(rng, 1, 2);
    sp.x0_fixed = true;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    RiccatiIpmOptions never = interior_point_only();
    never.warm_start_restart_after = 0;
    CondensedIpm plain(never), restarting(interior_point_only());
    plain.setup(qp.dims);
    restarting.setup(qp.dims);
    OcpQpSolution cold(qp.dims);
    ASSERT_EQ(restarting.solve(qp, cold).status, SolveStatus::Solved);
    OcpQpSolution a = cold;
    RiccatiIpm::shift(qp.dims, a);
    OcpQpSolution b = a;
    const RiccatiIpmResult ra = plain.solve_warm(qp, a);
    const RiccatiIpmResult rb = restarting.solve_warm(qp, b);
    EXPECT_FALSE(ra.cold_restart);
    if (ra.status == SolveStatus::MaxIterations) ++capped_without;
    ASSERT_EQ(rb.status, SolveStatus::Solved) << "problem " << n;
    expect_kkt(qp, b);
    EXPECT_LE(test::primal_difference(cold, b), 1e-6 * test::primal_scale(cold)) << "problem " << n;
    if (rb.cold_restart) ++restarted;
    its_without += ra.iterations;
    its_with += rb.iterations;
  }
  std::printf("[ restart ] %d of %d far warm starts capped without the restart; %d restarted cold; iterations %d -> %d\n",
              capped_without, count, restarted, its_without, its_with);
  EXPECT_GT(restarted, 0);
  EXPECT_LE(its_with, its_without);
}

// The active set's warm start (RiccatiIpmOptions::active_set_warm_rounds): a problem solved, then
// perturbed (the cost's linear terms and x0, as the next SQP iteration or MPC step sees it), and
// solved again from the first answer. The warm answer must be the reference's (RiccatiIpm on the
// perturbed problem, tight tolerances), and most such solves must be answered by the guessed set
// (measured: see the printed count); a spoiled guess (every side's multiplier 1, or every one 0)
// must still give the right answer, through the rounds or the cold solve after them.
TEST(CondensedIpm, WarmActiveSetOnPerturbedProblems) {
  std::mt19937 rng(73);
  const int count = 120;
  int compared = 0, by_warm_start = 0, with_rows = 0;
  for (int n = 0; n < count; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 3, 25);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    CondensedIpm ipm(tight());
    ipm.setup(qp.dims);
    OcpQpSolution prev(qp.dims);
    ASSERT_EQ(ipm.solve(qp, prev).status, SolveStatus::Solved);
    const OcpQp next = test::perturbed(rng, qp, 0.02, 0.005);
    Pair p;
    RiccatiIpm ric(tight());
    ric.setup(qp.dims);
    p.ref.resize(qp.dims);
    p.riccati = ric.solve(next, p.ref);
    if (p.riccati.status != SolveStatus::Solved) continue;
    p.sol = prev;
    p.condensed = ipm.solve_warm(next, p.sol);
    ASSERT_EQ(p.condensed.status, SolveStatus::Solved) << p.condensed.message;
    expect_same_answer(p);
    expect_kkt(next, p.sol);
    ++compared;
    const bool warm = std::string(p.condensed.message) == "solved (active set, warm start)";
    by_warm_start += warm ? 1 : 0;
    bool rows_active = false;  // a general row or a state bound active: the Schur complement's path
    for (Index k = 0; k <= qp.dims.N; ++k) {
      for (const Vector* v : {&p.sol.lam_lg[k], &p.sol.lam_ug[k], &p.sol.lam_lbx[k], &p.sol.lam_ubx[k]})
        if (k > 0 && v->size() > 0 && v->maxCoeff() > 1e-6) rows_active = true;
    }
    with_rows += warm && rows_active ? 1 : 0;
    // Spoiled guesses: every side claimed active, or none.
    for (const double claim : {1.0, 0.0}) {
      OcpQpSolution spoiled = prev;
      for (Index k = 0; k <= qp.dims.N; ++k) {
        for (Vector* v : {&spoiled.lam_lbu[k], &spoiled.lam_ubu[k], &spoiled.lam_lbx[k], &spoiled.lam_ubx[k],
                          &spoiled.lam_lg[k], &spoiled.lam_ug[k]}) {
          v->setConstant(claim);
        }
      }
      Pair q = p;
      q.sol = spoiled;
      q.condensed = ipm.solve_warm(next, q.sol);
      ASSERT_EQ(q.condensed.status, SolveStatus::Solved) << "claim " << claim << ": " << q.condensed.message;
      expect_same_answer(q);
    }
  }
  std::printf("[ cond    ] warm active set: %d of %d compared answered by the guessed set (%d with general rows "
              "or state bounds active)\n",
              by_warm_start, compared, with_rows);
  EXPECT_GE(compared, 110);
  EXPECT_GE(by_warm_start, compared * 3 / 4);
  EXPECT_GE(with_rows, 20);
}

TEST(CondensedIpm, CopiedSolverGivesTheSameAnswer) {
  std::mt19937 rng(93);
  RandomQpSpec sp;
  sp.N = 12;
  sp.nx_min = sp.nx_max = 3;
  sp.ng_max = 1;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  CondensedIpm a;
  a.setup(qp.dims);
  OcpQpSolution sa(qp.dims), sb(qp.dims);
  ASSERT_EQ(a.solve(qp, sa).status, SolveStatus::Solved);
  CondensedIpm b = a;
  ASSERT_EQ(b.solve(qp, sb).status, SolveStatus::Solved);
  EXPECT_EQ(test::primal_difference(sa, sb), 0.0);
  EXPECT_EQ(test::dual_difference(sa, sb), 0.0);
}

TEST(CondensedIpm, SolveAfterSetupAllocatesNothing) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  std::mt19937 rng(81);
  struct Case {
    Index N, nx, nu, ng;
    bool semidefinite = false;
    Index nx_extra = 0;  // stage-varying nx up to nx + nx_extra
  };
  // Small and larger stages (the products past small_dense's Eigen threshold), state-bounded
  // semidefinite problems (regularized factors: the refinement path) and stage-varying sizes.
  for (const Case c : {Case{10, 2, 1, 0}, Case{15, 3, 1, 1}, Case{15, 3, 2, 2, true},
                       Case{15, 18, 3, 0}, Case{12, 3, 2, 2, false, 3}, Case{30, 4, 2, 1, true}}) {
    RandomQpSpec sp;
    sp.N = c.N;
    sp.nx_min = c.nx;
    sp.nx_max = c.nx + c.nx_extra;
    sp.nu_min = sp.nu_max = c.nu;
    sp.ng_max = c.ng;
    if (c.semidefinite) {
      sp.hess_min = 0.0;
      sp.box_fraction = 1.0;
      sp.one_sided = 0.0;
    }
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    CondensedIpm ipm;
    ipm.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    std::int64_t cold_allocs = 0, warm_allocs = 0;
    RiccatiIpmResult rc, rw;
    {
      test::NoAllocGuard guard;
      rc = ipm.solve(qp, sol);
      cold_allocs = guard.allocations();
    }
    {
      test::NoAllocGuard guard;
      rw = ipm.solve_warm(qp, sol);
      warm_allocs = guard.allocations();
    }
    std::int64_t prepared_allocs = 0;
    RiccatiIpmResult rp;
    {
      test::NoAllocGuard guard;
      (void)ipm.prepare(qp);
      rp = ipm.solve_prepared(qp, sol, /*warm=*/true);
      prepared_allocs = guard.allocations();
    }
    EXPECT_EQ(rc.status, SolveStatus::Solved) << "nx = " << c.nx;
    EXPECT_EQ(rw.status, SolveStatus::Solved) << "nx = " << c.nx;
    EXPECT_EQ(rp.status, SolveStatus::Solved) << "nx = " << c.nx;
    EXPECT_EQ(cold_allocs, 0) << "nx = " << c.nx;
    EXPECT_EQ(warm_allocs, 0) << "nx = " << c.nx;
    EXPECT_EQ(prepared_allocs, 0) << "nx = " << c.nx;
  }
}

// The real-time iteration's split: prepare() on one QP, then x0, b, q, r and every bound changed
// (the matrices kept), solve_prepared() must give solve()'s answer on the changed QP. The same
// arithmetic in the same order: equal to the last bit, cold and warm. Without the active set's
// warm start: a prepared warm solve skips it (the preparation's factor serves the cold steps), so
// with it solve_warm() takes another path (WarmActiveSetOnPerturbedProblems checks that one).
TEST(CondensedIpm, PreparedSolveEqualsFullSolveForNewVectors) {
  std::mt19937 rng(57);
  int solved = 0, solved_warm = 0;
  for (int n = 0; n < 40; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 20);
    sp.nx_min = test::uniform_index(rng, 1, 4);
    sp.nx_max = sp.nx_min + (n % 3 == 0 ? 2 : 0);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    OcpQp next = qp;
    next.x0 += test::random_vector(rng, next.x0.size(), 0.05);
    for (Index k = 0; k <= qp.dims.N; ++k) {
      next.q[k] += test::random_vector(rng, next.q[k].size(), 0.1);
      next.r[k] += test::random_vector(rng, next.r[k].size(), 0.1);
      if (k < qp.dims.N) next.b[k] += test::random_vector(rng, next.b[k].size(), 0.01);
      // Bounds move apart (the changed QP stays feasible); infinite sides stay infinite.
      next.lbx[k].array() -= 0.05;
      next.ubx[k].array() += 0.05;
      next.lbu[k].array() -= 0.05;
      next.ubu[k].array() += 0.05;
      next.lg[k].array() -= 0.05;
      next.ug[k].array() += 0.05;
    }
    RiccatiIpmOptions o;
    o.active_set_warm_rounds = 0;
    CondensedIpm full(o), split(o);
    full.setup(qp.dims);
    split.setup(qp.dims);
    ASSERT_TRUE(split.prepare(qp));
    OcpQpSolution a(qp.dims), b(qp.dims);
    const RiccatiIpmResult ra = full.solve(next, a);
    const RiccatiIpmResult rb = split.solve_prepared(next, b, /*warm=*/false);
    // A moved x0 can leave a state bound out of reach: then both must say so alike.
    ASSERT_EQ(ra.status, rb.status) << "instance " << n;
    EXPECT_EQ(ra.iterations, rb.iterations) << "instance " << n;
    if (ra.status != SolveStatus::Solved) continue;
    ++solved;
    EXPECT_EQ(test::primal_difference(a, b), 0.0) << "instance " << n;
    EXPECT_EQ(test::dual_difference(a, b), 0.0) << "instance " << n;
    // Warm, from the first answer, with x0 moved again: still solve_warm()'s answer.
    next.x0 += test::random_vector(rng, next.x0.size(), 0.02);
    OcpQpSolution wa = a, wb = a;
    const RiccatiIpmResult rwa = full.solve_warm(next, wa);
    const RiccatiIpmResult rwb = split.solve_prepared(next, wb, /*warm=*/true);
    ASSERT_EQ(rwa.status, rwb.status) << "instance " << n;
    if (rwa.status != SolveStatus::Solved) continue;
    ++solved_warm;
    EXPECT_EQ(rwa.iterations, rwb.iterations) << "instance " << n;
    EXPECT_EQ(test::primal_difference(wa, wb), 0.0) << "instance " << n;
    EXPECT_EQ(test::dual_difference(wa, wb), 0.0) << "instance " << n;
    expect_kkt(next, wb);
  }
  EXPECT_GE(solved, 30);
  EXPECT_GE(solved_warm, 30);
}

TEST(CondensedIpm, SolvePreparedNeedsPrepare) {
  std::mt19937 rng(58);
  RandomQpSpec sp;
  sp.N = 6;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  CondensedIpm ipm;
  ipm.setup(qp.dims);
  OcpQpSolution sol(qp.dims);
  const RiccatiIpmResult r = ipm.solve_prepared(qp, sol, false);
  EXPECT_EQ(r.status, SolveStatus::Failed);
  EXPECT_STREQ(r.message, "solve_prepared without prepare");
  // A QP of other dims is not prepared, and leaves the solver unprepared.
  RandomQpSpec other = sp;
  other.N = 7;
  EXPECT_FALSE(ipm.prepare(test::random_feasible_qp(rng, other)));
  EXPECT_EQ(ipm.solve_prepared(qp, sol, false).status, SolveStatus::Failed);
  ASSERT_TRUE(ipm.prepare(qp));
  EXPECT_EQ(ipm.solve_prepared(qp, sol, false).status, SolveStatus::Solved);
  // setup() forgets the prepared matrices.
  ipm.setup(qp.dims);
  EXPECT_EQ(ipm.solve_prepared(qp, sol, false).status, SolveStatus::Failed);
}

}  // namespace
}  // namespace nmpc
