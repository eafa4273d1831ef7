// StageActiveSet against RiccatiIpm on seeded random OCP QPs whose only rows are input boxes: with
// the interior point's answer as the guess it answers, with the same primal point and multipliers
// and the KKT conditions by the independent checker; with a guess that is wrong it answers nothing
// and leaves the guess as it was; it never takes a guess with a state bound active, a QP that is
// not convex on the active set, or a free x_0; and solve() allocates nothing.
#include "nmpc/qp/qp_solver.hpp"
#include "nmpc/qp/riccati_ipm.hpp"
#include "nmpc/qp/stage_active_set.hpp"
#include "support/no_alloc_guard.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <string>

namespace nmpc {
namespace {

using test::RandomQpSpec;

RiccatiIpmOptions tight() {
  RiccatiIpmOptions o;
  o.tol_stationarity = o.tol_equality = o.tol_inequality = 1e-10;
  o.tol_complementarity = 1e-11;
  return o;
}

// Input boxes only (every input boxed), no state bound, no general row.
OcpQp input_boxed_qp(std::mt19937& rng, Index N, Index nx_min, Index nx_max, Index nu_min, Index nu_max) {
  RandomQpSpec sp;
  sp.N = N;
  sp.nx_min = nx_min;
  sp.nx_max = nx_max;
  sp.nu_min = nu_min;
  sp.nu_max = nu_max;
  sp.box_fraction = 1.0;
  OcpQp full = test::random_feasible_qp(rng, sp);
  OcpQpDims d = full.dims;
  for (Index k = 0; k <= N; ++k) d.nbx[k] = 0;
  OcpQp qp(d);
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k] = full.Q[k];
    qp.S[k] = full.S[k];
    qp.R[k] = full.R[k];
    qp.q[k] = full.q[k];
    qp.r[k] = full.r[k];
    qp.idxbu[k] = full.idxbu[k];
    qp.lbu[k] = full.lbu[k];
    qp.ubu[k] = full.ubu[k];
    if (k < N) {
      qp.A[k] = full.A[k];
      qp.B[k] = full.B[k];
      qp.b[k] = full.b[k];
    }
  }
  qp.x0 = full.x0;
  qp.validate();
  return qp;
}

// RiccatiIpm's answer (tight tolerances): the reference and the guess.
bool interior_point_answer(const OcpQp& qp, OcpQpSolution& answer) {
  RiccatiIpm ipm(tight());
  ipm.setup(qp.dims);
  answer = OcpQpSolution(qp.dims);
  return ipm.solve(qp, answer).status == SolveStatus::Solved;
}

double max_difference(const std::vector<Vector>& a, const std::vector<Vector>& b) {
  double d = 0.0;
  for (std::size_t k = 0; k < a.size(); ++k)
    if (a[k].size() > 0) d = std::max(d, (a[k] - b[k]).cwiseAbs().maxCoeff());
  return d;
}

bool same_bits(const OcpQpSolution& a, const OcpQpSolution& b) {
  auto eq = [](const std::vector<Vector>& x, const std::vector<Vector>& y) {
    for (std::size_t k = 0; k < x.size(); ++k)
      if (!(x[k].array() == y[k].array()).all()) return false;
    return true;
  };
  return eq(a.x, b.x) && eq(a.u, b.u) && eq(a.pi, b.pi) && eq(a.lam_lbu, b.lam_lbu) && eq(a.lam_ubu, b.lam_ubu) &&
         eq(a.lam_lbx, b.lam_lbx) && eq(a.lam_ubx, b.lam_ubx) && eq(a.lam_lg, b.lam_lg) && eq(a.lam_ug, b.lam_ug);
}

struct Sizes {
  Index nx_min, nx_max, nu_min, nu_max;
};

// The specialized sizes (4 x 1 as the cart-pole, 2 x 1, 5 x 2, 6 x 3), a general one (8 x 2) and
// stage-varying sizes (the general recursion).
class StageActiveSetSizes : public ::testing::TestWithParam<Sizes> {};

