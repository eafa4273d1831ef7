// RiccatiIpm::solve() on QPs of the sizes the successive-linearization method produces:
//  - VdP size: nx = 2, nu = 1, N = 10, input bounds -0.75 <= u <= 1;
//  - CSTR size: nx = 3, nu = 2, N = 15, input bounds and nu general rows per stage (the rate
//    limits |u_k - u_{k-1}| <= du, written on an input-increment form D u_k with bounds);
//  - VdP with rate-bound augmentation: nx = 3 (x and the previous input), nu = 1, N = 40;
//  - a wider CSTR-like size: nx = 5, nu = 4, N = 20, input bounds and nu general rows;
//  - CSTR as successive linearization builds it with rate bounds: nx = 3 ([dx; u_prev]), nu = 1,
//    N = 15, input and state bounds and one rate row per stage (issue 11's "CSTR size");
//  - chain of masses: nx = 18, nu = 3, N = 15, state (wall) and input bounds;
//  - a horizon sweep N = 10, 30, 100, 300, 1000 at nx = 4, nu = 2 with input bounds: time grows
//    linearly in N (benchmarks/fit_slope.py fits the log-log slope).
//  - *Condensed: the same QPs solved by CondensedIpm (full condensing + dense IPM), and its
//    horizon sweep N = 10 .. 100 (the dense factorization grows as N^3: the crossover in N);
//  - BM_Crossover / BM_CrossoverCondensed: a grid N x nx x nu (10..40 x 2..32 x 1..4) of one
//    LTI family with input bounds, both solvers: where each one wins.
// Each benchmark solves the same QP from a cold start; setup() is outside the timed loop.
// NMPC_BENCH_REFINE_RATIO in the environment sets RiccatiIpmOptions::refine_weight_ratio.
// Baseline vs the specialized kernels (medians, us): docs/qp_kernels.md.
#include "nmpc/qp/condensed_ipm.hpp"
#include "nmpc/qp/riccati_ipm.hpp"

#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdlib>

namespace {

using nmpc::Index;
using nmpc::Matrix;
using nmpc::OcpQp;
using nmpc::OcpQpDims;
using nmpc::Vector;

// An MPC-like QP: constant (A, B), tracking cost, input bounds that are active on the first
// stages (x0 far from the origin), optionally ng = nu general rows D = I with tighter bounds.
OcpQp make_qp(Index N, const Matrix& A, const Matrix& B, const Vector& x0, double u_lo,
              double u_hi, bool general) {
  const Index nx = A.rows(), nu = B.cols();
  OcpQpDims d = OcpQpDims::uniform(N, nx, nu);
  for (Index k = 0; k < N; ++k) {
    d.nbu[k] = nu;
    d.ng[k] = general ? nu : 0;
  }
  OcpQp qp(d);
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k].setIdentity();
    if (k < N) {
      qp.A[k] = A;
      qp.B[k] = B;
      qp.R[k] = 0.1 * Matrix::Identity(nu, nu);
      qp.lbu[k].setConstant(u_lo);
      qp.ubu[k].setConstant(u_hi);
      if (general) {
        qp.D[k].setIdentity();
        qp.lg[k].setConstant(0.8 * u_lo);
        qp.ug[k].setConstant(0.8 * u_hi);
      }
    }
  }
  qp.Q[N] *= 10.0;
  qp.x0 = x0;
  qp.validate();
  return qp;
}

OcpQp vdp_qp() {
  const double ts = 0.25;
  Matrix A(2, 2), B(2, 1);
  A << 1.0 + ts, -ts, ts, 1.0;  // Euler step of the VdP linearization at the origin
  B << ts, 0.0;
  Vector x0(2);
  x0 << 0.0, 1.0;
  return make_qp(10, A, B, x0, -0.75, 1.0, false);
}

OcpQp cstr_qp() {
  Matrix A(3, 3), B(3, 2);
  A << 0.85, -0.02, 0.10, 0.30, 0.95, -0.05, 0.0, 0.0, 1.0;
  B << 0.0, 0.05, 0.10, -0.02, 0.0, -0.20;
  Vector x0(3);
  x0 << -0.8, -1.5, -0.6;
  return make_qp(15, A, B, x0, -1.0, 1.0, true);
}

