// RiccatiIpm: KKT conditions on random families, infeasibility / unboundedness detection,
// ill-conditioned and degenerate families, warm start, and zero heap allocation in solve().
// The IPOPT comparison lives in tests/crosscheck/test_qp_vs_ipopt.cpp.
#include "nmpc/qp/riccati_ipm.hpp"
#include "support/no_alloc_guard.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <Eigen/LU>

namespace nmpc {
namespace {

using test::RandomQpSpec;

// KKT at the returned point, relative to the data scale (and multiplier scale for
// complementarity), at the default tolerances 1e-8 with room for the solver-vs-checker slack.
void expect_kkt(const OcpQp& qp, const OcpQpSolution& sol, double rel = 1e-7) {
  const test::KktErrors e = test::kkt_errors(qp, sol);
  const double scale = test::data_scale(qp);
  EXPECT_LE(e.stationarity, rel * scale);
  EXPECT_LE(e.dynamics, rel * scale);
  EXPECT_LE(e.primal, rel * scale);
  EXPECT_EQ(e.dual, 0.0);
  EXPECT_LE(e.complementarity, rel * std::max(1.0, e.max_multiplier));
}

RiccatiIpmResult solve_cold(const OcpQp& qp, OcpQpSolution& sol,
                            const RiccatiIpmOptions& o = {}) {
  RiccatiIpm ipm(o);
  ipm.setup(qp.dims);
  sol.resize(qp.dims);
  return ipm.solve(qp, sol);
}

TEST(RiccatiIpmOptions, DefaultsAreValidAndBadValuesAreNamed) {
  EXPECT_EQ(RiccatiIpmOptions{}.validate(), "");
  RiccatiIpmOptions o;
  o.tol_complementarity = 0.0;
  EXPECT_NE(o.validate().find("tol_complementarity"), std::string::npos);
  o = {};
  o.step_fraction = 1.0;
  EXPECT_NE(o.validate().find("step_fraction"), std::string::npos);
  o = {};
  o.warm_start_multiplier_push = 0.0;
  EXPECT_NE(o.validate().find("warm_start_multiplier_push"), std::string::npos);
  o = {};
  o.warm_start_restart_after = -1;
  EXPECT_NE(o.validate().find("warm_start_restart_after"), std::string::npos);
  o = {};
  o.max_iterations = 0;
  EXPECT_NE(o.validate().find("max_iterations"), std::string::npos);
  EXPECT_THROW(RiccatiIpm{o}, SetupError);
}

TEST(RiccatiIpm, SolveWithOtherDimsThanSetupFails) {
  std::mt19937 rng(7);
  RandomQpSpec sp;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  RiccatiIpm ipm;
  OcpQpDims other = qp.dims;
  other.N += 1;
  other.nx.push_back(2);
  other.nu.push_back(0);
  other.nbx.push_back(0);
  other.nbu.push_back(0);
  other.ng.push_back(0);
  ipm.setup(other);
  OcpQpSolution sol(qp.dims);
  EXPECT_EQ(ipm.solve(qp, sol).status, SolveStatus::Failed);
}

// Without inequalities the QP is an LQ problem: one Newton step is exact. The answer is compared
// with a dense solve of the full KKT system, built here independently of the solver.
TEST(RiccatiIpm, UnconstrainedLqMatchesDenseKkt) {
  std::mt19937 rng(11);
  for (int n = 0; n < 20; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 8);
    sp.nx_min = 1;
    sp.nx_max = 3;
    sp.nu_min = 0;
    sp.nu_max = 2;
    sp.box_fraction = 0.0;
    sp.x0_fixed = n % 2 == 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    OcpQpSolution sol;
    const RiccatiIpmResult res = solve_cold(qp, sol);
    ASSERT_EQ(res.status, SolveStatus::Solved) << res.message;
    EXPECT_LE(res.iterations, 1);
    // Dense KKT: variables [x_0 u_0 ... x_N u_N], multipliers of dynamics (and of x_0 = x0).
    const OcpQpDims& d = qp.dims;
    std::vector<Index> ox(d.N + 1), ou(d.N + 1);
    Index nz = 0;
    for (Index k = 0; k <= d.N; ++k) {
      ox[k] = nz;
      nz += d.nx[k];
      ou[k] = nz;
      nz += d.nu[k];
    }
    Index ne = d.x0_fixed ? d.nx[0] : 0;
    for (Index k = 0; k < d.N; ++k) ne += d.nx[k + 1];
    Matrix K = Matrix::Zero(nz + ne, nz + ne);
    Vector rhs = Vector::Zero(nz + ne);
    Index row = nz;
    for (Index k = 0; k <= d.N; ++k) {
      K.block(ox[k], ox[k], d.nx[k], d.nx[k]) = qp.Q[k];
      K.block(ou[k], ou[k], d.nu[k], d.nu[k]) = qp.R[k];
      K.block(ou[k], ox[k], d.nu[k], d.nx[k]) = qp.S[k];
      K.block(ox[k], ou[k], d.nx[k], d.nu[k]) = qp.S[k].transpose();
      rhs.segment(ox[k], d.nx[k]) = -qp.q[k];
      rhs.segment(ou[k], d.nu[k]) = -qp.r[k];
      if (k < d.N) {
        const Index n1 = d.nx[k + 1];
        Matrix E = Matrix::Zero(n1, nz);
        E.block(0, ox[k], n1, d.nx[k]) = qp.A[k];
        E.block(0, ou[k], n1, d.nu[k]) = qp.B[k];
        E.block(0, ox[k + 1], n1, n1) = -Matrix::Identity(n1, n1);
        K.block(row, 0, n1, nz) = E;
        K.block(0, row, nz, n1) = E.transpose();
        rhs.segment(row, n1) = -qp.b[k];
        row += n1;
      }
    }
    if (d.x0_fixed) {
      K.block(row, 0, d.nx[0], d.nx[0]) = Matrix::Identity(d.nx[0], d.nx[0]);
      K.block(0, row, d.nx[0], d.nx[0]) = Matrix::Identity(d.nx[0], d.nx[0]);
      rhs.segment(row, d.nx[0]) = qp.x0;
    }
    const Vector z = K.fullPivLu().solve(rhs);
    for (Index k = 0; k <= d.N; ++k) {
      EXPECT_LE((sol.x[k] - z.segment(ox[k], d.nx[k])).lpNorm<Eigen::Infinity>(), 1e-8);
      EXPECT_LE((sol.u[k] - z.segment(ou[k], d.nu[k])).lpNorm<Eigen::Infinity>(), 1e-8);
    }
    row = nz;
    for (Index k = 0; k < d.N; ++k) {
      // The dense system's dynamics rows are A x + B u - x_next = -b, multiplier pi_k as ours.
      EXPECT_LE((sol.pi[k] - z.segment(row, d.nx[k + 1])).lpNorm<Eigen::Infinity>(), 1e-8);
      row += d.nx[k + 1];
    }
  }
}

TEST(RiccatiIpm, RandomFamiliesSatisfyKktAtDefaultTolerances) {
  std::mt19937 rng(21);
  int iterations = 0, solved = 0;
  for (int n = 0; n < 400; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 40);
    sp.nx_min = test::uniform_index(rng, 1, 6);
    sp.nx_max = sp.nx_min + (n % 3 == 0 ? test::uniform_index(rng, 1, 3) : 0);
    sp.nu_min = test::uniform_index(rng, 0, 2);
    sp.nu_max = sp.nu_min + test::uniform_index(rng, 0, 2);
    sp.ng_max = test::uniform_index(rng, 0, 3);
    sp.x0_fixed = n % 2 == 0;
    sp.terminal_input = n % 7 == 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    OcpQpSolution sol;
    const RiccatiIpmResult res = solve_cold(qp, sol);
    ASSERT_EQ(res.status, SolveStatus::Solved) << res.message;
    EXPECT_LE(res.res_stationarity, 1e-8);
    EXPECT_LE(res.res_complementarity, 1e-8);
    expect_kkt(qp, sol);
    EXPECT_NEAR(res.objective, qp.objective(sol.x, sol.u), 1e-12 * (1 + std::abs(res.objective)));
    iterations += res.iterations;
    solved += 1;
  }
  EXPECT_LT(iterations / solved, 20);  // Mehrotra: a handful of iterations, not dozens
}

