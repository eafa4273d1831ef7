// ElasticQp: a feasible QP keeps its solution (exact penalty, against RiccatiIpm on the plain
// QP); an infeasible one gets the least violation, known in closed form; the bounds of a fixed
// x_0 are no violation; bad calls fail with a status; a solve after setup allocates nothing.
#include "nmpc/qp/elastic_qp.hpp"
#include "support/no_alloc_guard.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

namespace nmpc {
namespace {

using test::RandomQpSpec;

double largest_multiplier(const OcpQpSolution& s) {
  double m = 0.0;
  for (std::size_t k = 0; k < s.x.size(); ++k)
    for (const Vector* v : {&s.lam_lbx[k], &s.lam_ubx[k], &s.lam_lbu[k], &s.lam_ubu[k], &s.lam_lg[k], &s.lam_ug[k]})
      if (v->size() > 0) m = std::max(m, v->cwiseAbs().maxCoeff());
  return m;
}

TEST(ElasticQp, AFeasibleQpKeepsItsSolutionWithAPenaltyAboveItsMultipliers) {
  std::mt19937 rng(2024);
  for (int n = 0; n < 30; ++n) {
    RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 15);
    sp.nx_min = sp.nx_max = test::uniform_index(rng, 1, 4);
    sp.nu_min = sp.nu_max = test::uniform_index(rng, 1, 3);
    sp.ng_max = 2;
    sp.x0_fixed = n % 3 != 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    RiccatiIpm plain;
    plain.setup(qp.dims);
    OcpQpSolution ref(qp.dims);
    ASSERT_EQ(plain.solve(qp, ref).status, SolveStatus::Solved) << "instance " << n;

    ElasticQp elastic;
    elastic.setup(qp.dims);
    OcpQpSolution sol(qp.dims);
    const double rho = std::max(1e3, 10.0 * largest_multiplier(ref));
    const RiccatiIpmResult r = elastic.solve(qp, rho, RiccatiIpmOptions{}, sol);
    ASSERT_EQ(r.status, SolveStatus::Solved) << "instance " << n << ": " << r.message;
    EXPECT_LE(elastic.max_violation(), 1e-7) << "instance " << n;
    EXPECT_LE(elastic.violation_sum(), 1e-6) << "instance " << n;
    double dz = 0.0, scale = 1.0;
    for (Index k = 0; k <= qp.dims.N; ++k) {
      dz = std::max({dz, (sol.x[k] - ref.x[k]).cwiseAbs().maxCoeff(),
                     qp.dims.nu[k] > 0 ? (sol.u[k] - ref.u[k]).cwiseAbs().maxCoeff() : 0.0});
      scale = std::max(scale, ref.x[k].cwiseAbs().maxCoeff());
    }
    EXPECT_LE(dz, 1e-6 * scale) << "instance " << n;
    // The relaxed rows' multipliers are the plain QP's (the exact penalty's dual).
    EXPECT_NEAR(largest_multiplier(sol), largest_multiplier(ref), 1e-5 * std::max(1.0, largest_multiplier(ref)))
        << "instance " << n;
  }
}

// x_{k+1} = x_k + u_k, |u_k| <= 1 from x_0 = 0, x_N >= N + 1: the least violation is 1 (every
// u_k = 1), whatever the cost, once rho outweighs it.
TEST(ElasticQp, AnUnreachableBoundIsMissedByTheLeastViolation) {
  for (Index N : {1, 3, 10, 30}) {
    OcpQp qp = test::integrator_with_terminal_bound(N, static_cast<double>(N) + 1.0);
    const OcpQpDims& d = qp.dims;
    RiccatiIpm plain;
    plain.setup(d);
    OcpQpSolution sol(d);
    ASSERT_EQ(plain.solve(qp, sol).status, SolveStatus::Infeasible) << "N = " << N;  // the premise

    ElasticQp elastic;
    elastic.setup(d);
    const RiccatiIpmResult r = elastic.solve(qp, 1e6, RiccatiIpmOptions{}, sol);
    ASSERT_EQ(r.status, SolveStatus::Solved) << "N = " << N << ": " << r.message;
    EXPECT_NEAR(elastic.max_violation(), 1.0, 1e-6) << "N = " << N;
    EXPECT_NEAR(elastic.violation_sum(), 1.0, 1e-6) << "N = " << N;
    EXPECT_NEAR(sol.x[N][0], static_cast<double>(N), 1e-6) << "N = " << N;
    for (Index k = 0; k < N; ++k) EXPECT_NEAR(sol.u[k][0], 1.0, 1e-6) << "N = " << N << ", k = " << k;
    // The bound's multiplier is the penalty (the slack is in the penalty's linear region).
    EXPECT_NEAR(sol.lam_lbx[N][0], 1e6, 1e6 * 1e-3) << "N = " << N;
  }
}

// With x_0 fixed its bounds are ignored (ocp_qp.hpp): a measured state outside them is no
// violation of the plan, which can bring x_1 back inside at once.
TEST(ElasticQp, TheBoundsOfAFixedInitialStateAreNoViolation) {
  const Index N = 5;
  OcpQpDims d = OcpQpDims::uniform(N, 1, 1);
  d.nbx.assign(N + 1, 1);
  OcpQp qp(d);
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k](0, 0) = 1.0;
    qp.lbx[k][0] = -1.0;
    qp.ubx[k][0] = 1.0;
    if (k < N) {
      qp.A[k](0, 0) = 0.5;
      qp.B[k](0, 0) = 1.0;
      qp.R[k](0, 0) = 1.0;
    }
  }
  qp.x0 << 3.0;  // outside [-1, 1]
  ElasticQp elastic;
  elastic.setup(d);
  OcpQpSolution sol(d);
  ASSERT_EQ(elastic.solve(qp, 1e4, RiccatiIpmOptions{}, sol).status, SolveStatus::Solved);
  EXPECT_LE(elastic.max_violation(), 1e-7);
  EXPECT_EQ(sol.x[0][0], 3.0);
  EXPECT_LE(sol.x[1][0], 1.0 + 1e-7);
}

