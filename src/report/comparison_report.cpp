#include "nmpc/report/comparison_report.hpp"

#include <sys/utsname.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#ifndef NMPC_BUILD_TYPE
#define NMPC_BUILD_TYPE "unknown"
#endif

namespace nmpc {
namespace {

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string vec(const Vector& v) {
  std::ostringstream s;
  s << '[';
  for (Index i = 0; i < v.size(); ++i) s << (i ? ", " : "") << (std::isfinite(v[i]) ? fmt("%.6g", v[i]) : (v[i] > 0 ? "inf" : "-inf"));
  s << ']';
  return s.str();
}

std::string mat(const Matrix& M) {
  if (M.isDiagonal()) return "diag" + vec(M.diagonal());
  std::ostringstream s;
  s << '[';
  for (Index r = 0; r < M.rows(); ++r) s << (r ? ", " : "") << vec(M.row(r).transpose());
  s << ']';
  return s.str();
}

std::string names(const std::vector<std::string>& n, const std::vector<std::string>& units) {
  std::string out;
  for (size_t i = 0; i < n.size(); ++i) {
    out += (i ? ", " : "") + n[i];
    if (i < units.size() && !units[i].empty()) out += " [" + units[i] + "]";
  }
  return out;
}

}  // namespace

TimeBaseline paper_baseline(const std::string& model, const std::string& method) {
  static const std::map<std::pair<std::string, std::string>, TimeBaseline> b = {
      {{"van-der-pol", "multiple-shooting"}, {2.05, 3.15, 2.58}},
      {{"van-der-pol", "collocation"}, {2.90, 4.11, 3.36}},
      {{"van-der-pol", "successive-linearization"}, {1.95, 1.41, 1.23}},
      {{"cstr", "multiple-shooting"}, {15.17, 5.11, 4.43}},
      {{"cstr", "collocation"}, {12.36, 7.65, 6.82}},
      {{"cstr", "successive-linearization"}, {18.96, 6.83, 6.73}},
  };
  auto it = b.find({model, method});
  return it == b.end() ? TimeBaseline{} : it->second;
}

double max_scaled_input_difference(const std::vector<RunRecord>& runs) {
  double worst = 0.0;
  for (size_t a = 0; a < runs.size(); ++a) {
    for (size_t b = a + 1; b < runs.size(); ++b) {
      const Matrix& Ua = runs[a].log.U;
      const Matrix& Ub = runs[b].log.U;
      const Index rows = std::min(Ua.rows(), Ub.rows());
      if (rows == 0 || Ua.cols() != Ub.cols()) continue;
      for (Index i = 0; i < Ua.cols(); ++i) {
        const double scale = std::max({Ua.col(i).cwiseAbs().maxCoeff(), Ub.col(i).cwiseAbs().maxCoeff(), 1e-300});
        worst = std::max(worst, (Ua.col(i).head(rows) - Ub.col(i).head(rows)).cwiseAbs().maxCoeff() / scale);
      }
    }
  }
  return worst;
}

std::string build_and_machine_description() {
  std::ostringstream s;
  std::string cpu = "unknown CPU";
  std::ifstream info("/proc/cpuinfo");
  for (std::string line; std::getline(info, line);) {
    if (line.rfind("model name", 0) == 0) {
      cpu = line.substr(line.find(':') + 2);
      break;
    }
  }
  utsname u{};
  uname(&u);
  s << "- machine: " << cpu << ", " << std::thread::hardware_concurrency() << " hardware threads, " << u.sysname
    << ' ' << u.release << ' ' << u.machine << '\n';
#if defined(__clang__)
  s << "- compiler: clang " << __clang_version__ << '\n';
#elif defined(__GNUC__)
  s << "- compiler: GCC " << __VERSION__ << '\n';
#endif
  s << "- build type: " << NMPC_BUILD_TYPE << '\n';
  return s.str();
}

void write_comparison_report(const std::filesystem::path& path, const std::vector<ScenarioRuns>& scenarios,
                             const ReportOptions& options) {
  std::ostringstream md;
  md << "# " << options.title << "\n\n";
  md << "Closed-loop runs of every method x solver. Time per step is the wall time of the controller's whole "
        "step (initial guess, linearization and discretization included), measured in this process.\n\n";
  for (const ScenarioRuns& sr : scenarios) {
    const Scenario& s = *sr.scenario;
    const OcpProblem& p = s.problem;
    const ModelInfo& mi = p.model->info();
    md << "## " << s.name << "\n\n### Setup\n\n";
    md << "| | |\n|---|---|\n";
    md << "| model | `" << mi.name << "`: states " << names(mi.state_names, mi.state_units) << "; inputs "
       << names(mi.control_names, mi.control_units) << " |\n";
    // The expressions passed the parser: no character that could break the table.
    const auto one_line = [](const std::string& e) {
      std::string out;
      for (char c : e) out += (c == '\n' || c == '\r' || c == '\t') ? ' ' : c;
      return out;
    };
    if (s.text_model) {
      md << "| text model | from the scenario file, " << (s.model_load.cache_hit ? "loaded from the cache" : "compiled")
         << " in " << fmt("%.3f", s.model_load.seconds) << " s |\n";
      for (const auto& [name, expr] : s.text_model->definitions)
        md << "| definition | `" << name << " = " << one_line(expr) << "` |\n";
      for (const auto& [state, expr] : s.text_model->ode)
        md << "| equation | `d" << state << "/dt = " << one_line(expr) << "` |\n";
    }
    if (!mi.parameter_names.empty()) {
      md << "| parameters |";
      for (size_t i = 0; i < mi.parameter_names.size(); ++i)
        md << (i ? "," : "") << ' ' << mi.parameter_names[i] << " = " << fmt("%.6g", mi.parameter_values[i]);
      md << " |\n";
    }
    md << "| horizon | N = " << p.N << ", Ts = " << p.Ts << ' ' << mi.time_unit << ", " << s.steps
       << " closed-loop steps |\n";
    md << "| initial state | x0 = " << vec(s.x0) << " |\n";
    md << "| references | xs = " << vec(p.xs) << ", us = " << vec(p.us);
    if (p.reference.kind() == ReferenceSchedule::Kind::Changes)
      md << "; then " << p.reference.times().size() - 1 << " setpoint change(s), at t = " << [&] {
        std::string t;
        for (std::size_t i = 1; i < p.reference.times().size(); ++i)
          t += (i > 1 ? ", " : "") + fmt("%g", p.reference.times()[i]);
        return t;
      }() << " (with preview; the figures draw the reference dashed)";
    else if (p.reference.kind() == ReferenceSchedule::Kind::Table)
      md << "; moving: a table of " << p.reference.times().size() << " rows from t = " << fmt("%g", p.reference.times().front())
         << " to " << fmt("%g", p.reference.times().back()) << ", linear in between (with preview)";
    md << " |\n";
    md << "| weights | Q = " << mat(p.Q) << ", R = " << mat(p.R) << ", QN = " << mat(p.QN) << " |\n";
    md << "| input bounds | " << vec(p.u_min) << " <= u <= " << vec(p.u_max) << " |\n";
    md << "| rate bounds | " << vec(p.du_min) << " <= u_k - u_{k-1} <= " << vec(p.du_max) << " |\n";
    md << "| state bounds | " << vec(p.x_min) << " <= x <= " << vec(p.x_max)
       << (p.soft_state_bounds ? " (soft: L1 " + fmt("%g", p.soft_l1) + ", quadratic " + fmt("%g", p.soft_l2) + ")"
                               : std::string())
       << " |\n";
    // The nonlinear rows: name, bounds, expression where the scenario file gave one.
    const auto rows = [&](const NonlinearConstraints& c, const char* kind) {
      for (int i = 0; i < c.size(); ++i) {
        const auto ui = static_cast<std::size_t>(i);
        md << "| " << kind << " constraint | " << c.name(i) << ": ";
        if (std::isfinite(c.lower[i])) md << fmt("%g", c.lower[i]) << " <= ";
        md << (ui < c.expressions.size() ? "`" + one_line(c.expressions[ui]) + "`" : std::string("h(x, u)"));
        if (std::isfinite(c.upper[i])) md << " <= " << fmt("%g", c.upper[i]);
        md << (c.is_soft(i) ? " (soft: L1 " + fmt("%g", p.soft_l1) + ", quadratic " + fmt("%g", p.soft_l2) + ")" : std::string())
           << " |\n";
      }
    };
    rows(p.path, "path");
    rows(p.terminal, "terminal");
    md << "| initial guess | " << to_string(s.controller.initial_guess)
       << (s.controller.retry_from_rollout && s.controller.initial_guess != InitialGuess::Rollout
               ? "; multiple shooting and collocation retry a failed solve from `rollout` when their guess was no "
                 "previous solution"
               : "")
       << " |\n";
    md << "| an infeasible step | "
       << (s.controller.apply_least_violation
               ? "multiple shooting and collocation apply the plan that violates the constraints least where their "
                 "solver ends at a point of local infeasibility; else the fallback"
               : "the fallback (the previous plan's next input, or the reference input)")
       << " |\n";
    md << "| an unsolved QP (successive linearization, our QP) | "
       << (s.controller.qp_elastic_fallback
               ? "solved again with its state bounds and rows relaxed (elastic); within " +
                     fmt("%g", s.controller.qp_relaxed_feasibility) + " of them it counts as solved" +
                     (s.controller.apply_least_violation ? ", else its least-violation plan is applied" : "")
               : std::string("the fallback"))
       << " |\n";
    const SqpOptions& sq = s.controller.sqp;
    md << "| our SQP | " << to_string(sq.hessian) << " Hessian, " << to_string(sq.globalization)
       << (sq.real_time_iteration ? ", real-time iteration" : "") << " |\n\n";

    md << "### Time per MPC step\n\n";
    // Real-time iteration: the step is a preparation and a feedback; the feedback is what the
    // plant waits for once the state is measured.
    const bool phases = sq.real_time_iteration;
    md << "| method | solver | mean [ms] | median [ms] | " << (phases ? "feedback median [ms] | " : "")
       << "p95 [ms] | max [ms] | iterations mean / max | closed-loop cost | failures |";
    if (options.paper_baselines)
      md << " paper mean [ms] | authors' code here, mean / median [ms] | speed-up vs paper (mean) | "
            "speed-up vs authors here (median) |";
    md << "\n|---|---|---:|---:|---:|---:|---:|---:|---:|" << (phases ? "---:|" : "");
    if (options.paper_baselines) md << "---:|---:|---:|---:|";
    md << '\n';
    for (const RunRecord& r : sr.runs) {
      const ClosedLoopMetrics& m = r.metrics;
      md << "| " << r.method << " | " << r.solver << " | " << fmt("%.4f", 1e3 * m.solve_time.mean) << " | "
         << fmt("%.4f", 1e3 * m.solve_time.median) << " | "
         << (phases ? fmt("%.4f", 1e3 * m.feedback_time.median) + " | " : std::string()) << fmt("%.4f", 1e3 * m.solve_time.p95) << " | "
         << fmt("%.4f", 1e3 * m.solve_time.max) << " | " << fmt("%.1f", m.iterations_mean) << " / "
         << m.iterations_max << " | " << fmt("%.8g", m.closed_loop_cost) << " | " << m.failures << " |";
      if (options.paper_baselines) {
        const TimeBaseline b = paper_baseline(mi.name, r.method);
        if (b.paper_mean_ms > 0.0) {
          md << ' ' << fmt("%.2f", b.paper_mean_ms) << " | " << fmt("%.2f", b.authors_mean_ms) << " / "
             << fmt("%.2f", b.authors_median_ms) << " | " << fmt("%.1fx", b.paper_mean_ms / (1e3 * m.solve_time.mean))
             << " | " << fmt("%.1fx", b.authors_median_ms / (1e3 * m.solve_time.median)) << " |";
        } else {
          md << " - | - | - | - |";
        }
      }
      md << '\n';
    }
    // A multiple-shooting step whose model was not finite at a trial point: its RK4 stages evaluate
    // the model between the plan's states, and near the edge of the model's domain (sqrt or log of
    // a state near 0) they can leave it where collocation's points, on the plan, do not.
    // A run that ended early: its row above covers only the steps it ran.
    for (const RunRecord& r : sr.runs) {
      if (r.log.termination.empty()) continue;
      md << "\n**" << r.method << " / " << r.solver << " ended after " << r.log.steps() << " of " << s.steps
         << " steps**: " << r.log.termination << ". Its row covers the steps it ran.\n";
    }
    for (const RunRecord& r : sr.runs) {
      if (r.method != to_string(Method::MultipleShooting)) continue;
      const auto bad = std::count(r.log.status.begin(), r.log.status.end(), std::string("evaluation_failed"));
      if (bad == 0) continue;
      md << "\nMultiple shooting / " << r.solver << ": " << bad << " step" << (bad == 1 ? "" : "s")
         << " where the model was not finite at a point the solver tried (`evaluation_failed`). Its RK4 stages "
            "evaluate the model between the plan's states and can leave the model's domain near its edge (a sqrt "
            "or log of a state near 0): more RK4 steps per interval (`[multiple_shooting] rk4_steps`, here "
         << s.controller.multiple_shooting.rk4_steps << ") or collocation may avoid it.\n";
    }
    md << "\nLargest difference between the runs' inputs, each input scaled by its largest magnitude over "
          "both runs (the paper: multiple shooting and collocation \"almost equal\", successive linearization "
          "different mainly in the first steps):\n\n| run | run | max scaled input difference |\n|---|---|---:|\n";
    for (size_t a = 0; a < sr.runs.size(); ++a)
      for (size_t b = a + 1; b < sr.runs.size(); ++b)
        md << "| " << sr.runs[a].method << " / " << sr.runs[a].solver << " | " << sr.runs[b].method << " / "
           << sr.runs[b].solver << " | " << fmt("%.2e", max_scaled_input_difference({sr.runs[a], sr.runs[b]}))
           << " |\n";
    md << '\n';
    bool any_figure = false;
    for (const std::string& f : options.figures) {
      if (f.rfind(s.name + "_", 0) != 0) continue;
      if (!any_figure) md << "### Figures\n\n";
      any_figure = true;
      md << "![" << f << "](figures/" << f << ".png)\n\n";
    }
    if (!any_figure && !options.figures_note.empty()) md << "### Figures\n\n" << options.figures_note << "\n\n";
  }
  md << "## Machine\n\n" << build_and_machine_description();
  std::filesystem::create_directories(path.parent_path().empty() ? "." : path.parent_path());
  std::ofstream f(path);
  f << md.str();
  if (!f) throw std::runtime_error(path.string() + ": write failed");
}

}  // namespace nmpc