OcpQp vdp_rate_qp() {
  // State [x; u_prev], input the increment: u = u_prev + du, so the bounds on du are rate bounds.
  const double ts = 0.25;
  Matrix A(3, 3), B(3, 1);
  A << 1.0 + ts, -ts, ts, ts, 1.0, 0.0, 0.0, 0.0, 1.0;
  B << ts, 0.0, 1.0;
  Vector x0(3);
  x0 << 0.0, 1.0, 0.0;
  return make_qp(40, A, B, x0, -0.3, 0.3, false);
}

OcpQp cstr_wide_qp() {
  const Index nx = 5, nu = 4;
  Matrix A = 0.9 * Matrix::Identity(nx, nx), B = Matrix::Zero(nx, nu);
  for (Index i = 0; i + 1 < nx; ++i) {
    A(i, i + 1) = 0.05;
    A(i + 1, i) = -0.03;
  }
  for (Index j = 0; j < nu; ++j) {
    B(j, j) = 0.1;
    B(j + 1, j) = -0.04;
  }
  Vector x0(nx);
  x0 << -0.8, -1.5, -0.6, 1.0, 0.4;
  return make_qp(20, A, B, x0, -1.0, 1.0, true);
}

OcpQp chain_qp(Index N) {
  // Two damped masses and springs, Ts = 0.1, forces on both masses.
  const double ts = 0.1;
  Matrix Ac = Matrix::Zero(4, 4), Bc = Matrix::Zero(4, 2);
  Ac(0, 2) = Ac(1, 3) = 1.0;
  Ac(2, 0) = -2.0;
  Ac(2, 1) = 1.0;
  Ac(3, 0) = 1.0;
  Ac(3, 1) = -1.0;
  Ac(2, 2) = Ac(3, 3) = -0.5;  // damping: the Euler step stays stable over N = 1000
  Bc(2, 0) = Bc(3, 1) = 1.0;
  const Matrix A = Matrix::Identity(4, 4) + ts * Ac;
  const Matrix B = ts * Bc;
  Vector x0(4);
  x0 << 2.0, -1.5, 0.5, 0.0;
  return make_qp(N, A, B, x0, -0.5, 0.5, false);
}

// The CSTR QP our successive linearization builds with rate bounds (issue 11's "CSTR size"): the
// state is [dx (2); u_{k-1} (1)], so nx = 3, nu = 1; input bounds, bounds on the two physical
// states (k >= 1) and one general row per stage, u_k - u_{k-1} in [-du, du] (D = 1, C = [0 0 -1]).
OcpQp cstr_rate_qp() {
  const Index N = 15, nx = 3, nu = 1;
  OcpQpDims d = OcpQpDims::uniform(N, nx, nu);
  for (Index k = 0; k <= N; ++k) {
    d.nbu[k] = k < N ? nu : 0;
    d.nbx[k] = k > 0 ? 2 : 0;
    d.ng[k] = k < N ? 1 : 0;
  }
  OcpQp qp(d);
  Matrix A(3, 3), B(3, 1);
  A << 0.85, -0.02, 0.0, 0.30, 0.95, 0.0, 0.0, 0.0, 0.0;
  B << 0.08, -0.20, 1.0;  // the last state carries u_k to the next stage
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k].setZero();
    qp.Q[k].topLeftCorner(2, 2) = 2.0 * Matrix::Identity(2, 2);
    if (k == N) qp.Q[k] *= 10.0;
    qp.q[k].head(2) << -0.2, 0.1;
    if (k > 0) {
      qp.idxbx[k] = {0, 1};
      qp.lbx[k] << -0.9, -1.2;
      qp.ubx[k] << 0.9, 1.2;
    }
    if (k < N) {
      qp.A[k] = A;
      qp.B[k] = B;
      qp.R[k] = 0.2 * Matrix::Identity(1, 1);
      qp.lbu[k].setConstant(-1.0);
      qp.ubu[k].setConstant(1.0);
      qp.C[k] << 0.0, 0.0, -1.0;
      qp.D[k] << 1.0;
      qp.lg[k].setConstant(-0.25);
      qp.ug[k].setConstant(0.25);
    }
  }
  qp.x0.resize(3);
  qp.x0 << -0.8, 1.5, 0.0;
  qp.validate();
  return qp;
}