TEST_P(StageActiveSetSizes, TheInteriorPointsActiveSetGivesItsAnswer) {
  const Sizes z = GetParam();
  std::mt19937 rng(static_cast<unsigned>(101 + 7 * z.nx_max + z.nu_max + (z.nx_min != z.nx_max ? 50 : 0)));
  int answered = 0, with_active_inputs = 0;
  for (int n = 0; n < 40; ++n) {
    SCOPED_TRACE("instance " + std::to_string(n));
    const OcpQp qp = input_boxed_qp(rng, test::uniform_index(rng, 1, 25), z.nx_min, z.nx_max, z.nu_min, z.nu_max);
    OcpQpSolution ref;
    ASSERT_TRUE(interior_point_answer(qp, ref));
    StageActiveSet shortcut(tight());
    shortcut.setup(qp.dims);
    OcpQpSolution sol = ref;
    RiccatiIpmResult r;
    if (!shortcut.solve(qp, sol, r)) {
      EXPECT_TRUE(same_bits(sol, ref));  // unanswered: the guess stays as it was
      continue;
    }
    ++answered;
    EXPECT_EQ(r.status, SolveStatus::Solved);
    EXPECT_TRUE(r.active_set);
    bool active = false;
    for (Index k = 0; k <= qp.dims.N; ++k)
      active = active ||
               (ref.lam_lbu[k].size() > 0 && (ref.lam_lbu[k].maxCoeff() > 1e-3 || ref.lam_ubu[k].maxCoeff() > 1e-3));
    with_active_inputs += active ? 1 : 0;
    const double scale = test::data_scale(qp);
    EXPECT_LE(max_difference(sol.x, ref.x), 1e-6 * scale);
    EXPECT_LE(max_difference(sol.u, ref.u), 1e-6 * scale);
    EXPECT_LE(max_difference(sol.pi, ref.pi), 1e-6 * scale);
    EXPECT_LE(max_difference(sol.lam_lbu, ref.lam_lbu), 1e-6 * scale);
    EXPECT_LE(max_difference(sol.lam_ubu, ref.lam_ubu), 1e-6 * scale);
    const test::KktErrors e = test::kkt_errors(qp, sol);
    EXPECT_LE(e.stationarity, 1e-9 * scale);
    EXPECT_LE(e.dynamics, 1e-9 * scale);
    EXPECT_LE(e.primal, 1e-9 * scale);
    EXPECT_EQ(e.dual, 0.0);
    EXPECT_LE(e.complementarity, 1e-9 * std::max(1.0, e.max_multiplier));
    EXPECT_NEAR(r.objective, qp.objective(sol.x, sol.u), 1e-9 * std::max(1.0, std::abs(r.objective)));
    // The answer's active set is exact: solving again from it gives the same point.
    OcpQpSolution again = sol;
    RiccatiIpmResult r2;
    ASSERT_TRUE(shortcut.solve(qp, again, r2));
    EXPECT_LE(max_difference(again.u, sol.u), 1e-12 * scale);
  }
  std::printf("[ stage   ] nx %ld..%ld, nu %ld..%ld: %d of 40 answered, %d of them with active inputs\n",
              static_cast<long>(z.nx_min), static_cast<long>(z.nx_max), static_cast<long>(z.nu_min),
              static_cast<long>(z.nu_max), answered, with_active_inputs);
  EXPECT_GE(answered, 36);
  EXPECT_GE(with_active_inputs, 20);  // the generator's cost pulls the optimum onto the boxes
}

INSTANTIATE_TEST_SUITE_P(Sizes, StageActiveSetSizes,
                         ::testing::Values(Sizes{4, 4, 1, 1}, Sizes{2, 2, 1, 1}, Sizes{5, 5, 2, 2}, Sizes{6, 6, 3, 3},
                                           Sizes{8, 8, 2, 2}, Sizes{1, 5, 1, 3}));

