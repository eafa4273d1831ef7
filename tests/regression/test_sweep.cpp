// `nmpc sweep`: rows equal single runs of the same cases; the same rows for any --jobs and any
// number of MPI ranks; a sweep killed mid-way and resumed equals an uninterrupted one and reruns
// no finished case; another scenario into the same --out is refused; a mismatched plant and
// seeded noise change the closed loop reproducibly.
#include "nmpc/scenario/scenario.hpp"
#include "nmpc/sweep/sweep.hpp"
#include "support/cli_runner.hpp"
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <csignal>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

namespace nmpc {
namespace {

namespace fs = std::filesystem;
using test::nmpc;
using test::Outcome;

std::string read(const fs::path& p) {
  std::ifstream f(p);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// cases.csv without the two timing columns (median_step_s, max_step_s: the 3rd and 2nd from last).
std::string without_timings(const std::string& csv) {
  std::istringstream in(csv);
  std::string out, line;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) f.push_back(cell);
    const size_t n = f.size();
    for (size_t i = 0; i < n; ++i) {
      if (i == n - 3 || i == n - 2) continue;
      out += f[i] + (i + 1 < n ? "," : "\n");
    }
  }
  return out;
}

// A VdP sweep: 24 seeded initial states, two pairs, a short closed loop.
fs::path write_sweep_scenario(const fs::path& dir, const std::string& extra = "") {
  fs::create_directories(dir);
  std::string text = read(test::example("vdp.toml"));
  text.replace(text.find("steps = 40"), 10, "steps = 12");
  text += "\n[sweep]\nsamples = 24\nseed = 7\nx0_min = [-2.0, -2.0]\nx0_max = [2.0, 2.0]\n"
          "pairs = [\"ms:sqp\", \"sl:qp\"]\ntolerance = 0.5\n" + extra;
  const fs::path f = dir / "vdp_sweep.toml";
  std::ofstream(f) << text;
  return f;
}

TEST(Sweep, RowsEqualSingleRunsOfTheSameCases) {
  const fs::path work = test::fresh_dir("sweep_single");
  const fs::path scenario = write_sweep_scenario(work);
  const Outcome o = nmpc("sweep " + scenario.string() + " --jobs 1 --out " + (work / "out").string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream f(work / "out" / "cases.csv");
  std::string header, line;
  std::getline(f, header);
  EXPECT_EQ(header, "case,x0_x1,x0_x2,method,solver,converged,closed_loop_cost,failures,max_constraint_violation,"
                    "median_step_s,max_step_s,final_error");
  int checked = 0, rows = 0;
  while (std::getline(f, line)) {
    ++rows;
    std::vector<std::string> c;
    std::stringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) c.push_back(cell);
    ASSERT_EQ(c.size(), 12u);
    if (std::stoi(c[0]) % 8 != 0) continue;  // cases 0, 8, 16
    // The same case as a plain scenario: its x0, this method and solver.
    std::string text = read(scenario);
    text = text.substr(0, text.find("[sweep]"));
    text.replace(text.find("x0 = [0.0, 1.0]"), 15, "x0 = [" + c[1] + ", " + c[2] + "]");
    const fs::path single = work / ("case" + c[0] + ".toml");
    std::ofstream(single) << text;
    const fs::path out = work / ("run" + c[0] + c[3]);
    const Outcome r = nmpc("run " + single.string() + " --method " + c[3] + " --solver " + c[4] + " --out " + out.string());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto summary = nlohmann::json::parse(read(out / "summary.json"));
    EXPECT_EQ(std::stod(c[6]), summary["closed_loop_cost"].get<double>()) << line;
    EXPECT_EQ(std::stoi(c[7]), summary["failures"].get<int>()) << line;
    EXPECT_EQ(std::stod(c[8]), summary["max_constraint_violation"].get<double>()) << line;
    ++checked;
  }
  EXPECT_EQ(rows, 48);
  EXPECT_EQ(checked, 6);
  const std::string report = read(work / "out" / "report.md");
  EXPECT_NE(report.find("| multiple-shooting | sqp |"), std::string::npos);
  EXPECT_NE(report.find("| successive-linearization | qp |"), std::string::npos);
  EXPECT_TRUE(fs::exists(work / "out" / "figures" / "sweep_cost_ratio.png"));
  EXPECT_TRUE(fs::exists(work / "out" / "figures" / "sweep_step_time.svg"));
  fs::remove_all(work);
}

TEST(Sweep, TheSameRowsForAnyNumberOfJobsAndAfterAResume) {
  const fs::path work = test::fresh_dir("sweep_jobs");
  const fs::path scenario = write_sweep_scenario(work);
  const Outcome one = nmpc("sweep " + scenario.string() + " --jobs 1 --out " + (work / "j1").string());
  const Outcome two = nmpc("sweep " + scenario.string() + " --jobs 2 --out " + (work / "j2").string());
  ASSERT_EQ(one.exit_code, 0) << one.err;
  ASSERT_EQ(two.exit_code, 0) << two.err;
  const std::string reference = without_timings(read(work / "j1" / "cases.csv"));
  EXPECT_EQ(without_timings(read(work / "j2" / "cases.csv")), reference);

  // Killed at any moment (here: kill -9 once a few cases are done), then started again.
  const fs::path out = work / "killed";
  const std::string cmd = std::string(NMPC_CLI) + " sweep " + scenario.string() + " --jobs 2 --out " + out.string();
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", ("exec " + cmd + " > /dev/null 2>&1").c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  const auto cases_done = [&] {
    int n = 0;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(out / "cases", ec))
      if (e.path().extension() == ".csv") ++n;
    return n;
  };
  while (cases_done() < 5 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  // The orphaned workers of the killed parent finish their case and stop; wait for them.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const int before = cases_done();
  ASSERT_GE(before, 5);
  ASSERT_LT(before, 24) << "the sweep finished before it was killed: nothing to resume";
  std::map<std::string, fs::file_time_type> stamps;
  for (const auto& e : fs::directory_iterator(out / "cases"))
    if (e.path().extension() == ".csv") stamps[e.path().filename().string()] = fs::last_write_time(e.path());
  const Outcome resumed = nmpc("sweep " + scenario.string() + " --jobs 2 --out " + out.string());
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_EQ(without_timings(read(out / "cases.csv")), reference);
  for (const auto& [name, stamp] : stamps)
    EXPECT_EQ(fs::last_write_time(out / "cases" / name), stamp) << name << " was run again";
  EXPECT_NE(resumed.out.find(std::to_string(24 - static_cast<int>(stamps.size())) + " cases run now"),
            std::string::npos)
      << resumed.out;
  fs::remove_all(work);
}

