// The nmpc command line (SPEC.md): run, compare, paper, bench, sweep.
#include "runner.hpp"

#include <CLI/CLI.hpp>

#include "nmpc/core/process_tuning.hpp"

#include <cstdio>
#include <iostream>

namespace {

using namespace nmpc;
using namespace nmpc::cli;

int command_run(const std::string& path, const std::string& method_word, const std::string& solver_word,
                const std::string& out) {
  Scenario s = load_scenario(path);
  Method method = s.controller.method;
  SolverKind solver = s.controller.solver;
  // Command-line choices override the scenario's; their errors name the option.
  try {
    if (!method_word.empty()) method = parse_method(method_word);
  } catch (const SetupError& e) {
    throw ScenarioError(std::string("--method: ") + e.what());
  }
  // Without a solver from the command line or the file, the method's own default.
  if (!s.solver_given) solver = default_solver(method);
  try {
    if (!solver_word.empty()) solver = parse_solver(solver_word);
  } catch (const SetupError& e) {
    throw ScenarioError(std::string("--solver: ") + e.what());
  }
  RunRecord r = run_scenario(s, method, solver);
  if (!out.empty()) write_record(out, s, r);
  std::printf("%s %s/%s: median %.3f ms, mean %.3f ms, max %.3f ms per step; cost %.6g; %d failures\n",
              s.name.c_str(), r.method.c_str(), r.solver.c_str(), 1e3 * r.metrics.solve_time.median,
              1e3 * r.metrics.solve_time.mean, 1e3 * r.metrics.solve_time.max, r.metrics.closed_loop_cost,
              r.metrics.failures);
  return kExitOk;
}

void print_medians(const std::vector<ScenarioRuns>& all) {
  std::printf("%-12s %-26s %-7s %12s %12s\n", "scenario", "method", "solver", "median [ms]", "mean [ms]");
  for (const ScenarioRuns& sr : all)
    for (const RunRecord& r : sr.runs)
      std::printf("%-12s %-26s %-7s %12.4f %12.4f\n", r.scenario.c_str(), r.method.c_str(), r.solver.c_str(),
                  1e3 * r.metrics.solve_time.median, 1e3 * r.metrics.solve_time.mean);
}

}  // namespace

int main(int argc, char** argv) {
  nmpc::keep_heap_mapped();  // IPOPT's per-solve allocations, see process_tuning.hpp
  CLI::App app{"nmpc: nonlinear model predictive control, three discretization methods compared"};
  app.set_version_flag("--version", std::string("nmpc ") + NMPC_VERSION);
  app.require_subcommand(1);

  std::string scenario, method, solver, out;
  auto* run = app.add_subcommand("run", "Run one scenario in closed loop with one method and solver");
  run->add_option("scenario", scenario, "Scenario file (TOML)")->required();
  run->add_option("--method", method, "multiple-shooting (ms), collocation (dc), successive-linearization (sl)");
  run->add_option("--solver", solver, "ipopt, sqp or qp");
  run->add_option("--out", out, "Directory for trajectory.csv and summary.json");

  auto* compare = app.add_subcommand("compare", "Every method x solver on one scenario, with a report");
  compare->add_option("scenario", scenario, "Scenario file (TOML)")->required();
  std::string compare_out = "compare";
  compare->add_option("--out", compare_out, "Output directory")->capture_default_str();
  int steps_override = 0;
  compare->add_option("--steps", steps_override, "Closed-loop steps instead of the scenario's (a shortened run)")
      ->check(CLI::Range(1, 1000000));

  auto* paper = app.add_subcommand("paper", "Both paper scenarios x every method x solver, with the report");
  std::string paper_out = "results";
  paper->add_option("--out", paper_out, "Output directory")->capture_default_str();
  paper->add_option("--steps", steps_override, "Closed-loop steps instead of the scenarios' (a shortened run)")
      ->check(CLI::Range(1, 1000000));

  auto* bench = app.add_subcommand(
      "bench", "Per-step timing of every method x solver on the given scenarios (default: both paper scenarios)");
  std::vector<std::string> bench_files;
  bench->add_option("scenarios", bench_files, "Scenario files (TOML); none: the paper's vdp.toml and cstr.toml");
  std::string bench_out = "bench";
  bench->add_option("--out", bench_out, "Output directory for bench.json")->capture_default_str();
  int repeats = 5;
  bench->add_option("--repeat", repeats, "Closed loops per method x solver (all steps are samples)")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  bench->add_option("--steps", steps_override, "Closed-loop steps instead of the scenarios'")
      ->check(CLI::Range(1, 1000000));

  auto* sweep = app.add_subcommand(
      "sweep", "A campaign over the scenario's [sweep] table: initial states, plant parameters, method x solver "
               "pairs; resumable; under mpirun, across the ranks");
  sweep->add_option("scenario", scenario, "Scenario file (TOML) with a [sweep] table")->required();
  std::string sweep_out = "sweep";
  sweep->add_option("--out", sweep_out, "Output directory (a stopped sweep continues there)")->capture_default_str();
  int jobs = 0;
  sweep->add_option("--jobs", jobs, "Worker processes (default: every core; 1 under mpirun)")
      ->check(CLI::Range(1, 1024));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? kExitOk : kExitBadInput;
  }

  try {
    if (*run) return command_run(scenario, method, solver, out);
    if (*compare) {
      std::vector<Scenario> scenarios{load_scenario(scenario)};
      if (steps_override > 0) scenarios[0].steps = steps_override;
      print_medians(compare_scenarios(scenarios, compare_out, compare_report_options(scenarios[0])));
      std::printf("report: %s\n", (std::filesystem::path(compare_out) / "report.md").c_str());
      return kExitOk;
    }
    if (*paper) {
      std::vector<Scenario> scenarios = paper_scenarios();
      for (Scenario& sc : scenarios)
        if (steps_override > 0) sc.steps = steps_override;
      print_medians(compare_scenarios(scenarios, paper_out, paper_report_options()));
      std::printf("report: %s\n", (std::filesystem::path(paper_out) / "report.md").c_str());
      return kExitOk;
    }
    if (*sweep) return command_sweep(scenario, sweep_out, jobs);
    if (*bench) {
      std::vector<Scenario> scenarios;
      if (bench_files.empty()) scenarios = paper_scenarios();
      for (const std::string& f : bench_files) scenarios.push_back(load_scenario(f));
      for (Scenario& sc : scenarios)
        if (steps_override > 0) sc.steps = steps_override;
      run_bench(scenarios, repeats, bench_out);
      return kExitOk;
    }
  } catch (const ScenarioError& e) {
    std::fprintf(stderr, "nmpc: %s\n", e.what());
    return kExitBadInput;
  } catch (const SetupError& e) {
    std::fprintf(stderr, "nmpc: %s\n", e.what());
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc: error: %s\n", e.what());
    return kExitError;
  } catch (...) {
    std::fprintf(stderr, "nmpc: error: unknown exception\n");
    return kExitError;
  }
  return kExitError;
}
