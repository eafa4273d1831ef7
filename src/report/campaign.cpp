#include "nmpc/report/campaign.hpp"

#include "nmpc/core/subprocess.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

#include <dlfcn.h>
#include <sys/wait.h>
#include <unistd.h>

namespace nmpc {

std::vector<std::pair<Method, SolverKind>> available_pairs() {
  return {{Method::MultipleShooting, SolverKind::Ipopt},
          {Method::MultipleShooting, SolverKind::Sqp},
          {Method::Collocation, SolverKind::Ipopt},
          {Method::Collocation, SolverKind::Sqp},
          {Method::SuccessiveLinearization, SolverKind::Qp},
          {Method::SuccessiveLinearization, SolverKind::Ipopt}};
}

RunRecord run_scenario(const Scenario& scenario, Method method, SolverKind solver, bool progress,
                       const std::function<void(int)>& after_step) {
  ControllerOptions options = scenario.controller;
  options.method = method;
  options.solver = solver;
  std::unique_ptr<MpcController> controller;
  try {
    controller = make_controller(scenario.problem, options);
  } catch (const SetupError& e) {
    // A method x solver the scenario cannot use is a fault of the input: name the file.
    throw ScenarioError((scenario.path.empty() ? scenario.name : scenario.path.string()) + ": " + e.what());
  }
  CvodesIntegrator plant(scenario.plant_or_model(), scenario.plant);

  RunRecord r{scenario.name, to_string(method), to_string(solver), {}, {}};
  const bool tty = progress && isatty(fileno(stderr)) != 0;
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  const std::string label = "[" + r.scenario + "] " + r.method + "/" + r.solver;
  // Live progress: rewritten in place on a terminal, a line every quarter of the run otherwise.
  const int quarter = std::max(1, scenario.steps / 4);
  r.log = simulate_closed_loop(scenario.problem, *controller, plant, scenario.x0, scenario.steps, scenario.disturbance,
                               [&](int k) {
    if (after_step) after_step(k);
    if (!progress) return;
    if (tty)
      std::fprintf(stderr, "\r%s: step %d/%d, %.1f s", label.c_str(), k + 1, scenario.steps, elapsed());
    else if ((k + 1) % quarter == 0 && k + 1 < scenario.steps)
      std::fprintf(stderr, "%s: step %d/%d, %.1f s\n", label.c_str(), k + 1, scenario.steps, elapsed());
  });
  r.metrics = compute_metrics(scenario.problem, r.log);
  if (!progress) return r;
  std::fprintf(stderr, "%s%s: %d steps in %.2f s, median step %.3f ms, %d failures%s\n", tty ? "\r" : "",
               label.c_str(), r.log.steps(), elapsed(), 1e3 * r.metrics.solve_time.median, r.metrics.failures,
               r.log.termination.empty() ? "" : (", " + r.log.termination).c_str());
  return r;
}

void write_record(const std::filesystem::path& dir, const Scenario& scenario, const RunRecord& record) {
  write_run_output(dir, {record.scenario, record.method, record.solver}, scenario.problem, record.log,
                   record.metrics);
}

namespace {

// Where this library's file is (libnmpc.so), empty when unknown.
std::filesystem::path library_file() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&available_pairs), &info) == 0 || info.dli_fname == nullptr) return {};
  std::error_code ec;
  const auto p = std::filesystem::canonical(info.dli_fname, ec);
  return ec ? std::filesystem::path() : p;
}

}  // namespace

std::filesystem::path shipped_dir(const std::string& sub) {
  namespace fs = std::filesystem;
  std::error_code ec;
  // Installed: PREFIX/bin/nmpc or PREFIX/<libdir>/libnmpc.so, with PREFIX/share/nmpc/<sub>.
  // The library first: a Python interpreter's /proc/self/exe says nothing about where nmpc is.
  std::vector<fs::path> candidates;
  if (const fs::path lib = library_file(); !lib.empty()) {
    // libdir is lib/ or lib/<multiarch>/.
    candidates.push_back(lib.parent_path().parent_path() / "share" / "nmpc" / sub);
    candidates.push_back(lib.parent_path().parent_path().parent_path() / "share" / "nmpc" / sub);
  }
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) candidates.push_back(exe.parent_path().parent_path() / "share" / "nmpc" / sub);
  for (const fs::path& c : candidates)
    if (fs::is_directory(c, ec)) return c;
  return fs::path(NMPC_SOURCE_DIR) / sub;
}

namespace {

std::string fmt_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2e", v);
  return buf;
}

}  // namespace