TEST(Sweep, TheSameRowsOnAnyNumberOfMpiRanks) {
  if (std::system("command -v mpirun > /dev/null 2>&1") != 0) GTEST_SKIP() << "mpirun is not installed";
  const fs::path work = test::fresh_dir("sweep_mpi");
  const fs::path scenario = write_sweep_scenario(work);
  const std::string mpirun = "mpirun --oversubscribe" + std::string(geteuid() == 0 ? " --allow-run-as-root" : "") +
                             " --mca btl self,vader,tcp --mca btl_tcp_if_include lo --mca oob_tcp_if_include lo";
  const auto run_ranks = [&](int n, const fs::path& out) {
    const std::string cmd = mpirun + " -n " + std::to_string(n) + " " + NMPC_CLI + " sweep " + scenario.string() +
                            " --out " + out.string() + " > " + (work / "mpi.log").string() + " 2>&1";
    return std::system(cmd.c_str());
  };
  ASSERT_EQ(run_ranks(1, work / "n1"), 0) << read(work / "mpi.log");
  ASSERT_EQ(run_ranks(3, work / "n3"), 0) << read(work / "mpi.log");
  const Outcome local = nmpc("sweep " + scenario.string() + " --jobs 1 --out " + (work / "local").string());
  ASSERT_EQ(local.exit_code, 0) << local.err;
  const std::string reference = without_timings(read(work / "local" / "cases.csv"));
  EXPECT_EQ(without_timings(read(work / "n1" / "cases.csv")), reference);
  EXPECT_EQ(without_timings(read(work / "n3" / "cases.csv")), reference);
  fs::remove_all(work);
}

TEST(Sweep, AnotherScenarioIntoTheSameOutIsRefused) {
  const fs::path work = test::fresh_dir("sweep_changed");
  const fs::path scenario = write_sweep_scenario(work);
  ASSERT_EQ(nmpc("sweep " + scenario.string() + " --jobs 1 --out " + (work / "out").string()).exit_code, 0);
  const std::string before = read(work / "out" / "cases.csv");
  std::string text = read(scenario);
  text.replace(text.find("tolerance = 0.5"), 15, "tolerance = 0.4");
  std::ofstream(scenario) << text;
  const Outcome o = nmpc("sweep " + scenario.string() + " --out " + (work / "out").string());
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("holds a sweep of another scenario"), std::string::npos) << o.err;
  EXPECT_EQ(std::count(o.err.begin(), o.err.end(), '\n'), 1) << o.err;
  EXPECT_EQ(read(work / "out" / "cases.csv"), before);
  // A scenario without [sweep] is refused too.
  const Outcome none = nmpc("sweep " + test::example("vdp.toml") + " --out " + (work / "none").string());
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_NE(none.err.find("needs a [sweep] table"), std::string::npos) << none.err;
  EXPECT_FALSE(fs::exists(work / "none"));
  fs::remove_all(work);
}