// Infeasible: two general rows on the same combination D u with disjoint intervals.
TEST(RiccatiIpm, ConflictingConstraintsAreInfeasible) {
  std::mt19937 rng(31);
  int tested = 0;
  for (int n = 0; n < 40; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 20);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = 3;
    sp.x0_fixed = n % 2 == 0;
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
    OcpQpSolution sol;
    const RiccatiIpmResult res = solve_cold(qp, sol);
    EXPECT_EQ(res.status, SolveStatus::Infeasible) << "instance " << n << ": " << res.message;
    ++tested;
  }
  EXPECT_GE(tested, 20);
}

// Infeasible through the dynamics: x_{k+1} = x_k + u_k with |u_k| <= 1 from x_0 = 0 cannot reach
// x_N >= N + 1.
TEST(RiccatiIpm, UnreachableTerminalBoundIsInfeasible) {
  for (Index N : {1, 3, 10, 30}) {
    OcpQp qp = test::integrator_with_terminal_bound(N, static_cast<double>(N) + 1.0);
    OcpQpSolution sol;
    EXPECT_EQ(solve_cold(qp, sol).status, SolveStatus::Infeasible) << "N = " << N;
    // The same with the bound just reachable is feasible and lands on it: u_k = 1.
    qp.lbx[N][0] = static_cast<double>(N) - 1e-3;
    const RiccatiIpmResult ok = solve_cold(qp, sol);
    ASSERT_EQ(ok.status, SolveStatus::Solved);
    EXPECT_GE(sol.x[N][0], static_cast<double>(N) - 1e-3 - 1e-8);
  }
}