std::vector<std::string> draw_figures_with(const std::filesystem::path& out, const std::string& script_name,
                                           std::string& note) {
  const auto script = shipped_dir("scripts") / script_name;
  const auto list = out / "figures" / ".written";
  std::filesystem::create_directories(out / "figures");
  // Debian's interpreter, which has Debian's matplotlib; another python3 on PATH may not.
  const std::string python = std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  std::fprintf(stderr, "drawing figures with %s\n", script.c_str());
  // No shell: the paths go to the script as they are.
  const ProcessResult r = run_process({python, script.string(), out.string()}, list, {}, 600.0);
  const int code = r.exit_code;
  std::vector<std::string> stems;
  if (code == 0) {
    std::ifstream f(list);
    for (std::string line; std::getline(f, line);) {
      if (line.rfind("figures/", 0) == 0 && line.size() > 12) stems.push_back(line.substr(8, line.size() - 12));
    }
  } else if (code == 3) {
    note = "matplotlib is not installed, so no figures were drawn; install it (Debian: `apt-get install "
           "python3-matplotlib`) and run `" + python + " " + script.string() + " " + out.string() + "`.";
  } else {
    note = "the plotting script failed (" + (r.started ? "exit " + std::to_string(code) : r.error) + "); run `" +
           python + " " + script.string() + " " + out.string() + "` to see why.";
  }
  std::error_code ec;
  std::filesystem::remove(list, ec);
  return stems;
}

std::vector<Scenario> paper_scenarios() {
  const auto dir = shipped_dir("examples");
  return {load_scenario(dir / "vdp.toml"), load_scenario(dir / "cstr.toml")};
}

ReportOptions compare_report_options(const Scenario& scenario) {
  ReportOptions options;
  options.title = "nmpc compare: " + scenario.name;
  return options;
}

ReportOptions paper_report_options() {
  ReportOptions options;
  options.title = "nmpc paper: the comparison of Sanchez et al. (2017), reproduced";
  options.paper_baselines = true;
  return options;
}

std::vector<ScenarioRuns> compare_scenarios(const std::vector<Scenario>& scenarios, const std::filesystem::path& out,
                                            const ReportOptions& base_options, bool progress) {
  std::vector<ScenarioRuns> all;
  const auto pairs = available_pairs();
  for (const Scenario& s : scenarios) {
    ScenarioRuns sr;
    sr.scenario = &s;
    for (const auto& [method, solver] : pairs) sr.runs.push_back(run_scenario(s, method, solver, progress));
    all.push_back(std::move(sr));
  }
  // Files only once every run completed: an error above leaves `out` untouched.
  for (const ScenarioRuns& sr : all)
    for (const RunRecord& r : sr.runs) write_record(out / sr.scenario->name / (r.method + "-" + r.solver), *sr.scenario, r);
  ReportOptions options = base_options;
  options.figures = draw_figures_with(out, "plot_runs.py", options.figures_note);
  write_comparison_report(out / "report.md", all, options);
  return all;
}