// Issue 11's chain-of-masses size (acados' chain with 3 moving masses): nx = 18 (positions and
// velocities of 3 masses in 3-D), nu = 3 (the free end's velocity), N = 15, a wall bound on the
// y position of every mass (state bounds, active on the first stages) and input bounds. The
// dynamics are the Euler step (Ts = 0.05) of the chain linearized at rest: springs between
// neighbours, light damping.
OcpQp chain18_qp() {
  const Index N = 15, M = 3, nx = 6 * M, nu = 3;
  const double ts = 0.05, k_spring = 40.0, c_damp = 0.5;
  Matrix Ac = Matrix::Zero(nx, nx), Bc = Matrix::Zero(nx, nu);
  for (Index m = 0; m < M; ++m) {
    for (Index a = 0; a < 3; ++a) {
      const Index p = 3 * m + a, v = 3 * M + 3 * m + a;
      Ac(p, v) = 1.0;
      Ac(v, p) = -2.0 * k_spring;
      if (m > 0) Ac(v, 3 * (m - 1) + a) = k_spring;
      if (m + 1 < M) Ac(v, 3 * (m + 1) + a) = k_spring;
      Ac(v, v) = -c_damp;
    }
  }
  for (Index a = 0; a < 3; ++a) Bc(3 * M + 3 * (M - 1) + a, a) = k_spring;  // the end drags the last mass
  const Matrix A = Matrix::Identity(nx, nx) + ts * Ac;
  const Matrix B = ts * Bc;
  OcpQpDims d = OcpQpDims::uniform(N, nx, nu);
  for (Index k = 0; k <= N; ++k) {
    d.nbu[k] = k < N ? nu : 0;
    d.nbx[k] = k > 0 ? M : 0;
  }
  OcpQp qp(d);
  for (Index k = 0; k <= N; ++k) {
    qp.Q[k].setIdentity();
    qp.Q[k].bottomRightCorner(3 * M, 3 * M) *= 0.1;
    if (k == N) qp.Q[k] *= 10.0;
    for (Index m = 0; m < M; ++m) qp.q[k][3 * m + 1] = 1.0;  // pulls the masses towards the wall
    if (k > 0) {
      for (Index m = 0; m < M; ++m) {
        qp.idxbx[k][m] = 3 * m + 1;
        qp.lbx[k][m] = -0.1;
      }
    }
    if (k < N) {
      qp.A[k] = A;
      qp.B[k] = B;
      qp.R[k] = 0.1 * Matrix::Identity(nu, nu);
      qp.lbu[k].setConstant(-1.0);
      qp.ubu[k].setConstant(1.0);
    }
  }
  qp.x0 = Vector::Zero(nx);
  for (Index m = 0; m < M; ++m) {
    qp.x0[3 * m] = 0.2 * static_cast<double>(m + 1);
    qp.x0[3 * M + 3 * m + 1] = -0.3;  // moving towards the wall
  }
  qp.validate();
  return qp;
}

// The crossover grid's family: a lightly coupled, stable chain of nx states driven by nu inputs
// (input j pushes state j mod nx), x0 alternating +-1, inputs bounded by 0.5 (active on the first
// stages), Q = I (10 I at the end), R = 0.1 I.
OcpQp lti_qp(Index N, Index nx, Index nu) {
  Matrix A = 0.95 * Matrix::Identity(nx, nx), B = Matrix::Zero(nx, nu);
  for (Index i = 0; i + 1 < nx; ++i) {
    A(i, i + 1) = 0.08;
    A(i + 1, i) = -0.08;
  }
  for (Index j = 0; j < nu; ++j) B(j % nx, j) = 0.2;
  Vector x0(nx);
  for (Index i = 0; i < nx; ++i) x0[i] = i % 2 == 0 ? 1.0 : -1.0;
  return make_qp(N, A, B, x0, -0.5, 0.5, false);
}