// Unbounded: an input that enters nothing but a linear cost term (zero R, S and B column),
// unconstrained or bounded on the side away from which the cost pulls.
TEST(RiccatiIpm, FreeDirectionWithLinearCostIsUnbounded) {
  std::mt19937 rng(41);
  for (int n = 0; n < 30; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 15);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 2, 3);
    sp.box_fraction = 0.0;  // inputs unbounded except for the lower bound below
    sp.ng_max = 0;
    sp.x0_fixed = n % 2 == 0;
    OcpQp qp = test::random_feasible_qp(rng, sp);
    const Index k = test::uniform_index(rng, 0, qp.dims.N - 1);
    qp.R[k].row(0).setZero();
    qp.R[k].col(0).setZero();
    qp.S[k].row(0).setZero();
    qp.B[k].col(0).setZero();
    qp.r[k][0] = -1.0;  // cost decreases as u_k[0] -> +inf
    if (n % 3 == 1) {
      // A lower bound does not help: the direction is upwards.
      OcpQpDims d = qp.dims;
      d.nbu[k] = 1;
      OcpQp q2 = qp;
      q2.dims = d;
      q2.idxbu[k] = {0};
      q2.lbu[k] = Vector::Constant(1, -0.5);
      q2.ubu[k] = Vector::Constant(1, kInf);
      qp = q2;
    }
    qp.validate();
    OcpQpSolution sol;
    const RiccatiIpmResult res = solve_cold(qp, sol);
    EXPECT_EQ(res.status, SolveStatus::Unbounded) << "instance " << n << ": " << res.message;
  }
}