// A wrong guess: an inactive side named active (its multiplier then comes out negative), an
// active side named inactive (its bound is then violated). The rounds exchange it and answer the
// QP's solution; with one round (active_set_warm_rounds = 1) it is not answered and the guess
// stays as it was.
TEST(StageActiveSet, AWrongGuessIsExchangedOrLeftToTheSolverUntouched) {
  std::mt19937 rng(404);
  int tested_negative = 0, tested_violated = 0;
  for (int n = 0; n < 40; ++n) {
    SCOPED_TRACE("instance " + std::to_string(n));
    const OcpQp qp = input_boxed_qp(rng, 15, 4, 4, 1, 1);
    OcpQpSolution ref;
    ASSERT_TRUE(interior_point_answer(qp, ref));
    StageActiveSet shortcut(tight());
    shortcut.setup(qp.dims);
    RiccatiIpmOptions one_round = tight();
    one_round.active_set_warm_rounds = 1;
    StageActiveSet single(one_round);
    single.setup(qp.dims);
    double largest = 1.0;  // a side counts as active above 1e-6 x the guess's largest multiplier
    for (Index k = 0; k < qp.dims.N; ++k) largest = std::max({largest, ref.lam_lbu[k][0], ref.lam_ubu[k][0]});
    for (Index k = 0; k < qp.dims.N; ++k) {
      const double l = ref.lam_lbu[k][0], h = ref.lam_ubu[k][0];
      OcpQpSolution guess = ref;
      if (l < 1e-6 && h < 1e-6 && tested_negative < 10) {
        // Inactive with slack on both sides: name the lower side active (a finite one: an absent
        // side's multiplier is no guess).
        if (!std::isfinite(qp.lbu[k][0]) || ref.u[k][0] - qp.lbu[k][0] < 1e-3) continue;
        guess.lam_lbu[k][0] = largest;
        ++tested_negative;
      } else if (std::max(l, h) > 1e-3 && tested_violated < 10) {
        guess.lam_lbu[k][0] = guess.lam_ubu[k][0] = 0.0;  // active, named inactive
        ++tested_violated;
      } else {
        continue;
      }
      const OcpQpSolution before = guess;
      RiccatiIpmResult r;
      EXPECT_FALSE(single.solve(qp, guess, r)) << "stage " << k;
      EXPECT_TRUE(same_bits(guess, before));
      ASSERT_TRUE(shortcut.solve(qp, guess, r)) << "stage " << k;
      const double scale = test::data_scale(qp);
      EXPECT_LE(max_difference(guess.u, ref.u), 1e-6 * scale);
      EXPECT_LE(max_difference(guess.lam_lbu, ref.lam_lbu), 1e-6 * scale);
      EXPECT_LE(max_difference(guess.lam_ubu, ref.lam_ubu), 1e-6 * scale);
    }
  }
  EXPECT_EQ(tested_negative, 10);
  EXPECT_EQ(tested_violated, 10);
}

TEST(StageActiveSet, AStateBoundOrAGeneralRowActiveIsLeftToTheSolver) {
  std::mt19937 rng(405);
  RandomQpSpec sp;
  sp.N = 12;
  sp.nx_min = sp.nx_max = 3;
  sp.box_fraction = 1.0;
  sp.ng_max = 1;
  int seen = 0;
  for (int n = 0; n < 20; ++n) {
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    OcpQpSolution ref;
    ASSERT_TRUE(interior_point_answer(qp, ref));
    bool state_or_row = false;
    for (Index k = 1; k <= qp.dims.N; ++k) {
      if (qp.dims.nbx[k] > 0) state_or_row |= std::max(ref.lam_lbx[k].maxCoeff(), ref.lam_ubx[k].maxCoeff()) > 1e-3;
      if (qp.dims.ng[k] > 0) state_or_row |= std::max(ref.lam_lg[k].maxCoeff(), ref.lam_ug[k].maxCoeff()) > 1e-3;
    }
    if (!state_or_row) continue;
    ++seen;
    StageActiveSet shortcut(tight());
    shortcut.setup(qp.dims);
    OcpQpSolution sol = ref;
    RiccatiIpmResult r;
    EXPECT_FALSE(shortcut.solve(qp, sol, r));
    EXPECT_TRUE(same_bits(sol, ref));
  }
  EXPECT_GE(seen, 10);
}