template <class Solver>
void run_with(benchmark::State& state, const OcpQp& qp) {
  nmpc::RiccatiIpmOptions o;
  if (const char* r = std::getenv("NMPC_BENCH_REFINE_RATIO")) o.refine_weight_ratio = std::atof(r);
  if (const char* a = std::getenv("NMPC_BENCH_ACTIVE_SET")) o.condensed_active_set = std::atoi(a) != 0;
  Solver ipm(o);
  ipm.setup(qp.dims);
  nmpc::OcpQpSolution sol(qp.dims);
  int iterations = 0;
  bool active_set = false;
  for (auto _ : state) {
    const nmpc::RiccatiIpmResult res = ipm.solve(qp, sol);
    if (res.status != nmpc::SolveStatus::Solved) {
      state.SkipWithError(res.message);
      break;
    }
    iterations = res.iterations;
    active_set = res.active_set;
    benchmark::DoNotOptimize(sol.u[0].data());
  }
  state.counters["ipm_iterations"] = iterations;
  state.counters["active_set"] = active_set ? 1 : 0;
}

void run(benchmark::State& state, const OcpQp& qp) { run_with<nmpc::RiccatiIpm>(state, qp); }
void run_condensed(benchmark::State& state, const OcpQp& qp) { run_with<nmpc::CondensedIpm>(state, qp); }

void BM_VdpSize(benchmark::State& state) { run(state, vdp_qp()); }
void BM_CstrSize(benchmark::State& state) { run(state, cstr_qp()); }
void BM_VdpRateSize(benchmark::State& state) { run(state, vdp_rate_qp()); }
void BM_CstrWideSize(benchmark::State& state) { run(state, cstr_wide_qp()); }
void BM_CstrRateSize(benchmark::State& state) { run(state, cstr_rate_qp()); }
void BM_Chain18Size(benchmark::State& state) { run(state, chain18_qp()); }
void BM_HorizonSweep(benchmark::State& state) {
  const OcpQp qp = chain_qp(state.range(0));
  run(state, qp);
  state.SetComplexityN(state.range(0));
}

void BM_VdpSizeCondensed(benchmark::State& state) { run_condensed(state, vdp_qp()); }
void BM_CstrSizeCondensed(benchmark::State& state) { run_condensed(state, cstr_qp()); }
void BM_VdpRateSizeCondensed(benchmark::State& state) { run_condensed(state, vdp_rate_qp()); }
void BM_CstrWideSizeCondensed(benchmark::State& state) { run_condensed(state, cstr_wide_qp()); }
void BM_CstrRateSizeCondensed(benchmark::State& state) { run_condensed(state, cstr_rate_qp()); }
void BM_Chain18SizeCondensed(benchmark::State& state) { run_condensed(state, chain18_qp()); }
void BM_HorizonSweepCondensed(benchmark::State& state) {
  const OcpQp qp = chain_qp(state.range(0));
  run_condensed(state, qp);
  state.SetComplexityN(state.range(0));
}
void BM_Crossover(benchmark::State& state) {
  run(state, lti_qp(state.range(0), state.range(1), state.range(2)));
}
void BM_CrossoverCondensed(benchmark::State& state) {
  run_condensed(state, lti_qp(state.range(0), state.range(1), state.range(2)));
}

BENCHMARK(BM_VdpSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_VdpRateSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrWideSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrRateSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Chain18Size)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_HorizonSweep)
    ->Arg(10)
    ->Arg(30)
    ->Arg(100)
    ->Arg(300)
    ->Arg(1000)
    ->Unit(benchmark::kMicrosecond)
    ->Complexity(benchmark::oN);
BENCHMARK(BM_VdpSizeCondensed)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrSizeCondensed)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_VdpRateSizeCondensed)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrWideSizeCondensed)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrRateSizeCondensed)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Chain18SizeCondensed)->Unit(benchmark::kMicrosecond);
// The crossover in N: the Riccati sweep's N = 10, 30, 100 and the points between.
BENCHMARK(BM_HorizonSweepCondensed)
    ->Arg(10)
    ->Arg(20)
    ->Arg(30)
    ->Arg(50)
    ->Arg(100)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Crossover)
    ->ArgsProduct({{10, 20, 40}, {2, 8, 32}, {1, 4}})
    ->ArgNames({"N", "nx", "nu"})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CrossoverCondensed)
    ->ArgsProduct({{10, 20, 40}, {2, 8, 32}, {1, 4}})
    ->ArgNames({"N", "nx", "nu"})
    ->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