TEST(Sweep, ACaseDependsOnItsIdAloneAndDrawsPlantParameters) {
  const fs::path work = test::fresh_dir("sweep_cases");
  const fs::path scenario = write_sweep_scenario(work);
  Scenario s = load_scenario(scenario);
  const SweepRun run(s, work / "out");
  const SweepCase a = run.make_case(5), b = run.make_case(5), c = run.make_case(6);
  EXPECT_EQ(a.x0, b.x0);
  EXPECT_NE(a.x0, c.x0);
  for (Index i = 0; i < 2; ++i) {
    EXPECT_GE(a.x0[i], -2.0);
    EXPECT_LE(a.x0[i], 2.0);
  }
  // A grid: the last state varies fastest, both ends included.
  s.sweep->grid = {3, 5};
  s.sweep->samples = 0;
  const SweepRun grid(s, work / "grid");
  EXPECT_EQ(grid.cases(), 15);
  EXPECT_EQ(grid.make_case(0).x0, (Vector(2) << -2.0, -2.0).finished());
  EXPECT_EQ(grid.make_case(1).x0, (Vector(2) << -2.0, -1.0).finished());
  EXPECT_EQ(grid.make_case(14).x0, (Vector(2) << 2.0, 2.0).finished());
  fs::remove_all(work);
}

// A plant whose parameters differ from the model's changes the closed loop; noise with a fixed
// seed gives the same closed loop twice and another seed another one.
TEST(PlantMismatch, ParametersAndSeededNoiseChangeTheClosedLoopReproducibly) {
  const Scenario nominal = test::load_example("cstr.toml");
  const std::string text = read(test::example("cstr.toml"));
  std::string with_plant = text;
  with_plant.replace(with_plant.find("[plant]"), 7, "[plant]\nparameters = { k0 = 7.6e10 }");
  const Scenario mismatched = parse_scenario(with_plant, "cstr_mismatch.toml");
  ASSERT_TRUE(mismatched.plant_model != nullptr);
  EXPECT_EQ(mismatched.plant_model->parameter("k0"), 7.6e10);
  EXPECT_EQ(mismatched.problem.model->parameter("k0"), 7.2e10);  // the controller keeps its model
  const auto a = test::run_closed_loop(nominal, Method::SuccessiveLinearization, SolverKind::Qp,
                                       nominal.controller.initial_guess);
  const auto b = test::run_closed_loop(mismatched, Method::SuccessiveLinearization, SolverKind::Qp,
                                       mismatched.controller.initial_guess);
  EXPECT_GT(test::scaled_difference(a.X, b.X), 1e-4);
  // Offset-free it is not: the mismatched plant settles away from the setpoint.
  EXPECT_GT(std::abs(b.X(b.X.rows() - 1, 0) - nominal.problem.xs[0]), 1e-4);

  std::string noisy = text;
  noisy.replace(noisy.find("[plant]"), 7, "[plant]\nnoise_std = [1e-3, 0.1, 1e-3]\ndisturbance_std = [0.2, 0.0]\nseed = 42");
  const Scenario n1 = parse_scenario(noisy, "cstr_noise.toml"), n2 = parse_scenario(noisy, "cstr_noise.toml");
  std::string other_seed = noisy;
  other_seed.replace(other_seed.find("seed = 42"), 9, "seed = 43");
  const Scenario n3 = parse_scenario(other_seed, "cstr_noise.toml");
  const auto r1 = test::run_closed_loop(n1, Method::SuccessiveLinearization, SolverKind::Qp, n1.controller.initial_guess);
  const auto r2 = test::run_closed_loop(n2, Method::SuccessiveLinearization, SolverKind::Qp, n2.controller.initial_guess);
  const auto r3 = test::run_closed_loop(n3, Method::SuccessiveLinearization, SolverKind::Qp, n3.controller.initial_guess);
  EXPECT_EQ(r1.X, r2.X);
  EXPECT_EQ(r1.U, r2.U);
  EXPECT_GT(test::scaled_difference(r1.X, r3.X), 1e-5);
  EXPECT_GT(test::scaled_difference(a.X, r1.X), 1e-5);
}

}  // namespace
}  // namespace nmpc
