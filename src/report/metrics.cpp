#include "nmpc/report/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace nmpc {

SampleStats sample_stats(std::vector<double> s) {
  SampleStats out;
  if (s.empty()) return out;
  std::sort(s.begin(), s.end());
  const auto quantile = [&s](double q) {
    const double pos = q * static_cast<double>(s.size() - 1);
    const size_t lo = static_cast<size_t>(std::floor(pos));
    const size_t hi = std::min(lo + 1, s.size() - 1);
    return s[lo] + (pos - static_cast<double>(lo)) * (s[hi] - s[lo]);
  };
  out.mean = std::accumulate(s.begin(), s.end(), 0.0) / static_cast<double>(s.size());
  out.median = quantile(0.5);
  out.p95 = quantile(0.95);
  out.max = s.back();
  return out;
}

namespace {

double violation(double v, double lo, double hi) {
  if (!std::isfinite(v)) return std::numeric_limits<double>::infinity();
  return std::max({0.0, lo - v, v - hi});
}

}  // namespace

ClosedLoopMetrics compute_metrics(const OcpProblem& problem, const ClosedLoopLog& log) {
  ClosedLoopMetrics m;
  const int steps = log.steps();
  // Against the reference the controller saw at each step (the log's), else the constant one.
  const bool logged = log.Xref.rows() >= steps && log.Uref.rows() == steps && log.Xref.cols() == log.X.cols() &&
                      log.Uref.cols() == log.U.cols();
  Vector u_prev = logged && steps > 0 ? Vector(log.Uref.row(0).transpose()) : problem.us;
  for (int k = 0; k < steps; ++k) {
    const Vector x = log.X.row(k).transpose();
    const Vector u = log.U.row(k).transpose();
    m.closed_loop_cost += logged ? problem.stage_cost(x, u, log.Xref.row(k).transpose(), log.Uref.row(k).transpose())
                                 : problem.stage_cost(x, u);
    for (Index i = 0; i < u.size(); ++i) {
      m.max_constraint_violation =
          std::max({m.max_constraint_violation, violation(u[i], problem.u_min[i], problem.u_max[i]),
                    violation(u[i] - u_prev[i], problem.du_min[i], problem.du_max[i])});
    }
    u_prev = u;
  }
  // Path constraints at every step's (x_k, u_k), soft rows included (terminal rows bind the
  // prediction's end, not the closed loop). A row on x alone is not imposed on a measured
  // state, but the plant state still counts, as for the state bounds.
  if (problem.path.size() > 0) {
    Vector y(problem.path.size());
    for (int k = 0; k < steps; ++k) {
      const Vector x = log.X.row(k).transpose();
      const Vector u = log.U.row(k).transpose();
      if (!problem.path.function->eval(x, u, y)) {
        m.max_constraint_violation = std::numeric_limits<double>::infinity();
        continue;
      }
      for (Index i = 0; i < y.size(); ++i)
        m.max_constraint_violation =
            std::max(m.max_constraint_violation, violation(y[i], problem.path.lower[i], problem.path.upper[i]));
    }
  }
  // States: every logged state, the final one included.
  for (Index k = 0; k < log.X.rows(); ++k)
    for (Index i = 0; i < log.X.cols(); ++i)
      m.max_constraint_violation =
          std::max(m.max_constraint_violation, violation(log.X(k, i), problem.x_min[i], problem.x_max[i]));
  m.solve_time = sample_stats(log.solve_time_s);
  m.feedback_time = sample_stats(log.feedback_time_s.empty() ? log.solve_time_s : log.feedback_time_s);
  for (int it : log.iterations) {
    m.iterations_mean += it;
    m.iterations_max = std::max(m.iterations_max, it);
  }
  if (steps > 0) m.iterations_mean /= steps;
  m.failures = static_cast<int>(std::count_if(log.status.begin(), log.status.end(),
                                              [](const std::string& s) { return s != "ok"; }));
  return m;
}

}  // namespace nmpc