// R with a negative eigenvalue on the free inputs: the recursion's pivot is not positive.
TEST(StageActiveSet, NotConvexOnTheActiveSetIsLeftToTheSolver) {
  std::mt19937 rng(406);
  OcpQp qp = input_boxed_qp(rng, 10, 3, 3, 2, 2);
  for (Index k = 0; k < qp.dims.N; ++k) {
    qp.lbu[k].setConstant(-kInf);
    qp.ubu[k].setConstant(kInf);
  }
  qp.S[4].setZero();
  qp.R[4] = -1e3 * Matrix::Identity(2, 2);
  StageActiveSet shortcut(tight());
  shortcut.setup(qp.dims);
  OcpQpSolution sol(qp.dims);
  RiccatiIpmResult r;
  EXPECT_FALSE(shortcut.solve(qp, sol, r));
  qp.R[4] = Matrix::Identity(2, 2);  // convex again: the unconstrained LQ problem, answered
  EXPECT_TRUE(shortcut.solve(qp, sol, r));
  EXPECT_LE(test::kkt_errors(qp, sol).stationarity, 1e-9 * test::data_scale(qp));
}

TEST(StageActiveSet, AFreeInitialStateIsNotServed) {
  std::mt19937 rng(407);
  RandomQpSpec sp;
  sp.x0_fixed = false;
  sp.box_fraction = 0.0;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  StageActiveSet shortcut;
  shortcut.setup(qp.dims);
  EXPECT_FALSE(shortcut.is_setup());
  OcpQpSolution sol(qp.dims);
  RiccatiIpmResult r;
  EXPECT_FALSE(shortcut.solve(qp, sol, r));
}

// Through OcpQpSolver: a warm solve from the last answer is the shortcut's, the option turns it
// off, and neither allocates.
TEST(StageActiveSet, OcpQpSolversWarmSolvesTakeItAndAllocateNothing) {
  std::mt19937 rng(408);
  for (const QpSolverKind kind : {QpSolverKind::Riccati, QpSolverKind::Condensed}) {
    for (const Sizes z : {Sizes{4, 4, 1, 1}, Sizes{8, 8, 2, 2}}) {
      SCOPED_TRACE(std::string(to_string(kind)) + " nx " + std::to_string(z.nx_max));
      const OcpQp qp = input_boxed_qp(rng, 20, z.nx_min, z.nx_max, z.nu_min, z.nu_max);
      OcpQpSolver solver(kind, tight());
      solver.setup(qp.dims);
      OcpQpSolution sol(qp.dims);
      ASSERT_EQ(solver.solve(qp, sol).status, SolveStatus::Solved);
      const OcpQpSolution cold = sol;
      const long answered = solver.stage_active_set_answered();
      RiccatiIpmResult r;
      std::int64_t allocations = 0;
      {
        test::NoAllocGuard guard;
        r = solver.solve_warm(qp, sol);
        allocations = guard.allocations();
      }
      EXPECT_EQ(allocations, 0);
      EXPECT_EQ(r.status, SolveStatus::Solved);
      EXPECT_EQ(solver.stage_active_set_answered(), answered + 1);
      EXPECT_LE(max_difference(sol.u, cold.u), 1e-7 * test::data_scale(qp));
      RiccatiIpmOptions off = tight();
      off.stage_active_set = false;
      OcpQpSolver without(kind, off);
      without.setup(qp.dims);
      OcpQpSolution s2 = cold;
      EXPECT_EQ(without.solve_warm(qp, s2).status, SolveStatus::Solved);
      EXPECT_EQ(without.stage_active_set_tried(), 0);
      EXPECT_LE(max_difference(s2.u, sol.u), 1e-7 * test::data_scale(qp));
    }
  }
}

}  // namespace
}  // namespace nmpc