TEST(RiccatiIpm, ZeroHessianWithFreeInitialStateIsUnbounded) {
  for (Index N : {1, 5, 20}) {
    OcpQpDims d = OcpQpDims::uniform(N, 2, 1, /*x0_fixed=*/false);
    OcpQp qp(d);
    for (Index k = 0; k < N; ++k) {
      qp.A[k] << 1.0, 0.1, 0.0, 1.0;
      qp.B[k] << 0.0, 0.1;
      qp.R[k](0, 0) = 1.0;
    }
    qp.q[0] << 1.0, 0.0;  // linear in x_0, nothing quadratic on x anywhere
    OcpQpSolution sol;
    EXPECT_EQ(solve_cold(qp, sol).status, SolveStatus::Unbounded) << "N = " << N;
    // With a lower bound on x_0[0] the same problem is bounded and the bound is active.
    OcpQpDims db = d;
    db.nbx[0] = 1;
    OcpQp qb(db);
    qb.A = qp.A;
    qb.B = qp.B;
    qb.R = qp.R;
    qb.q = qp.q;
    qb.lbx[0][0] = -3.0;
    // x_0[1] is still free with zero cost: add a little curvature so the optimum is unique.
    for (Index k = 0; k <= N; ++k) qb.Q[k](1, 1) = 1.0;
    const RiccatiIpmResult res = solve_cold(qb, sol);
    ASSERT_EQ(res.status, SolveStatus::Solved) << res.message;
    EXPECT_NEAR(sol.x[0][0], -3.0, 1e-7);
    EXPECT_NEAR(sol.lam_lbx[0][0], 1.0, 1e-6);
  }
}

// Hessian eigenvalues spread over 1e-6 .. 1e6 in every stage.
TEST(RiccatiIpm, IllConditionedFamilySolves) {
  std::mt19937 rng(51);
  for (int n = 0; n < 150; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 30);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 6);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    sp.hess_min = 1e-6;
    sp.hess_max = 1e6;
    sp.log_spread = true;
    sp.x0_fixed = n % 2 == 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    OcpQpSolution sol;
    const RiccatiIpmResult res = solve_cold(qp, sol);
    EXPECT_EQ(res.status, SolveStatus::Solved) << res.message;
    expect_kkt(qp, sol);
  }
}

// A copy of `qp` with, at every stage, each input bound repeated as a general constraint row and
// every general row duplicated: redundant constraints active at the same point (no LICQ).
OcpQp with_redundant_rows(const OcpQp& qp) {
  OcpQpDims d = qp.dims;
  for (Index k = 0; k <= d.N; ++k) d.ng[k] = 2 * qp.dims.ng[k] + qp.dims.nbu[k];
  OcpQp out = qp;
  out.dims = d;
  for (Index k = 0; k <= d.N; ++k) {
    const Index ng = qp.dims.ng[k], nbu = qp.dims.nbu[k], nx = d.nx[k], nu = d.nu[k];
    out.C[k] = Matrix::Zero(d.ng[k], nx);
    out.D[k] = Matrix::Zero(d.ng[k], nu);
    out.lg[k].resize(d.ng[k]);
    out.ug[k].resize(d.ng[k]);
    for (Index c = 0; c < 2; ++c) {
      out.C[k].middleRows(c * ng, ng) = qp.C[k];
      out.D[k].middleRows(c * ng, ng) = qp.D[k];
      out.lg[k].segment(c * ng, ng) = qp.lg[k];
      out.ug[k].segment(c * ng, ng) = qp.ug[k];
    }
    for (Index i = 0; i < nbu; ++i) {
      out.D[k](2 * ng + i, qp.idxbu[k][i]) = 1.0;
      out.lg[k][2 * ng + i] = qp.lbu[k][i];
      out.ug[k][2 * ng + i] = qp.ubu[k][i];
    }
  }
  out.validate();
  return out;
}

TEST(RiccatiIpm, DegenerateFamilyWithRedundantActiveConstraintsSolves) {
  std::mt19937 rng(61);
  int with_redundant_active = 0;
  for (int n = 0; n < 150; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 1, 20);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 1, 2);
    sp.box_fraction = 0.8;
    sp.x0_fixed = n % 2 == 0;
    const OcpQp base = test::random_feasible_qp(rng, sp);
    const OcpQp qp = with_redundant_rows(base);
    SCOPED_TRACE("instance " + std::to_string(n));
    OcpQpSolution sol_base, sol;
    ASSERT_EQ(solve_cold(base, sol_base).status, SolveStatus::Solved);
    const RiccatiIpmResult res = solve_cold(qp, sol);
    ASSERT_EQ(res.status, SolveStatus::Solved) << res.message;
    expect_kkt(qp, sol);
    // Redundant rows change the multipliers' split, never the primal optimum.
    EXPECT_LE(test::primal_difference(sol, sol_base), 1e-5 * test::primal_scale(sol_base));
    // Count instances where an input bound and its copy as a general row are both active.
    bool both = false;
    for (Index k = 0; k <= qp.dims.N; ++k) {
      for (Index i = 0; i < base.dims.nbu[k]; ++i) {
        const Index j = qp.idxbu[k][i];
        const double lo = base.lbu[k][i], hi = base.ubu[k][i];
        if (std::abs(sol.u[k][j] - lo) < 1e-7 || std::abs(sol.u[k][j] - hi) < 1e-7) both = true;
      }
    }
    with_redundant_active += both ? 1 : 0;
  }
  EXPECT_GE(with_redundant_active, 50);
}

