// Metrics of a closed-loop run, as summary.json reports them (SPEC.md): the closed-loop cost at the
// applied states and inputs, the largest violation of the input, rate and state bounds, solve-time
// statistics and failures. Computed from a ClosedLoopLog and the controller's OcpProblem.
//
//     ClosedLoopMetrics m = compute_metrics(problem, log);
//     m.solve_time.median   // seconds
#pragma once

#include "nmpc/closed_loop/closed_loop_simulator.hpp"

#include <vector>

namespace nmpc {

struct SampleStats {
  double mean = 0.0, median = 0.0, p95 = 0.0, max = 0.0;
};
/// Mean, median, 95th percentile (linear interpolation) and maximum; zeros for no samples.
SampleStats sample_stats(std::vector<double> samples);

struct ClosedLoopMetrics {
  double closed_loop_cost = 0.0;          ///< sum_{k<steps} stage cost at (x_k, u_k), against the reference of k Ts
  double max_constraint_violation = 0.0;  ///< input, rate (u_{-1} = us), state bounds and path rows, 0 when none
  SampleStats solve_time;                 ///< seconds per controller step
  SampleStats feedback_time;              ///< its feedback phase (real-time iteration; else the whole step)
  double iterations_mean = 0.0;
  int iterations_max = 0;
  int failures = 0;                       ///< steps whose status is not "ok"
};

ClosedLoopMetrics compute_metrics(const OcpProblem& problem, const ClosedLoopLog& log);

}  // namespace nmpc
