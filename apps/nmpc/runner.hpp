// What the commands share: running one scenario with one method x solver, finding the files
// shipped with nmpc, and the compare/paper pipeline (runs -> files -> figures -> report).
#pragma once

#include "nmpc/report/comparison_report.hpp"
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

/// The method x solver pairs that exist in this build.
std::vector<std::pair<Method, SolverKind>> available_pairs();

/// Runs the closed loop of `scenario` with `method` x `solver`, reporting progress on stderr.
RunRecord run_scenario(const Scenario& scenario, Method method, SolverKind solver);

/// Writes the run's trajectory.csv and summary.json into dir.
void write_record(const std::filesystem::path& dir, const Scenario& scenario, const RunRecord& record);

/// The folder holding a shipped file: share/nmpc/<sub> next to the installed program, else the
/// source tree's <sub>.
std::filesystem::path shipped_dir(const std::string& sub);

/// Runs every available method x solver on each scenario, writes each run under
/// out/<scenario>/<method>-<solver>/, the figures under out/figures/ and out/report.md.
std::vector<ScenarioRuns> compare_scenarios(const std::vector<Scenario>& scenarios, const std::filesystem::path& out,
                                            const ReportOptions& base_options);

/// `nmpc bench`: every available method x solver on each scenario, `repeats` closed loops each,
/// in this one process; writes out/bench.json (SPEC.md) and prints a table.
void run_bench(const std::vector<Scenario>& scenarios, int repeats, const std::filesystem::path& out);

}  // namespace nmpc::cli