// Warm start on the perturbed problem (x0 moved, cost perturbed: the next MPC step) from the
// previous solution takes fewer iterations on average than a cold start.
TEST(RiccatiIpm, WarmStartReducesIterationsOnPerturbedProblems) {
  std::mt19937 rng(71);
  long cold = 0, warm = 0;
  const int count = 60;
  for (int n = 0; n < count; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 5, 30);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 0, 2);
    sp.x0_fixed = true;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    RiccatiIpm ipm;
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
  std::printf("[ warm    ] mean iterations cold %.2f warm %.2f over %d problems\n",
              static_cast<double>(cold) / count, static_cast<double>(warm) / count, count);
  EXPECT_LT(warm, cold);
}

// A far-off guess (a random problem's own solution shifted one stage, slacks pushed to 1e-6
// only): without the cold restart (warm_start_restart_after 0) some warm solves reach the
// iteration cap; with it every one is solved, at the cold solve's answer.
TEST(RiccatiIpm, WarmSolveFromAFarGuessRestartsCold) {
  std::mt19937 rng(83);
  int capped_without = 0, restarted = 0;
  const int count = 12;
  for (int n = 0; n < count; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 10, 30);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 5);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = test::uniform_index(rng, 1, 2);
    sp.x0_fixed = n % 3 != 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    OcpQpSolution cold(qp.dims);
    ASSERT_EQ(solve_cold(qp, cold).status, SolveStatus::Solved);
    OcpQpSolution guess = cold;
    RiccatiIpm::shift(qp.dims, guess);
    RiccatiIpmOptions never;
    never.warm_start_restart_after = 0;
    RiccatiIpm plain(never), restarting;
    plain.setup(qp.dims);
    restarting.setup(qp.dims);
    OcpQpSolution a = guess, b = guess;
    const RiccatiIpmResult ra = plain.solve_warm(qp, a);
    const RiccatiIpmResult rb = restarting.solve_warm(qp, b);
    EXPECT_FALSE(ra.cold_restart);
    if (ra.status == SolveStatus::MaxIterations) ++capped_without;
    ASSERT_EQ(rb.status, SolveStatus::Solved) << "problem " << n;
    expect_kkt(qp, b);
    EXPECT_LE(test::primal_difference(cold, b), 1e-6 * test::primal_scale(cold)) << "problem " << n;
    if (rb.cold_restart) {
      ++restarted;
      // The restart comes after warm_start_restart_after iterations; the cold part has its own cap.
      EXPECT_GT(rb.iterations, RiccatiIpmOptions{}.warm_start_restart_after);
    }
  }
  std::printf("[ restart ] %d of %d far warm starts capped without the restart; %d restarted cold\n",
              capped_without, count, restarted);
  EXPECT_GT(capped_without, 0);  // the guesses are far enough to matter
  EXPECT_GE(restarted, capped_without);
}

