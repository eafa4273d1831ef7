#include "nmpc/sweep/sweep.hpp"

#include "nmpc/core/hash.hpp"
#include "nmpc/report/campaign.hpp"
#include "nmpc/report/metrics.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <csignal>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>

namespace nmpc {
namespace fs = std::filesystem;

namespace {

// A per-case generator: SplitMix64 steps from a state seeded by the sweep's seed and the case id;
// uniform doubles from the top 53 bits (the same numbers on every platform).
class CaseRandom {
 public:
  CaseRandom(std::uint64_t seed, long long id)
      : state_(splitmix64(seed) ^ splitmix64(static_cast<std::uint64_t>(id) + 0x632be59bd9b4e019ull)) {}
  double uniform() {
    state_ = splitmix64(state_);
    return static_cast<double>(state_ >> 11) * 0x1p-53;
  }
  std::uint64_t next() { return state_ = splitmix64(state_); }

 private:
  std::uint64_t state_;
};

std::string g17(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string read_text(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// Writes `text` to `path` under another name first, then renames it into place.
bool write_atomically(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp." + std::to_string(getpid());
  {
    std::ofstream f(tmp, std::ios::binary);
    f << text;
    f.flush();
    if (!f) return false;
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) fs::remove(tmp, ec);
  return !ec;
}

std::string pair_word(const std::pair<Method, SolverKind>& p) {
  return std::string(to_string(p.first)) + ":" + to_string(p.second);
}

std::vector<std::string> split(const std::string& line, char sep) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == sep) {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

}  // namespace

SweepRun::SweepRun(const Scenario& scenario, fs::path out, bool owns_out)
    : scenario_(scenario), out_(std::move(out)) {
  const std::string file = scenario.path.empty() ? scenario.name : scenario.path.string();
  if (!scenario.sweep) throw ScenarioError(file + ": sweep: missing: nmpc sweep needs a [sweep] table");
  const SweepSpec& w = *scenario.sweep;
  pairs_ = w.pairs.empty() ? available_pairs() : w.pairs;
  cases_ = w.cases();
  for (const auto& [method, solver] : pairs_) {
    ControllerOptions options = scenario.controller;
    options.method = method;
    options.solver = solver;
    try {
      (void)make_controller(scenario.problem, options);
    } catch (const SetupError& e) {
      throw ScenarioError(file + ": sweep.pairs: " + pair_word({method, solver}) + ": " + e.what());
    }
  }
  const int nx = scenario.problem.nx();
  scale_.resize(nx);
  for (int i = 0; i < nx; ++i) {
    scale_[i] = std::max(std::abs(scenario.problem.xs[i]), w.x0_max[i] - w.x0_min[i]);
    if (!(scale_[i] > 0.0)) scale_[i] = 1.0;
  }

  if (!owns_out) return;
  // The identity of the sweep in DIR: another scenario (or other pairs) is refused.
  nlohmann::json meta = {{"scenario", scenario.name},
                         {"scenario_digest", scenario.source_digest},
                         {"pairs", nlohmann::json::array()},
                         {"cases", cases_},
                         {"mode", w.grid.empty() ? "samples" : "grid"},
                         {"grid", w.grid},
                         {"state_names", scenario.problem.model->info().state_names}};
  for (const auto& p : pairs_) meta["pairs"].push_back(pair_word(p));
  const fs::path meta_file = out_ / "sweep.json";
  std::error_code ec;
  if (fs::exists(meta_file, ec)) {
    nlohmann::json old;
    try {
      old = nlohmann::json::parse(read_text(meta_file));
    } catch (const std::exception&) {
      throw ScenarioError(out_.string() + ": sweep.json is unreadable: not a sweep of nmpc (use another --out)");
    }
    if (old.value("scenario_digest", "") != scenario.source_digest || old.value("pairs", nlohmann::json()) != meta["pairs"])
      throw ScenarioError(out_.string() + ": holds a sweep of another scenario ('" + old.value("scenario", "?") +
                          "', digest " + old.value("scenario_digest", "?") + "); " + file +
                          " has changed or differs: use another --out, or remove it to start over");
  } else {
    fs::create_directories(out_ / "cases", ec);
    if (ec) throw std::runtime_error(out_.string() + ": cannot create: " + ec.message());
    if (!write_atomically(meta_file, meta.dump(2) + "\n"))
      throw std::runtime_error(meta_file.string() + ": write failed");
  }
  fs::create_directories(out_ / "cases", ec);
}

SweepCase SweepRun::make_case(long long id) const {
  const SweepSpec& w = *scenario_.sweep;
  SweepCase c;
  c.id = id;
  const int nx = scenario_.problem.nx();
  c.x0.resize(nx);
  CaseRandom rng(w.seed, id);
  if (w.grid.empty()) {
    for (int j = 0; j < nx; ++j) c.x0[j] = w.x0_min[j] + rng.uniform() * (w.x0_max[j] - w.x0_min[j]);
  } else {
    long long rest = id;  // the last state varies fastest
    for (int j = nx - 1; j >= 0; --j) {
      const int g = w.grid[static_cast<size_t>(j)];
      const long long k = rest % g;
      rest /= g;
      c.x0[j] = g == 1 ? 0.5 * (w.x0_min[j] + w.x0_max[j])
                       : w.x0_min[j] + (w.x0_max[j] - w.x0_min[j]) * static_cast<double>(k) / (g - 1);
    }
  }
  for (const auto& [name, lo, hi] : w.plant_parameters) c.parameters.push_back(lo + rng.uniform() * (hi - lo));
  return c;
}

std::string SweepRun::header() const {
  const ModelInfo& mi = scenario_.problem.model->info();
  std::string h = "case";
  for (const std::string& n : mi.state_names) h += ",x0_" + n;
  for (const auto& [name, lo, hi] : scenario_.sweep->plant_parameters) h += ",p_" + name;
  h += ",method,solver,converged,closed_loop_cost,failures,max_constraint_violation,median_step_s,max_step_s,"
       "final_error\n";
  return h;
}

std::string SweepRun::run_case(long long id) const {
  const SweepSpec& w = *scenario_.sweep;
  const SweepCase c = make_case(id);
  Scenario s = scenario_;
  s.x0 = c.x0;
  if (!w.plant_parameters.empty()) {
    auto plant = scenario_.plant_or_model().clone();
    for (size_t i = 0; i < w.plant_parameters.size(); ++i)
      plant->set_parameter(std::get<0>(w.plant_parameters[i]), c.parameters[i]);
    s.plant_model = std::shared_ptr<const Model>(std::move(plant));
  }
  // Each case has noise of its own, the same whoever runs it.
  s.disturbance.seed = splitmix64(scenario_.disturbance.seed ^ splitmix64(static_cast<std::uint64_t>(id)));
  std::string prefix = std::to_string(id);
  for (Index i = 0; i < c.x0.size(); ++i) prefix += "," + g17(c.x0[i]);
  for (double v : c.parameters) prefix += "," + g17(v);
  std::string rows;
  for (const auto& [method, solver] : pairs_) {
    const RunRecord r = run_scenario(s, method, solver, false);
    const ClosedLoopLog& log = r.log;
    const Vector x_final = log.X.row(log.X.rows() - 1).transpose();
    // Against the final reference (xs unless the reference moves).
    const Vector x_ref = log.Xref.rows() == log.X.rows() ? Vector(log.Xref.row(log.Xref.rows() - 1).transpose())
                                                         : s.problem.xs;
    const double error = ((x_final - x_ref).cwiseQuotient(scale_)).cwiseAbs().maxCoeff();
    const bool complete = log.termination.empty() && log.steps() == s.steps;
    const bool converged = complete && r.metrics.failures == 0 && std::isfinite(error) && error < w.tolerance;
    char timing[64];
    std::snprintf(timing, sizeof timing, "%.6e,%.6e", r.metrics.solve_time.median, r.metrics.solve_time.max);
    rows += prefix + "," + to_string(method) + "," + to_string(solver) + "," + (converged ? "1" : "0") + "," +
            g17(r.metrics.closed_loop_cost) + "," +
            std::to_string(r.metrics.failures + (complete ? 0 : s.steps - log.steps())) + "," +
            g17(r.metrics.max_constraint_violation) + "," + timing + "," + g17(error) + "\n";
  }
  return rows;
}

fs::path SweepRun::case_file(long long id) const { return out_ / "cases" / (std::to_string(id) + ".csv"); }

bool SweepRun::store(long long id, const std::string& rows) const { return write_atomically(case_file(id), rows); }

bool SweepRun::is_done(long long id) const {
  std::error_code ec;
  return fs::is_regular_file(case_file(id), ec);
}

std::vector<long long> SweepRun::missing() const {
  std::vector<bool> done(static_cast<size_t>(cases_), false);
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out_ / "cases", ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() < 5 || name.substr(name.size() - 4) != ".csv") continue;
    const std::string stem = name.substr(0, name.size() - 4);
    if (stem.empty() || stem.find_first_not_of("0123456789") != std::string::npos) continue;
    const long long id = std::stoll(stem);
    if (id >= 0 && id < cases_) done[static_cast<size_t>(id)] = true;
  }
  std::vector<long long> out;
  for (long long id = 0; id < cases_; ++id)
    if (!done[static_cast<size_t>(id)]) out.push_back(id);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Running the cases on worker processes

long long run_sweep_locally(const SweepRun& run, int jobs, const SweepProgress& progress) {
  const std::vector<long long> todo = run.missing();
  const auto total = static_cast<long long>(todo.size());
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  long long done = 0;
  const auto run_here = [&](long long id) {
    if (!run.store(id, run.run_case(id)))
      throw std::runtime_error("sweep: cannot write the result of case " + std::to_string(id));
    ++done;
    if (progress) progress(done, total, elapsed());
  };
  if (jobs <= 1 || total <= 1) {
    for (long long id : todo) run_here(id);
    return done;
  }

  // Worker processes (IPOPT with MUMPS is not thread-safe; processes share nothing but a counter).
  struct Shared {
    std::atomic<long long> next{0};
    std::atomic<long long> done{0};
  };
  void* mem = mmap(nullptr, sizeof(Shared), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  if (mem == MAP_FAILED) throw std::runtime_error("sweep: cannot map shared memory for the workers");
  auto* shared = new (mem) Shared();
  std::fflush(stdout);
  std::fflush(stderr);
  std::vector<pid_t> workers;
  const pid_t parent = getpid();
  for (int j = 0; j < jobs && j < total; ++j) {
    const pid_t pid = fork();
    if (pid < 0) break;  // fewer workers: the rest is run below
    if (pid == 0) {
      // A worker dies with the sweep: kill -9 of the parent leaves no orphan claiming cases.
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (getppid() != parent) _exit(5);
      int code = 0;
      try {
        for (;;) {
          const long long k = shared->next.fetch_add(1);
          if (k >= total) break;
          const long long id = todo[static_cast<size_t>(k)];
          if (!run.store(id, run.run_case(id))) {
            code = 3;
            break;
          }
          shared->done.fetch_add(1);
        }
      } catch (...) {
        code = 4;
      }
      std::fflush(stdout);
      std::fflush(stderr);
      _exit(code);
    }
    workers.push_back(pid);
  }
  size_t alive = workers.size();
  while (alive > 0) {
    int status = 0;
    const pid_t w = waitpid(-1, &status, WNOHANG);
    if (w > 0) {
      --alive;
      continue;
    }
    if (w < 0 && errno == ECHILD) break;
    if (progress) progress(shared->done.load(), total, elapsed());
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  done = shared->done.load();
  munmap(mem, sizeof(Shared));
  // What a worker lost (it died, or there were fewer workers), this process runs.
  for (long long id : todo)
    if (!run.is_done(id)) run_here(id);
  if (progress) progress(total, total, elapsed());
  return total;
}

SweepProgress sweep_progress_printer(const std::string& label) {
  const bool tty = isatty(fileno(stderr)) != 0;
  auto last_decile = std::make_shared<long long>(-1);
  auto last_print = std::make_shared<double>(-1.0);
  return [=](long long done, long long total, double seconds) {
    const double rate = seconds > 0 ? static_cast<double>(done) / seconds : 0.0;
    const double eta = rate > 0 ? static_cast<double>(total - done) / rate : 0.0;
    char line[160];
    std::snprintf(line, sizeof line, "%s: %lld/%lld cases, %.2f cases/s, ETA %dm%02ds", label.c_str(), done, total,
                  rate, static_cast<int>(eta) / 60, static_cast<int>(eta) % 60);
    if (tty) {
      if (seconds - *last_print < 0.2 && done < total) return;
      *last_print = seconds;
      std::fprintf(stderr, "\r%s%s", line, done == total ? "\n" : "");
    } else {
      const long long decile = total > 0 ? 10 * done / total : 10;
      if (decile == *last_decile) return;
      *last_decile = decile;
      std::fprintf(stderr, "%s\n", line);
    }
  };
}

// ---------------------------------------------------------------------------------------------
// cases.csv, the report and the figures

namespace {

struct Row {
  long long id;
  size_t pair;
  bool converged;
  double cost, violation, median_s, max_s, error;
  long long failures;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

std::string fmt(const char* f, double v) {
  if (!std::isfinite(v)) return "-";
  char buf[48];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace

void SweepRun::finish() const {
  std::string csv = header();
  std::vector<Row> rows;
  const size_t nfixed = 1 + static_cast<size_t>(scenario_.problem.nx()) + scenario_.sweep->plant_parameters.size();
  std::vector<long long> absent;
  for (long long id = 0; id < cases_; ++id) {
    const std::string text = is_done(id) ? read_text(case_file(id)) : std::string();
    std::istringstream in(text);
    std::string line;
    size_t lines = 0;
    bool ok = !text.empty();
    std::vector<Row> mine;
    while (ok && std::getline(in, line)) {
      const auto f = split(line, ',');
      if (f.size() != nfixed + 9 || f[0] != std::to_string(id)) {
        ok = false;
        break;
      }
      const std::string word = f[nfixed] + ":" + f[nfixed + 1];
      size_t pair = pairs_.size();
      for (size_t k = 0; k < pairs_.size(); ++k)
        if (pair_word(pairs_[k]) == word) pair = k;
      if (pair != lines) {
        ok = false;
        break;
      }
      mine.push_back({id, pair, f[nfixed + 2] == "1", std::stod(f[nfixed + 3]), std::stod(f[nfixed + 5]),
                      std::stod(f[nfixed + 6]), std::stod(f[nfixed + 7]), std::stod(f[nfixed + 8]),
                      std::stoll(f[nfixed + 4])});
      ++lines;
    }
    if (!ok || lines != pairs_.size()) {
      absent.push_back(id);
      continue;
    }
    csv += text;
    rows.insert(rows.end(), mine.begin(), mine.end());
  }
  if (!absent.empty())
    throw std::runtime_error("sweep: " + std::to_string(absent.size()) + " of " + std::to_string(cases_) +
                             " cases have no complete result (first: case " + std::to_string(absent.front()) +
                             "); run the sweep again to complete them");
  if (!write_atomically(out_ / "cases.csv", csv)) throw std::runtime_error((out_ / "cases.csv").string() + ": write failed");

  // Per case, the best cost among the pairs that converged on it.
  const size_t np = pairs_.size();
  std::map<long long, double> best;
  for (const Row& r : rows)
    if (r.converged) {
      auto it = best.find(r.id);
      if (it == best.end() || r.cost < it->second) best[r.id] = r.cost;
    }
  const SweepSpec& w = *scenario_.sweep;
  std::ostringstream md;
  md << "# nmpc sweep: " << scenario_.name << "\n\n";
  md << "## Setup\n\n| | |\n|---|---|\n";
  md << "| cases | " << cases_ << " (" << (w.grid.empty() ? "seeded uniform samples, seed " + std::to_string(w.seed)
                                                        : std::string("grid")) << ") |\n";
  if (!w.grid.empty()) {
    md << "| grid |";
    for (size_t i = 0; i < w.grid.size(); ++i) md << (i ? " x " : " ") << w.grid[i];
    md << " points |\n";
  }
  const ModelInfo& mi = scenario_.problem.model->info();
  md << "| initial states |";
  for (int i = 0; i < scenario_.problem.nx(); ++i)
    md << (i ? "," : "") << ' ' << mi.state_names[static_cast<size_t>(i)] << " in [" << fmt("%g", w.x0_min[i]) << ", "
       << fmt("%g", w.x0_max[i]) << "]";
  md << " |\n";
  for (const auto& [name, lo, hi] : w.plant_parameters)
    md << "| plant parameter | " << name << " drawn uniformly in [" << fmt("%g", lo) << ", " << fmt("%g", hi) << "] |\n";
  for (const auto& [name, v] : scenario_.plant_parameters)
    md << "| plant parameter | " << name << " = " << fmt("%g", v) << " (the model: " << fmt("%g", scenario_.problem.model->parameter(name)) << ") |\n";
  if (scenario_.disturbance.any()) md << "| noise | measurement and input noise, seeded per case |\n";
  md << "| converged | no failed step and final max_i |x_i - xs_i| / scale_i < " << fmt("%g", w.tolerance)
     << " (scale_i = max(|xs_i|, the box's width)) |\n";
  md << "| closed loop | " << scenario_.steps << " steps of Ts = " << scenario_.problem.Ts << ' ' << mi.time_unit
     << ", N = " << scenario_.problem.N << " |\n\n";
  md << "## Per method x solver\n\n";
  md << "Cost ratio: the pair's closed-loop cost over the best cost of any pair on the same case, over the cases "
        "where the pair converged. Step times: the distribution over cases of each case's median step, and the "
        "largest step of all.\n\n";
  md << "| method | solver | converged | cost ratio median | cost ratio p95 | median step p50 [ms] | median step p95 "
        "[ms] | max step [ms] | failed steps |\n|---|---|---:|---:|---:|---:|---:|---:|---:|\n";
  for (size_t k = 0; k < np; ++k) {
    std::vector<double> ratios, medians;
    double max_step = 0.0;
    long long converged = 0, failures = 0, n = 0;
    for (const Row& r : rows) {
      if (r.pair != k) continue;
      ++n;
      medians.push_back(r.median_s * 1e3);
      max_step = std::max(max_step, r.max_s * 1e3);
      failures += r.failures;
      if (r.converged) {
        ++converged;
        ratios.push_back(r.cost / best[r.id]);
      }
    }
    md << "| " << to_string(pairs_[k].first) << " | " << to_string(pairs_[k].second) << " | " << converged << " / "
       << n << " (" << fmt("%.1f", n ? 100.0 * static_cast<double>(converged) / static_cast<double>(n) : 0.0) << "%) | " << fmt("%.4f", percentile(ratios, 0.5))
       << " | " << fmt("%.4f", percentile(ratios, 0.95)) << " | " << fmt("%.4f", percentile(medians, 0.5)) << " | "
       << fmt("%.4f", percentile(medians, 0.95)) << " | " << fmt("%.3f", max_step) << " | " << failures << " |\n";
  }
  // Figures, drawn by scripts/plot_sweep.py from cases.csv and sweep.json.
  std::string note;
  const auto stems = draw_figures_with(out_, "plot_sweep.py", note);
  md << "\n## Figures\n\n";
  if (stems.empty()) md << note << "\n";
  for (const std::string& s : stems) md << "![" << s << "](figures/" << s << ".png) ([SVG](figures/" << s << ".svg))\n\n";
  md << "## Machine\n\n" << build_and_machine_description();
  if (!write_atomically(out_ / "report.md", md.str())) throw std::runtime_error((out_ / "report.md").string() + ": write failed");
}

}  // namespace nmpc
