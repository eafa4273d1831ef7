// One closed-loop MPC step of our SQP (ms/sqp, dc/sqp) beside IPOPT on multiple shooting
// (ms/ipopt), on both scenarios (examples/vdp.toml, examples/cstr.toml), in the same process run.
//
// Each benchmark runs the scenario's closed loop (controller + CVODES plant; the scenario's initial
// guess, and for sqp also `shift` and the real-time iteration) over and over, a fresh controller
// per pass; the time of an iteration is the controller's
// own ControlStep::time_s (the whole step: guess, solve, fallback), set as manual time, so neither
// the plant nor the controller's construction is counted. Counters: `iters_per_step` (solver
// iterations), and for sqp `ipopt_over_sqp`, the mean ms/ipopt step of the same scenario (measured
// earlier in this run) over this one, and `us_per_iteration`. SqpHorizonSweep/N: the VdP ms/sqp
// closed loop at horizons N = 10 .. 1000 (the N-scaling; benchmarks/fit_slope.py fits it).
//
//     build-sqp/benchmarks/bench_sqp --benchmark_min_time=2
//
// Common mistakes: the ratio needs the ms/ipopt benchmark of the scenario to run first (it is
// registered first; a --benchmark_filter without it reports a ratio of 0).
#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/core/process_tuning.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>
#include <string>

namespace {

using nmpc::ControllerOptions;
using nmpc::Method;
using nmpc::Scenario;
using nmpc::SolverKind;

std::map<std::string, double>& ipopt_mean_step() {
  static std::map<std::string, double> means;
  return means;
}

Scenario load(const std::string& file) {
  const std::filesystem::path examples = std::filesystem::path(__FILE__).parent_path().parent_path() / "examples";
  return nmpc::load_scenario(examples / file);
}

// How the solver is used: from the scenario's own initial guess, from the shifted previous
// solution (primal and dual), or as a real-time iteration (shift, one QP step per MPC step).
enum class Variant { ScenarioGuess, Shift, RealTimeIteration };

void closed_loop_step(benchmark::State& state, const std::string& file, Method method, SolverKind solver,
                      Variant variant, int horizon) {
  const bool shift = variant != Variant::ScenarioGuess;
  Scenario s = load(file);
  if (horizon > 0) s.problem.N = horizon;  // 0: the scenario's own
  ControllerOptions options = s.controller;
  options.method = method;
  options.solver = solver;
  if (shift) options.initial_guess = nmpc::InitialGuess::Shift;
  options.sqp.real_time_iteration = variant == Variant::RealTimeIteration;
  nmpc::CvodesIntegrator plant(*s.problem.model, s.plant);
  std::unique_ptr<nmpc::MpcController> controller;
  nmpc::Vector x = s.x0, x_next(s.x0.size()), u(s.problem.nu()), u_prev = s.problem.us;
  int k = s.steps;  // start a new pass at the first iteration
  double total_time = 0.0, total_iterations = 0.0;
  long steps = 0;
  for (auto _ : state) {
    if (k == s.steps) {
      controller = nmpc::make_controller(s.problem, options);
      x = s.x0;
      u_prev = s.problem.us;
      k = 0;
    }
    const nmpc::ControlStep step = controller->step(x, u_prev, u);
    state.SetIterationTime(step.time_s);
    if (step.status != nmpc::SolveStatus::Solved) {
      state.SkipWithError(("step " + std::to_string(k) + ": " + step.status_word).c_str());
      break;
    }
    total_time += step.time_s;
    total_iterations += step.iterations;
    ++steps;
    if (!plant.integrate(x, u, s.problem.Ts, x_next).ok) {
      state.SkipWithError("plant integration failed");
      break;
    }
    x = x_next;
    u_prev = u;
    ++k;
  }
  if (steps == 0) return;
  const double mean = total_time / static_cast<double>(steps);
  state.counters["iters_per_step"] = total_iterations / static_cast<double>(steps);
  state.counters["us_per_iteration"] = 1e6 * total_time / std::max(1.0, total_iterations);
  state.counters["mean_step_us"] = 1e6 * mean;
  if (solver == SolverKind::Ipopt && !shift) {
    ipopt_mean_step()[file] = mean;
  } else {
    const auto it = ipopt_mean_step().find(file);
    state.counters["ipopt_over_sqp"] = it == ipopt_mean_step().end() ? 0.0 : it->second / mean;
  }
}

void add(const std::string& name, const std::string& file, Method method, SolverKind solver, Variant variant) {
  benchmark::RegisterBenchmark(name.c_str(), closed_loop_step, file, method, solver, variant, 0)
      ->UseManualTime()
      ->Unit(benchmark::kMicrosecond);
}

void register_scenario(const std::string& file, const std::string& tag) {
  // ms/ipopt first: the sqp rows divide by its mean. The scenario's own initial guess (VdP: zeros,
  // CSTR: reference), then the sqp rows again with the shift warm start (primal and dual), then as
  // real-time iterations.
  const std::string base = "ClosedLoopStep/" + tag + "/";
  add(base + "ms_ipopt", file, Method::MultipleShooting, SolverKind::Ipopt, Variant::ScenarioGuess);
  add(base + "ms_sqp", file, Method::MultipleShooting, SolverKind::Sqp, Variant::ScenarioGuess);
  add(base + "dc_sqp", file, Method::Collocation, SolverKind::Sqp, Variant::ScenarioGuess);
  add(base + "ms_sqp_shift", file, Method::MultipleShooting, SolverKind::Sqp, Variant::Shift);
  add(base + "dc_sqp_shift", file, Method::Collocation, SolverKind::Sqp, Variant::Shift);
  add(base + "ms_sqp_rti", file, Method::MultipleShooting, SolverKind::Sqp, Variant::RealTimeIteration);
  add(base + "dc_sqp_rti", file, Method::Collocation, SolverKind::Sqp, Variant::RealTimeIteration);
}

// The SQP's cost growth in N (issue 11: linear, slope 1.0 +- 0.1): the VdP closed loop with
// multiple shooting and the shift guess at N = 10 .. 1000 (Ts, cost and bounds of vdp.toml).
// benchmarks/fit_slope.py --family SqpHorizonSweep/ --iterations iters_per_step fits the log-log
// slope of the step time and of the time per SQP iteration.
void register_horizon_sweep() {
  for (int N : {10, 30, 100, 300, 1000}) {
    benchmark::RegisterBenchmark(("SqpHorizonSweep/" + std::to_string(N)).c_str(), closed_loop_step,
                                 std::string("vdp.toml"), Method::MultipleShooting, SolverKind::Sqp,
                                 Variant::Shift, N)
        ->UseManualTime()
        ->Unit(benchmark::kMicrosecond);
  }
}

}  // namespace

int main(int argc, char** argv) {
  nmpc::keep_heap_mapped();  // IPOPT's fair time (see process_tuning.hpp); our SQP does not allocate
  register_scenario("vdp.toml", "vdp");
  register_scenario("cstr.toml", "cstr");
  register_horizon_sweep();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