// Receding horizon: a sequence of MPC steps on one LTI problem, x0 of each step the previous
// plan's x_1 slightly disturbed. Warm starts from the previous plan shifted by one stage
// (RiccatiIpm::shift) against the unshifted plan and cold starts: all reach the same answer, and
// both warm starts save iterations over cold ones. (Here the unshifted plan is the better guess:
// these random problems pull the end of the horizon away from the steady state, and the shift
// moves that end effect one stage early. The counts are printed for the record.)
TEST(RiccatiIpm, ShiftedWarmStartOnARecedingHorizon) {
  std::mt19937 rng(91);
  long cold = 0, warm = 0, shifted = 0;
  int steps = 0;
  for (int n = 0; n < 20; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 8, 30);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 2, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 2);
    sp.ng_max = 0;
    sp.x0_fixed = true;
    OcpQp qp = test::random_feasible_qp(rng, sp);
    // Time-invariant data (stage 0's), so that a shifted plan is a plan of the same problem.
    for (Index k = 1; k <= qp.dims.N; ++k) {
      if (k < qp.dims.N) {
        qp.A[k] = qp.A[0];
        qp.B[k] = qp.B[0];
        qp.b[k] = qp.b[0];
        qp.R[k] = qp.R[0];
        qp.S[k] = qp.S[0];
        qp.r[k] = qp.r[0];
      }
      qp.Q[k] = qp.Q[0];
      qp.q[k] = qp.q[0];
    }
    // Loose bounds (on a unit box around the origin, plus the stage-0 data's) keep every step feasible.
    for (Index k = 0; k <= qp.dims.N; ++k) {
      for (Index i = 0; i < qp.dims.nbu[k]; ++i) {
        qp.lbu[k][i] = -1.0;
        qp.ubu[k][i] = 1.0;
      }
      for (Index i = 0; i < qp.dims.nbx[k]; ++i) {
        qp.lbx[k][i] = -kInf;
        qp.ubx[k][i] = kInf;
      }
    }
    qp.x0 = test::random_vector(rng, qp.dims.nx[0], 1.0);
    RiccatiIpm ipm;
    ipm.setup(qp.dims);
    OcpQpSolution plan(qp.dims), plain(qp.dims), cold_sol(qp.dims);
    if (ipm.solve(qp, plan).status != SolveStatus::Solved) continue;
    plain = plan;
    for (int step = 0; step < 10; ++step) {
      qp.x0 = plan.x[1] + test::random_vector(rng, qp.dims.nx[0], 1e-3);
      OcpQpSolution next = plan;
      RiccatiIpm::shift(qp.dims, next);
      const RiccatiIpmResult rc = ipm.solve(qp, cold_sol);
      const RiccatiIpmResult rw = ipm.solve_warm(qp, plain);
      const RiccatiIpmResult rs = ipm.solve_warm(qp, next);
      ASSERT_EQ(rc.status, SolveStatus::Solved);
      ASSERT_EQ(rw.status, SolveStatus::Solved);
      ASSERT_EQ(rs.status, SolveStatus::Solved);
      EXPECT_LE(test::primal_difference(cold_sol, next), 1e-5 * test::primal_scale(cold_sol));
      EXPECT_LE(test::primal_difference(cold_sol, plain), 1e-5 * test::primal_scale(cold_sol));
      cold += rc.iterations;
      warm += rw.iterations;
      shifted += rs.iterations;
      ++steps;
      plan = next;
    }
  }
  std::printf("[ shift   ] mean iterations cold %.2f warm %.2f shifted warm %.2f over %d steps\n",
              static_cast<double>(cold) / steps, static_cast<double>(warm) / steps,
              static_cast<double>(shifted) / steps, steps);
  EXPECT_GT(steps, 100);
  EXPECT_LT(shifted, cold);
  EXPECT_LT(warm, cold);
}

// shift() moves stage k+1 into stage k and keeps the last stage.
TEST(RiccatiIpm, ShiftMovesStagesForward) {
  OcpQpDims d = OcpQpDims::uniform(3, 2, 1);
  d.nbu = {1, 1, 1, 0};
  OcpQpSolution s(d);
  for (Index k = 0; k <= 3; ++k) {
    s.x[k].setConstant(static_cast<double>(k));
    s.u[k].setConstant(10.0 + static_cast<double>(k));
    s.lam_lbu[k].setConstant(20.0 + static_cast<double>(k));
    if (k < 3) s.pi[k].setConstant(30.0 + static_cast<double>(k));
  }
  RiccatiIpm::shift(d, s);
  EXPECT_EQ(s.x[0][0], 1.0);
  EXPECT_EQ(s.x[2][1], 3.0);
  EXPECT_EQ(s.x[3][0], 3.0);
  EXPECT_EQ(s.u[0][0], 11.0);
  EXPECT_EQ(s.u[2][0], 12.0);  // u[3] is empty: the last input is repeated
  EXPECT_EQ(s.lam_lbu[1][0], 22.0);
  EXPECT_EQ(s.lam_lbu[2][0], 22.0);
  EXPECT_EQ(s.pi[0][0], 31.0);
  EXPECT_EQ(s.pi[2][0], 32.0);
}

