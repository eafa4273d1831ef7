// RiccatiIpm::solve() on QPs of the sizes the successive-linearization method produces:
//  - VdP size: nx = 2, nu = 1, N = 10, input bounds -0.75 <= u <= 1;
//  - CSTR size: nx = 3, nu = 2, N = 15, input bounds and nu general rows per stage (the rate
//    limits |u_k - u_{k-1}| <= du, written on an input-increment form D u_k with bounds);
//  - VdP with rate-bound augmentation: nx = 3 (x and the previous input), nu = 1, N = 40;
//  - a wider CSTR-like size: nx = 5, nu = 4, N = 20, input bounds and nu general rows;
//  - a horizon sweep N = 10 .. 1000 at nx = 4, nu = 2 with input bounds: time grows linearly in N.
// Each benchmark solves the same QP from a cold start; setup() is outside the timed loop.
#include "nmpc/qp/riccati_ipm.hpp"

#include <benchmark/benchmark.h>

#include <cmath>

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

void run(benchmark::State& state, const OcpQp& qp) {
  nmpc::RiccatiIpm ipm;
  ipm.setup(qp.dims);
  nmpc::OcpQpSolution sol(qp.dims);
  int iterations = 0;
  for (auto _ : state) {
    const nmpc::RiccatiIpmResult res = ipm.solve(qp, sol);
    if (res.status != nmpc::SolveStatus::Solved) {
      state.SkipWithError(res.message);
      break;
    }
    iterations = res.iterations;
    benchmark::DoNotOptimize(sol.u[0].data());
  }
  state.counters["ipm_iterations"] = iterations;
}

void BM_VdpSize(benchmark::State& state) { run(state, vdp_qp()); }
void BM_CstrSize(benchmark::State& state) { run(state, cstr_qp()); }
void BM_VdpRateSize(benchmark::State& state) { run(state, vdp_rate_qp()); }
void BM_CstrWideSize(benchmark::State& state) { run(state, cstr_wide_qp()); }
void BM_HorizonSweep(benchmark::State& state) {
  const OcpQp qp = chain_qp(state.range(0));
  run(state, qp);
  state.SetComplexityN(state.range(0));
}

BENCHMARK(BM_VdpSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_VdpRateSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CstrWideSize)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_HorizonSweep)
    ->Arg(10)
    ->Arg(20)
    ->Arg(50)
    ->Arg(100)
    ->Arg(200)
    ->Arg(500)
    ->Arg(1000)
    ->Unit(benchmark::kMicrosecond)
    ->Complexity(benchmark::oN);

}  // namespace

BENCHMARK_MAIN();
