#include "runner.hpp"

#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <unistd.h>

namespace nmpc::cli {

std::vector<std::pair<Method, SolverKind>> available_pairs() {
  return {{Method::MultipleShooting, SolverKind::Ipopt}, {Method::Collocation, SolverKind::Ipopt}};
}

RunRecord run_scenario(const Scenario& scenario, Method method, SolverKind solver) {
  ControllerOptions options = scenario.controller;
  options.method = method;
  options.solver = solver;
  auto controller = make_controller(scenario.problem, options);
  CvodesIntegrator plant(*scenario.problem.model, scenario.plant);

  RunRecord r{scenario.name, to_string(method), to_string(solver), {}, {}};
  const bool tty = isatty(fileno(stderr)) != 0;
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  const std::string label = "[" + r.scenario + "] " + r.method + "/" + r.solver;
  r.log = simulate_closed_loop(scenario.problem, *controller, plant, scenario.x0, scenario.steps, [&](int k) {
    if (tty) std::fprintf(stderr, "\r%s: step %d/%d, %.1f s", label.c_str(), k + 1, scenario.steps, elapsed());
  });
  r.metrics = compute_metrics(scenario.problem, r.log);
  std::fprintf(stderr, "%s%s: %d steps in %.2f s, median step %.3f ms, %d failures%s\n", tty ? "\r" : "",
               label.c_str(), r.log.steps(), elapsed(), 1e3 * r.metrics.solve_time.median, r.metrics.failures,
               r.log.termination.empty() ? "" : (", " + r.log.termination).c_str());
  return r;
}

void write_record(const std::filesystem::path& dir, const Scenario& scenario, const RunRecord& record) {
  write_run_output(dir, {record.scenario, record.method, record.solver}, scenario.problem, record.log,
                   record.metrics);
}

std::filesystem::path shipped_scenarios_dir() {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    for (const fs::path& candidate : {exe.parent_path().parent_path() / "share" / "nmpc" / "examples",
                                      fs::path(NMPC_SOURCE_DIR) / "examples"}) {
      if (fs::exists(candidate / "vdp.toml", ec)) return candidate;
    }
  }
  return fs::path(NMPC_SOURCE_DIR) / "examples";
}

namespace {

// The paper's mean times (2017, Python + CasADi) and the authors' code on a machine like ours
// (SPEC.md), per scenario and method, in ms.
struct Baseline {
  double paper_mean_ms;
  double authors_mean_ms;
  double authors_median_ms;
};
const std::map<std::pair<std::string, std::string>, Baseline>& baselines() {
  static const std::map<std::pair<std::string, std::string>, Baseline> b = {
      {{"van-der-pol", "multiple-shooting"}, {2.05, 3.15, 2.58}},
      {{"van-der-pol", "collocation"}, {2.90, 4.11, 3.36}},
      {{"van-der-pol", "successive-linearization"}, {1.95, 1.41, 1.23}},
      {{"cstr", "multiple-shooting"}, {15.17, 5.11, 4.43}},
      {{"cstr", "collocation"}, {12.36, 7.65, 6.82}},
      {{"cstr", "successive-linearization"}, {18.96, 6.83, 6.73}},
  };
  return b;
}

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace

std::vector<RunRecord> compare_scenarios(const std::vector<Scenario>& scenarios, const std::filesystem::path& out,
                                         bool paper_baselines) {
  std::vector<RunRecord> records;
  std::ostringstream md;
  md << "# nmpc comparison report\n\n";
  md << "Closed-loop runs of every method x solver; time per step is the wall time of the controller's whole "
        "step (Release build).\n\n";
  for (const Scenario& s : scenarios) {
    const ModelInfo& mi = s.problem.model->info();
    md << "## " << s.name << " (model `" << mi.name << "`)\n\n";
    md << "N = " << s.problem.N << ", Ts = " << s.problem.Ts << ' ' << mi.time_unit << ", " << s.steps
       << " closed-loop steps.\n\n";
    md << "| method | solver | mean [ms] | median [ms] | p95 [ms] | max [ms] | iterations (mean/max) | "
          "closed-loop cost | failures |";
    if (paper_baselines) md << " paper mean [ms] | authors' code here, mean [ms] | speed-up vs authors (mean) |";
    md << "\n|---|---|---|---|---|---|---|---|---|";
    if (paper_baselines) md << "---|---|---|";
    md << '\n';
    std::vector<const RunRecord*> runs;
    for (const auto& [method, solver] : available_pairs()) {
      records.push_back(run_scenario(s, method, solver));
      const RunRecord& r = records.back();
      write_record(out / s.name / (r.method + "-" + r.solver), s, r);
      const ClosedLoopMetrics& m = r.metrics;
      md << "| " << r.method << " | " << r.solver << " | " << fmt("%.3f", 1e3 * m.solve_time.mean) << " | "
         << fmt("%.3f", 1e3 * m.solve_time.median) << " | " << fmt("%.3f", 1e3 * m.solve_time.p95) << " | "
         << fmt("%.3f", 1e3 * m.solve_time.max) << " | " << fmt("%.1f", m.iterations_mean) << " / "
         << m.iterations_max << " | " << fmt("%.6g", m.closed_loop_cost) << " | " << m.failures << " |";
      if (paper_baselines) {
        auto it = baselines().find({mi.name, r.method});
        if (it != baselines().end()) {
          md << ' ' << fmt("%.2f", it->second.paper_mean_ms) << " | " << fmt("%.2f", it->second.authors_mean_ms)
             << " | " << fmt("%.1fx", it->second.authors_mean_ms / (1e3 * m.solve_time.mean)) << " |";
        } else {
          md << " - | - | - |";
        }
      }
      md << '\n';
    }
    // The paper: the inputs of the methods are "almost equal". Largest difference, each input
    // scaled by its largest magnitude over the runs.
    const size_t first = records.size() - available_pairs().size();
    double max_diff = 0.0;
    for (size_t a = first; a < records.size(); ++a) {
      for (size_t b = a + 1; b < records.size(); ++b) {
        const Matrix& Ua = records[a].log.U;
        const Matrix& Ub = records[b].log.U;
        const Index rows = std::min(Ua.rows(), Ub.rows());
        for (Index i = 0; i < Ua.cols(); ++i) {
          const double scale = std::max(Ua.col(i).cwiseAbs().maxCoeff(), 1e-300);
          max_diff = std::max(max_diff, (Ua.col(i).head(rows) - Ub.col(i).head(rows)).cwiseAbs().maxCoeff() / scale);
        }
      }
    }
    md << "\nLargest difference between the methods' inputs (scaled by each input's largest magnitude): "
       << fmt("%.3g", max_diff) << ".\n\n";
  }
  std::filesystem::create_directories(out);
  std::ofstream f(out / "report.md");
  f << md.str();
  if (!f) throw std::runtime_error((out / "report.md").string() + ": write failed");
  return records;
}

}  // namespace nmpc::cli
