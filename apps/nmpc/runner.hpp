// What the commands share: running one scenario with one method x solver, and finding the
// scenarios shipped with nmpc.
#pragma once

#include "nmpc/report/metrics.hpp"
#include "nmpc/report/run_output.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace nmpc::cli {

/// Exit statuses of SPEC.md.
inline constexpr int kExitOk = 0;
inline constexpr int kExitError = 1;
inline constexpr int kExitBadInput = 2;

struct RunRecord {
  std::string scenario, method, solver;
  ClosedLoopLog log;
  ClosedLoopMetrics metrics;
};

/// The method x solver pairs that exist in this build.
std::vector<std::pair<Method, SolverKind>> available_pairs();

/// Runs the closed loop of `scenario` with `method` x `solver`, reporting progress on stderr.
RunRecord run_scenario(const Scenario& scenario, Method method, SolverKind solver);

/// Writes the run's trajectory.csv and summary.json into dir.
void write_record(const std::filesystem::path& dir, const Scenario& scenario, const RunRecord& record);

/// The folder holding the shipped scenarios (examples/vdp.toml, examples/cstr.toml).
std::filesystem::path shipped_scenarios_dir();

/// Runs every available method x solver on each scenario, writes each run under
/// out/<scenario>/<method>-<solver>/ and out/report.md. Returns the records.
std::vector<RunRecord> compare_scenarios(const std::vector<Scenario>& scenarios, const std::filesystem::path& out,
                                         bool paper_baselines);

}  // namespace nmpc::cli