// A copy of a set-up solver works on its own memory (the views are re-bound).
TEST(RiccatiIpm, CopiedSolverGivesTheSameAnswer) {
  std::mt19937 rng(93);
  RandomQpSpec sp;
  sp.N = 12;
  sp.nx_min = sp.nx_max = 3;
  sp.ng_max = 1;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  RiccatiIpm a;
  a.setup(qp.dims);
  OcpQpSolution sa(qp.dims), sb(qp.dims);
  ASSERT_EQ(a.solve(qp, sa).status, SolveStatus::Solved);
  RiccatiIpm b = a;
  ASSERT_EQ(b.solve(qp, sb).status, SolveStatus::Solved);
  EXPECT_EQ(test::primal_difference(sa, sb), 0.0);
  ASSERT_EQ(a.solve(qp, sa).status, SolveStatus::Solved);  // a still has its own memory
  EXPECT_EQ(test::primal_difference(sa, sb), 0.0);
}

TEST(NoAllocGuard, CountsAllocations) {
  test::NoAllocGuard guard;
  std::vector<double>* v = new std::vector<double>(1000, 1.0);
  Vector w = Vector::Ones(100);
  const std::int64_t count = guard.allocations();
  delete v;
  EXPECT_GE(count, test::counts_malloc() ? 3 : 2);  // vector object + buffer (+ Eigen's malloc)
  EXPECT_GT(w.sum(), 0.0);
}

TEST(RiccatiIpm, SolveAfterSetupAllocatesNothing) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  std::mt19937 rng(81);
  struct Case {
    Index N, nx, nu, ng;
    bool fixed;
    bool semidefinite = false;
  };
  // Every kernel: the specialized sizes (nx 2..6, nu 1..3), the general one below and above
  // kEigenBlock, and semidefinite Hessians (regularized factors: the refinement path).
  for (const Case c : {Case{10, 2, 1, 0, true}, Case{15, 3, 2, 2, true}, Case{12, 4, 1, 1, true},
                       Case{12, 3, 1, 1, false, true}, Case{30, 6, 3, 3, false},
                       Case{15, 5, 2, 2, true}, Case{10, 7, 2, 1, true},
                       Case{40, 20, 8, 6, true}, Case{20, 12, 5, 4, false},
                       Case{15, 18, 3, 0, true, true}}) {
    RandomQpSpec sp;
    sp.N = c.N;
    sp.nx_min = sp.nx_max = c.nx;
    sp.nu_min = sp.nu_max = c.nu;
    sp.ng_max = c.ng;
    sp.x0_fixed = c.fixed;
    if (c.semidefinite) {
      sp.hess_min = 0.0;
      sp.box_fraction = 1.0;
      sp.one_sided = 0.0;
    }
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    RiccatiIpm ipm;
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
    std::int64_t shift_allocs = 0;
    {
      // The solution shifted is a poor guess for the same QP (it may not converge in the
      // iteration cap, as before the kernels changed): only the allocations are checked.
      test::NoAllocGuard guard;
      RiccatiIpm::shift(qp.dims, sol);
      (void)ipm.solve_warm(qp, sol);
      shift_allocs = guard.allocations();
    }
    EXPECT_EQ(shift_allocs, 0) << "nx = " << c.nx;
    EXPECT_EQ(rc.status, SolveStatus::Solved);
    EXPECT_EQ(rw.status, SolveStatus::Solved);
    EXPECT_EQ(cold_allocs, 0) << "nx = " << c.nx;
    EXPECT_EQ(warm_allocs, 0) << "nx = " << c.nx;
  }
}

}  // namespace
}  // namespace nmpc
