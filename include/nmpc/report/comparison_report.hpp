// The comparison report of `nmpc compare` and `nmpc paper`: per scenario its setup, a table of the
// time per MPC step (mean, median, p95, max), iterations and closed-loop cost for every method x
// solver (beside the paper's and the authors' times where known), the largest difference between
// the methods' inputs, the figures, and the machine it ran on. Written as Markdown.
//
//     std::vector<ScenarioRuns> runs = ...;      // each scenario with its RunRecords
//     write_comparison_report(out / "report.md", runs, {.paper_baselines = true, ...});
#pragma once

#include "nmpc/report/metrics.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace nmpc {

/// One closed-loop run and its metrics.
struct RunRecord {
  std::string scenario, method, solver;
  ClosedLoopLog log;
  ClosedLoopMetrics metrics;
};

struct ScenarioRuns {
  const Scenario* scenario = nullptr;
  std::vector<RunRecord> runs;
};

/// Published per-step times for a model x method, in ms (0 when unknown).
struct TimeBaseline {
  double paper_mean_ms = 0.0;     ///< the paper (2017, Python + CasADi)
  double authors_mean_ms = 0.0;   ///< the authors' code on a machine like ours (SPEC.md)
  double authors_median_ms = 0.0;
};
/// The baselines of SPEC.md for the paper's models ("van-der-pol", "cstr"); zeros otherwise.
TimeBaseline paper_baseline(const std::string& model, const std::string& method);

struct ReportOptions {
  std::string title = "nmpc comparison report";
  bool paper_baselines = false;              ///< add the paper's and the authors' times
  std::vector<std::string> figures;          ///< figure stems under figures/ (PNG and SVG)
  std::string figures_note;                  ///< shown when there are no figures (how to get them)
};

/// Largest |u_a - u_b| between any two runs, each input scaled by its largest magnitude.
double max_scaled_input_difference(const std::vector<RunRecord>& runs);

/// The machine, compiler and build type, one line each (for the report's last section).
std::string build_and_machine_description();

/// Writes the report to `path`; throws std::runtime_error naming the file if it cannot.
void write_comparison_report(const std::filesystem::path& path, const std::vector<ScenarioRuns>& scenarios,
                             const ReportOptions& options);

}  // namespace nmpc
