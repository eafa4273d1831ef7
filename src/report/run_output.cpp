#include "nmpc/report/run_output.hpp"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <vector>
#include <stdexcept>

namespace nmpc {
namespace {

std::string num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// JSON has no infinity: absent bounds are written as null.
nlohmann::json finite_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

}  // namespace

std::string summary_json(const RunInfo& info, const OcpProblem& problem, const ClosedLoopLog& log,
                         const ClosedLoopMetrics& metrics) {
  const ModelInfo& mi = problem.model->info();
  const int steps = log.steps();
  nlohmann::json j;
  j["scenario"] = info.scenario;
  j["method"] = info.method;
  j["solver"] = info.solver;
  j["model"] = mi.name;
  j["steps"] = steps;
  j["Ts"] = problem.Ts;
  j["N"] = problem.N;
  j["time_unit"] = mi.time_unit;
  j["state_names"] = mi.state_names;
  j["control_names"] = mi.control_names;
  j["state_units"] = mi.state_units;
  j["control_units"] = mi.control_units;
  std::vector<double> final_state(log.X.cols());
  for (Index i = 0; i < log.X.cols(); ++i) final_state[i] = log.X(log.X.rows() - 1, i);
  j["final_state"] = final_state;
  j["closed_loop_cost"] = metrics.closed_loop_cost;
  j["solve_time_s"] = {{"mean", metrics.solve_time.mean},
                       {"median", metrics.solve_time.median},
                       {"p95", metrics.solve_time.p95},
                       {"max", metrics.solve_time.max}};
  // The feedback phase of each step (real-time iteration: from the measured state to the input;
  // the whole step for every other controller).
  j["feedback_time_s"] = {{"mean", metrics.feedback_time.mean},
                          {"median", metrics.feedback_time.median},
                          {"p95", metrics.feedback_time.p95},
                          {"max", metrics.feedback_time.max}};
  j["iterations"] = {{"mean", metrics.iterations_mean}, {"max", metrics.iterations_max}};
  j["failures"] = metrics.failures;
  j["retried_steps"] = log.retried_steps;  // solved again from the rollout guess (ok or not)
  j["max_constraint_violation"] = finite_or_null(metrics.max_constraint_violation);
  const auto bound_list = [](const Vector& v) {
    nlohmann::json a = nlohmann::json::array();
    for (Index i = 0; i < v.size(); ++i) a.push_back(finite_or_null(v[i]));
    return a;
  };
  j["bounds"] = {{"x_min", bound_list(problem.x_min)}, {"x_max", bound_list(problem.x_max)},
                 {"u_min", bound_list(problem.u_min)}, {"u_max", bound_list(problem.u_max)},
                 {"du_min", bound_list(problem.du_min)}, {"du_max", bound_list(problem.du_max)}};
  // The reference the controller tracked: constant (xs, us), or per step (stage 0's at k Ts, the
  // final state's at steps Ts) when it moves; the figures draw it.
  nlohmann::json ref;
  const auto row = [](const Matrix& M, Index k) {
    std::vector<double> v(static_cast<std::size_t>(M.cols()));
    for (Index i = 0; i < M.cols(); ++i) v[static_cast<std::size_t>(i)] = M(k, i);
    return v;
  };
  if (problem.reference.empty() || log.Xref.rows() != log.X.rows() || log.Uref.rows() != log.U.rows()) {
    ref["kind"] = "constant";
    ref["xs"] = std::vector<double>(problem.xs.data(), problem.xs.data() + problem.xs.size());
    ref["us"] = std::vector<double>(problem.us.data(), problem.us.data() + problem.us.size());
  } else {
    ref["kind"] = problem.reference.kind() == ReferenceSchedule::Kind::Changes ? "changes" : "table";
    nlohmann::json t = nlohmann::json::array(), xs = nlohmann::json::array(), us = nlohmann::json::array();
    for (Index k = 0; k < log.Xref.rows(); ++k) {
      t.push_back(static_cast<double>(k) * log.Ts);
      xs.push_back(row(log.Xref, k));
    }
    for (Index k = 0; k < log.Uref.rows(); ++k) us.push_back(row(log.Uref, k));
    ref["t"] = t;
    ref["xs"] = xs;
    ref["us"] = us;
  }
  j["reference"] = ref;
  j["completed"] = log.termination.empty();
  if (!log.termination.empty()) j["termination"] = log.termination;

  return j.dump(2) + '\n';
}

void write_run_output(const std::filesystem::path& dir, const RunInfo& info, const OcpProblem& problem,
                      const ClosedLoopLog& log, const ClosedLoopMetrics& metrics) {
  std::filesystem::create_directories(dir);
  const int steps = log.steps();

  const auto csv_path = dir / "trajectory.csv";
  std::ofstream csv(csv_path);
  if (!csv) throw std::runtime_error(csv_path.string() + ": cannot open for writing");
  csv << "step,t";
  for (Index i = 0; i < log.X.cols(); ++i) csv << ",x" << i + 1;
  for (Index i = 0; i < log.U.cols(); ++i) csv << ",u" << i + 1;
  csv << ",solve_time_s,iterations,status\n";
  for (int k = 0; k < steps; ++k) {
    csv << k << ',' << num(k * log.Ts);
    for (Index i = 0; i < log.X.cols(); ++i) csv << ',' << num(log.X(k, i));
    for (Index i = 0; i < log.U.cols(); ++i) csv << ',' << num(log.U(k, i));
    csv << ',' << num(log.solve_time_s[k]) << ',' << log.iterations[k] << ',' << log.status[k] << '\n';
  }
  if (!csv) throw std::runtime_error(csv_path.string() + ": write failed");

  const auto json_path = dir / "summary.json";
  std::ofstream js(json_path);
  if (!js) throw std::runtime_error(json_path.string() + ": cannot open for writing");
  js << summary_json(info, problem, log, metrics);
  if (!js) throw std::runtime_error(json_path.string() + ": write failed");
}

}  // namespace nmpc
