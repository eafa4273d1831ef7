// Campaigns: running a scenario with one method x solver, every method x solver on scenarios with
// the comparison report (`nmpc compare`, `nmpc paper`), and the per-step timing of `nmpc bench`.
// The command line and the Python package call these; the files they write follow SPEC.md.
//
//     Scenario s = load_scenario("examples/vdp.toml");
//     RunRecord r = run_scenario(s, Method::MultipleShooting, SolverKind::Sqp);
//     write_record("out/vdp-ms", s, r);                       // trajectory.csv, summary.json
//     compare_scenarios({s}, "out/compare", ReportOptions{});  // out/compare/report.md
#pragma once

#include "nmpc/report/comparison_report.hpp"
#include "nmpc/report/run_output.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <filesystem>
#include <functional>
#include <string>
#include <utility>
#include <vector>

namespace nmpc {

/// The method x solver pairs that exist in this build.
std::vector<std::pair<Method, SolverKind>> available_pairs();

/// Runs the closed loop of `scenario` with `method` x `solver`; with `progress`, reports it on
/// stderr. A method x solver the scenario cannot use throws ScenarioError naming the scenario.
/// `after_step(k)`, when given, is called after step k; an exception it throws ends the run and
/// leaves run_scenario (how the Python package stops a run on Ctrl-C).
RunRecord run_scenario(const Scenario& scenario, Method method, SolverKind solver, bool progress = true,
                       const std::function<void(int)>& after_step = {});

/// Writes the run's trajectory.csv and summary.json into dir.
void write_record(const std::filesystem::path& dir, const Scenario& scenario, const RunRecord& record);

/// The folder holding a shipped file (`examples`, `scripts`): share/nmpc/<sub> next to the
/// installed program or library, else the source tree's <sub>.
std::filesystem::path shipped_dir(const std::string& sub);

/// Runs the shipped plotting script `script_name` (scripts/) on `out` with Debian's python3 and
/// returns the figure stems it wrote under out/figures/ (PNG and SVG), or none and a `note` saying
/// why (matplotlib missing: how to draw them later).
std::vector<std::string> draw_figures_with(const std::filesystem::path& out, const std::string& script_name,
                                           std::string& note);

/// The paper's two scenarios as shipped (examples/vdp.toml, examples/cstr.toml).
std::vector<Scenario> paper_scenarios();
/// The report options of `nmpc compare` on `scenario` and of `nmpc paper`.
ReportOptions compare_report_options(const Scenario& scenario);
ReportOptions paper_report_options();

/// Runs every available method x solver on each scenario, writes each run under
/// out/<scenario>/<method>-<solver>/, the figures under out/figures/ and out/report.md. Nothing is
/// written when a run throws. With `progress`, each run reports on stderr.
std::vector<ScenarioRuns> compare_scenarios(const std::vector<Scenario>& scenarios, const std::filesystem::path& out,
                                            const ReportOptions& base_options, bool progress = true);

/// `nmpc bench`: every available method x solver on each scenario, `repeats` closed loops each,
/// in this one process; writes out/bench.json (SPEC.md) and returns its text. With `verbose`,
/// prints a table on stdout and each run's progress on stderr.
std::string run_bench(const std::vector<Scenario>& scenarios, int repeats, const std::filesystem::path& out,
                      bool verbose = true);

}  // namespace nmpc