namespace nmpc {
namespace {

// The real-time iteration's split: prepare() on the matrices, then x_0 and the vectors change
// (the measured state, a new linearization's constants); solve_prepared() answers that QP as
// solve() does, once, without allocating. Through OcpQpSolver too, both kinds.
TEST(StageActiveSet, PreparedSolveIsTheSolveForTheNewStateAndVectors) {
  std::mt19937 rng(409);
  int answered = 0;
  for (int n = 0; n < 20; ++n) {
    SCOPED_TRACE("instance " + std::to_string(n));
    const bool specialized = n % 2 == 0;
    OcpQp qp = input_boxed_qp(rng, 15, specialized ? 4 : 8, specialized ? 4 : 8, 1, 2);
    OcpQpSolution guess;
    ASSERT_TRUE(interior_point_answer(qp, guess));
    StageActiveSet prepared(tight()), direct(tight());
    prepared.setup(qp.dims);
    direct.setup(qp.dims);
    ASSERT_TRUE(prepared.prepare(qp, guess));
    // A small change of the state and the vectors: mostly the same active set.
    qp.x0 += 1e-3 * test::random_vector(rng, qp.x0.size());
    for (Index k = 0; k <= qp.dims.N; ++k) {
      qp.q[k] += 1e-3 * test::random_vector(rng, qp.q[k].size());
      qp.r[k] += 1e-3 * test::random_vector(rng, qp.r[k].size());
      if (k < qp.dims.N) qp.b[k] += 1e-3 * test::random_vector(rng, qp.b[k].size());
    }
    OcpQpSolution a = guess, b = guess;
    RiccatiIpmResult ra, rb;
    bool ok_prepared = false;
    std::int64_t allocations = 0;
    {
      test::NoAllocGuard guard;
      ok_prepared = prepared.solve_prepared(qp, a, ra);
      allocations = guard.allocations();
    }
    EXPECT_EQ(allocations, 0);
    const bool ok_direct = direct.solve(qp, b, rb);
    ASSERT_EQ(ok_prepared, ok_direct);
    if (!ok_direct) continue;
    ++answered;
    EXPECT_LE(max_difference(a.u, b.u), 1e-12 * test::data_scale(qp));
    EXPECT_LE(max_difference(a.pi, b.pi), 1e-11 * test::data_scale(qp));
    EXPECT_LE(test::kkt_errors(qp, a).stationarity, 1e-9 * test::data_scale(qp));
    OcpQpSolution c = guess;
    EXPECT_FALSE(prepared.solve_prepared(qp, c, ra));  // once per prepare()
    EXPECT_TRUE(same_bits(c, guess));
  }
  EXPECT_GE(answered, 15);
}

TEST(StageActiveSet, OcpQpSolversPreparedFeedbackTakesIt) {
  std::mt19937 rng(410);
  for (const QpSolverKind kind : {QpSolverKind::Riccati, QpSolverKind::Condensed}) {
    SCOPED_TRACE(to_string(kind));
    OcpQp qp = input_boxed_qp(rng, 20, 4, 4, 1, 1);
    OcpQpSolver solver(kind, tight());
    solver.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    ASSERT_EQ(solver.solve(qp, sol).status, SolveStatus::Solved);
    solver.prepare(qp, &sol);
    qp.x0 += 1e-3 * test::random_vector(rng, qp.x0.size());
    const long answered = solver.stage_active_set_answered();
    RiccatiIpmResult r;
    std::int64_t allocations = 0;
    {
      test::NoAllocGuard guard;
      r = solver.solve_warm_then_cold(qp, sol, /*prepared=*/true);
      allocations = guard.allocations();
    }
    EXPECT_EQ(allocations, 0);
    ASSERT_EQ(r.status, SolveStatus::Solved);
    EXPECT_EQ(solver.stage_active_set_answered(), answered + 1);
    EXPECT_LE(test::kkt_errors(qp, sol).stationarity, 1e-9 * test::data_scale(qp));
    // Without the guess the preparation is the solver's own (condensed: its condensing), and the
    // cold feedback its cold solve: the same answer.
    OcpQpSolution cold(qp.dims);
    solver.prepare(qp, nullptr);
    ASSERT_EQ(solver.solve_prepared(qp, cold, false).status, SolveStatus::Solved);
    EXPECT_LE(max_difference(cold.u, sol.u), 1e-7 * test::data_scale(qp));
  }
}

}  // namespace
}  // namespace nmpc