TEST(ElasticQp, BadCallsFailWithAStatus) {
  OcpQpDims d = OcpQpDims::uniform(3, 2, 1);
  OcpQp qp(d);
  OcpQpSolution sol(d);
  ElasticQp not_set_up;
  EXPECT_EQ(not_set_up.solve(qp, 1e4, RiccatiIpmOptions{}, sol).status, SolveStatus::Failed);
  ElasticQp elastic;
  elastic.setup(d);
  EXPECT_EQ(elastic.solve(qp, 0.0, RiccatiIpmOptions{}, sol).status, SolveStatus::Failed);
  EXPECT_EQ(elastic.solve(qp, std::nan(""), RiccatiIpmOptions{}, sol).status, SolveStatus::Failed);
  OcpQpSolution wrong(OcpQpDims::uniform(4, 2, 1));
  EXPECT_EQ(elastic.solve(qp, 1e4, RiccatiIpmOptions{}, wrong).status, SolveStatus::Failed);
  EXPECT_EQ(elastic.solve(qp, 1e4, RiccatiIpmOptions{}, sol).status, SolveStatus::Solved);
}

TEST(ElasticQp, SolveAfterSetupAllocatesNothing) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  std::mt19937 rng(7);
  RandomQpSpec sp;
  sp.N = 12;
  sp.nx_min = sp.nx_max = 3;
  sp.nu_min = sp.nu_max = 2;
  sp.ng_max = 2;
  const OcpQp qp = test::random_feasible_qp(rng, sp);
  ElasticQp elastic;
  elastic.setup(qp.dims);
  OcpQpSolution sol(qp.dims);
  RiccatiIpmResult r;
  std::int64_t allocations = 0;
  {
    test::NoAllocGuard guard;
    r = elastic.solve(qp, 1e4, RiccatiIpmOptions{}, sol);
    allocations = guard.allocations();
  }
  EXPECT_EQ(r.status, SolveStatus::Solved);
  EXPECT_EQ(allocations, 0);
}

}  // namespace
}  // namespace nmpc
