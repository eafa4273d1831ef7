// Writes one closed-loop run's files in the format of SPEC.md: DIR/trajectory.csv and
// DIR/summary.json. Floats are written with 17 significant digits, so they read back exactly.
//
//     RunInfo info{"vdp", "multiple-shooting", "ipopt"};
//     write_run_output(dir, info, problem, log, compute_metrics(problem, log));
#pragma once

#include "nmpc/report/metrics.hpp"

#include <filesystem>
#include <string>

namespace nmpc {

struct RunInfo {
  std::string scenario;
  std::string method;
  std::string solver;
};

/// The text of summary.json (SPEC.md's keys, and the model, bounds and horizon), as
/// write_run_output writes it.
std::string summary_json(const RunInfo& info, const OcpProblem& problem, const ClosedLoopLog& log,
                         const ClosedLoopMetrics& metrics);

/// Creates `dir` if needed and writes trajectory.csv and summary.json. Throws std::runtime_error
/// naming the file when it cannot be written.
void write_run_output(const std::filesystem::path& dir, const RunInfo& info, const OcpProblem& problem,
                      const ClosedLoopLog& log, const ClosedLoopMetrics& metrics);

}  // namespace nmpc