std::string run_bench(const std::vector<Scenario>& scenarios, int repeats, const std::filesystem::path& out,
                      bool verbose) {
  nlohmann::json rows = nlohmann::json::array();
  int name_width = 6;  // the table's first column fits the longest scenario name
  for (const Scenario& s : scenarios) name_width = std::max(name_width, static_cast<int>(s.name.size()));
  if (verbose)
    std::printf("%-*s %-26s %-7s %12s %14s %12s %12s %8s %10s %10s %14s\n", name_width, "scen.", "method", "solver",
                "median [ms]", "feedback [ms]", "p95 [ms]", "max [ms]", "iter.", "vs IPOPT", "vs authors",
                "u_diff_ipopt");
  for (const Scenario& s : scenarios) {
    if (verbose && s.text_model)
      std::printf("%s: text model %s in %.3f s (%s)\n", s.name.c_str(),
                  s.model_load.cache_hit ? "loaded from the cache" : "compiled", s.model_load.seconds,
                  s.model_load.library.c_str());
    // The IPOPT run of each method is the reference of that method's other solvers: its inputs
    // for u_diff_vs_ipopt, its median step for speedup_vs_ipopt (timed first, in this run).
    std::map<std::string, Matrix> ipopt_inputs;
    std::map<std::string, double> ipopt_median_s;
    struct Timed {
      RunRecord record;
      std::vector<double> step_s, feedback_s;  // every closed loop's steps, whole and feedback phase
      std::vector<int> iterations;             // every closed loop's steps
      int failures = 0;                        // failed steps over every closed loop
    };
    std::vector<Timed> results;
    auto pairs = available_pairs();
    std::stable_partition(pairs.begin(), pairs.end(), [](const auto& p) { return p.second == SolverKind::Ipopt; });
    auto time_runs = [&](const Scenario& scenario, Method method, SolverKind solver, const char* solver_name) {
      Timed t;
      for (int r = 0; r < repeats; ++r) {
        t.record = run_scenario(scenario, method, solver, verbose);
        t.step_s.insert(t.step_s.end(), t.record.log.solve_time_s.begin(), t.record.log.solve_time_s.end());
        t.feedback_s.insert(t.feedback_s.end(), t.record.log.feedback_time_s.begin(),
                            t.record.log.feedback_time_s.end());
        t.iterations.insert(t.iterations.end(), t.record.log.iterations.begin(), t.record.log.iterations.end());
        t.failures += t.record.metrics.failures;
      }
      if (solver_name != nullptr) t.record.solver = solver_name;
      if (solver == SolverKind::Ipopt) {
        ipopt_inputs[t.record.method] = t.record.log.U;
        ipopt_median_s[t.record.method] = sample_stats(t.step_s).median;
      }
      results.push_back(std::move(t));
    };
    for (const auto& [method, solver] : pairs) time_runs(s, method, solver, nullptr);
    // Real-time iteration (solver "sqp-rti"): its step is a preparation (shift, linearize, build
    // the QP) and a feedback (embed the measured state, solve the QP); both phases are timed.
    Scenario rti = s;
    rti.controller.sqp.real_time_iteration = true;
    rti.controller.initial_guess = InitialGuess::Shift;
    for (Method method : {Method::MultipleShooting, Method::Collocation}) time_runs(rti, method, SolverKind::Sqp, "sqp-rti");
    for (const Timed& t : results) {
      const RunRecord& r = t.record;
      const std::vector<double>& times = t.step_s;
      const SampleStats st = sample_stats(times);
      const SampleStats feedback = sample_stats(t.feedback_s);
      nlohmann::json diff;  // null when the method has no IPOPT run to compare with
      if (auto it = ipopt_inputs.find(r.method); it != ipopt_inputs.end()) {
        RunRecord ref;
        ref.log.U = it->second;
        diff = max_scaled_input_difference({ref, r});
      }
      nlohmann::json speedup;  // null without an IPOPT row of the method (or a zero median)
      if (auto it = ipopt_median_s.find(r.method); it != ipopt_median_s.end() && st.median > 0.0)
        speedup = it->second / st.median;
      // Iterations of the row's solver per step over every closed loop (IPOPT's, the SQP's, the QP
      // solver's interior-point iterations): median_step_s / mean_iterations is the time per iteration.
      double iterations_sum = 0.0;
      for (int it : t.iterations) iterations_sum += it;
      const double mean_iterations =
          t.iterations.empty() ? 0.0 : iterations_sum / static_cast<double>(t.iterations.size());
      rows.push_back({{"scenario", s.name},
                      {"method", r.method},
                      {"solver", r.solver},
                      {"median_step_s", st.median},
                      {"median_feedback_s", feedback.median},
                      {"p95_step_s", st.p95},
                      {"max_step_s", st.max},
                      {"mean_step_s", st.mean},
                      {"steps", times.size()},
                      {"u_diff_vs_ipopt", diff},
                      {"speedup_vs_ipopt", speedup},
                      {"mean_iterations", mean_iterations},
                      {"failures", t.failures},  // of `steps`: every closed loop's
                      {"text_model", s.text_model.has_value()}});
      if (!verbose) continue;
      const TimeBaseline b = paper_baseline(s.problem.model->info().name, r.method);
      char versus[16] = "-";
      if (b.authors_median_ms > 0) std::snprintf(versus, sizeof versus, "%.1fx", b.authors_median_ms / (1e3 * st.median));
      char vs_ipopt[16] = "-";
      if (!speedup.is_null()) std::snprintf(vs_ipopt, sizeof vs_ipopt, "%.1fx", speedup.get<double>());
      std::printf("%-*s %-26s %-7s %12.4f %14.4f %12.4f %12.4f %8.2f %10s %10s %14s\n", name_width, s.name.c_str(),
                  r.method.c_str(), r.solver.c_str(), 1e3 * st.median, 1e3 * feedback.median, 1e3 * st.p95,
                  1e3 * st.max, mean_iterations, vs_ipopt, versus,
                  diff.is_null() ? "-" : fmt_g(diff.get<double>()).c_str());
    }
  }
  std::filesystem::create_directories(out);
  const std::string text = rows.dump(2) + '\n';
  std::ofstream f(out / "bench.json");
  f << text;
  if (!f) throw std::runtime_error((out / "bench.json").string() + ": write failed");
  if (verbose)
    std::printf("bench: %s (%d closed loops per row; 'iter.' = the solver's mean iterations per step; 'vs IPOPT' = "
                "the method's IPOPT median per step / this row's; 'vs authors' = the authors' median per step / ours)\n",
              (out / "bench.json").c_str(), repeats);
  return text;
}

}  // namespace nmpc
