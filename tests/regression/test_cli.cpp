// The command-line contract of SPEC.md, exercised on the real `nmpc` program.
#include "support/cli_runner.hpp"
#include "support/reference_csv.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <set>
#include <string>
#include <sys/wait.h>

namespace {

namespace fs = std::filesystem;

using nmpc::test::example;
using nmpc::test::fresh_dir;
using nmpc::test::nmpc;
using nmpc::test::Outcome;

TEST(Cli, VersionAndHelpExitZero) {
  const Outcome v = nmpc("--version");
  EXPECT_EQ(v.exit_code, 0);
  EXPECT_NE(v.out.find("nmpc 0."), std::string::npos) << v.out;
  const Outcome h = nmpc("--help");
  EXPECT_EQ(h.exit_code, 0);
  EXPECT_NE(h.out.find("run"), std::string::npos);
  EXPECT_NE(h.out.find("paper"), std::string::npos);
}

TEST(Cli, RunWritesTrajectoryAndSummaryAsSpecified) {
  const fs::path out = fresh_dir("run");
  const Outcome o = nmpc("run " + example("vdp.toml") + " --method collocation --solver ipopt --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  const auto t = nmpc::test::read_csv((out / "trajectory.csv").string());
  const std::vector<std::string> header{"step", "t", "x1", "x2", "u1", "solve_time_s", "iterations", "status"};
  EXPECT_EQ(t.header, header);
  ASSERT_EQ(t.rows, 40u);
  EXPECT_EQ(t.columns.at("step").back(), "39");
  EXPECT_DOUBLE_EQ(t.numbers("t").back(), 39 * 0.25);
  for (const auto& s : t.columns.at("status")) EXPECT_EQ(s, "ok");
  for (double s : t.numbers("solve_time_s")) EXPECT_GT(s, 0.0);

  std::ifstream js(out / "summary.json");
  const nlohmann::json j = nlohmann::json::parse(js);
  EXPECT_EQ(j.at("scenario"), "vdp");
  EXPECT_EQ(j.at("method"), "collocation");
  EXPECT_EQ(j.at("solver"), "ipopt");
  EXPECT_EQ(j.at("steps"), 40);
  EXPECT_EQ(j.at("state_names"), nlohmann::json({"x1", "x2"}));
  EXPECT_EQ(j.at("control_names"), nlohmann::json({"u"}));
  EXPECT_EQ(j.at("final_state").size(), 2u);
  EXPECT_EQ(j.at("failures"), 0);
  EXPECT_EQ(j.at("retried_steps"), 0);
  EXPECT_EQ(j.at("max_constraint_violation"), 0.0);
  for (const char* k : {"mean", "median", "p95", "max"}) EXPECT_GT(j.at("solve_time_s").at(k).get<double>(), 0.0);
  EXPECT_GE(j.at("iterations").at("max").get<int>(), 1);
  // closed_loop_cost = sum over k < 40 of x'x + u'u at the applied (x_k, u_k).
  double cost = 0.0;
  const auto x1 = t.numbers("x1"), x2 = t.numbers("x2"), u = t.numbers("u1");
  for (size_t k = 0; k < 40; ++k) cost += x1[k] * x1[k] + x2[k] * x2[k] + u[k] * u[k];
  EXPECT_NEAR(j.at("closed_loop_cost").get<double>(), cost, 1e-12 * cost);
  fs::remove_all(out);
}

TEST(Cli, AliasesSelectTheMethod) {
  const fs::path out = fresh_dir("alias");
  const Outcome o = nmpc("run " + example("vdp.toml") + " --method ms --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream js(out / "summary.json");
  EXPECT_EQ(nlohmann::json::parse(js).at("method"), "multiple-shooting");
  fs::remove_all(out);
}

struct BadCommand {
  std::string args;
  std::string expected_stderr;  // substring
};

TEST(Cli, BadInputExitsTwoWithOneLineAndWritesNothing) {
  const fs::path bad = fs::temp_directory_path() / ("nmpc_bad_" + std::to_string(::getpid()) + ".toml");
  std::ofstream(bad) << "model = \"van-der-pol\"\nTs = -1\n";
  const fs::path out = fresh_dir("bad");
  const std::vector<BadCommand> cases = {
      {"", "A subcommand is required"},
      {"run", "scenario is required"},
      {"frobnicate", ""},
      {"run " + example("vdp.toml") + " --bogus 1", "--bogus"},
      {"run /nonexistent.toml --out " + out.string(), "/nonexistent.toml: not a readable file"},
      {"run " + bad.string() + " --out " + out.string(), bad.string() + ":2: Ts: must be positive"},
      {"run " + example("vdp.toml") + " --method single-shooting --out " + out.string(), "unknown method 'single-shooting'"},
      {"run " + example("vdp.toml") + " --solver cplex --out " + out.string(), "unknown solver 'cplex'"},
      {"run " + example("vdp.toml") + " --method ms --solver qp --out " + out.string(), "solver qp is not available"},
  };
  for (const auto& c : cases) {
    const Outcome o = nmpc(c.args);
    EXPECT_EQ(o.exit_code, 2) << c.args << "\n" << o.err;
    EXPECT_NE(o.err.find(c.expected_stderr), std::string::npos) << c.args << "\nstderr: " << o.err;
    EXPECT_FALSE(o.err.empty()) << c.args;
    EXPECT_FALSE(fs::exists(out)) << c.args << " wrote " << out;
  }
  fs::remove(bad);
}

}  // namespace

namespace {

bool matplotlib_available() { return std::system("/usr/bin/python3 -c 'import matplotlib' >/dev/null 2>&1") == 0; }

TEST(Cli, PaperOnShortenedScenariosWritesReportTablesFiguresAndRuns) {
  const fs::path out = fresh_dir("paper");
  const Outcome o = nmpc("paper --steps 4 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  // Live progress names every run.
  EXPECT_NE(o.err.find("[vdp] multiple-shooting/ipopt"), std::string::npos) << o.err;
  EXPECT_NE(o.err.find("[cstr] successive-linearization/qp"), std::string::npos) << o.err;
  std::ifstream f(out / "report.md");
  const std::string report((std::istreambuf_iterator<char>(f)), {});
  for (const char* scenario : {"vdp", "cstr"}) {
    EXPECT_NE(report.find(std::string("## ") + scenario), std::string::npos);
    for (const char* run : {"multiple-shooting-ipopt", "multiple-shooting-sqp", "collocation-ipopt", "collocation-sqp",
                            "successive-linearization-qp",
                            "successive-linearization-ipopt"}) {
      EXPECT_TRUE(fs::exists(out / scenario / run / "trajectory.csv")) << scenario << "/" << run;
      const auto t = nmpc::test::read_csv((out / scenario / run / "trajectory.csv").string());
      EXPECT_EQ(t.rows, 4u);
      std::ifstream js(out / scenario / run / "summary.json");
      EXPECT_EQ(nlohmann::json::parse(js).at("steps"), 4);
    }
  }
  // The tables: one row per method x solver with the paper's and the authors' times beside ours.
  EXPECT_NE(report.find("| multiple-shooting | ipopt |"), std::string::npos);
  EXPECT_NE(report.find("| successive-linearization | qp |"), std::string::npos);
  EXPECT_NE(report.find("| 2.05 | 3.15 / 2.58 |"), std::string::npos) << "VdP multiple-shooting baselines";
  EXPECT_NE(report.find("| 18.96 | 6.83 / 6.73 |"), std::string::npos) << "CSTR successive-linearization baselines";
  EXPECT_NE(report.find("Largest difference between the runs' inputs"), std::string::npos);
  EXPECT_NE(report.find("| multiple-shooting / ipopt | collocation / ipopt |"), std::string::npos);
  EXPECT_NE(report.find("x0 = [0.04389, 243.373, 0.3295]"), std::string::npos) << "CSTR setup";
  EXPECT_NE(report.find("| our SQP | gauss-newton Hessian, filter-line-search |"), std::string::npos) << "CSTR SQP setup";
  EXPECT_NE(report.find("- build type: "), std::string::npos);
  EXPECT_NE(report.find("- compiler: "), std::string::npos);
  if (matplotlib_available()) {
    for (const char* fig : {"vdp_x1_x1", "vdp_x2_x2", "vdp_u1_u", "vdp_time_per_step", "cstr_x1_c", "cstr_x2_T",
                            "cstr_x3_h", "cstr_u1_Tc", "cstr_u2_F", "cstr_time_per_step"}) {
      EXPECT_GT(fs::file_size(out / "figures" / (std::string(fig) + ".png")), 1000u) << fig;
      EXPECT_GT(fs::file_size(out / "figures" / (std::string(fig) + ".svg")), 1000u) << fig;
      EXPECT_NE(report.find(std::string("(figures/") + fig + ".png)"), std::string::npos) << fig;
    }
  } else {
    EXPECT_NE(report.find("matplotlib is not installed"), std::string::npos);
  }
  fs::remove_all(out);
}

// The report's setup names every nonlinear row with its bounds and expression (the scenario's
// text), so a reader sees what the closed loops were held to.
TEST(Cli, CompareReportListsThePathAndTerminalConstraints) {
  const fs::path out = fresh_dir("compare_rows");
  const fs::path scenario = out.parent_path() / "compare_rows.toml";
  {
    std::ifstream in(example("vdp_keep_out.toml"));
    std::string text((std::istreambuf_iterator<char>(in)), {});
    text += "\n[constraints.terminal.near_origin]\nexpr = \"x1^2 + x2^2\"\nmax = 0.5\nsoft = true\n";
    std::ofstream(scenario) << text;
  }
  const Outcome o = nmpc("compare " + scenario.string() + " --steps 2 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream f(out / "report.md");
  const std::string report((std::istreambuf_iterator<char>(f)), {});
  EXPECT_NE(report.find("| path constraint | keep_out: 0.01 <= `(x1 + 0.5)^2 + (x2 - 0.5)^2` |"), std::string::npos)
      << report.substr(0, 3000);
  EXPECT_NE(report.find("| terminal constraint | near_origin: `x1^2 + x2^2` <= 0.5 (soft: L1 1000, quadratic 100) |"),
            std::string::npos)
      << report.substr(0, 3000);
  fs::remove_all(out);
  fs::remove(scenario);
}

// A tank drained through a sqrt outflow with one RK4 step per sample: multiple shooting's RK4
// stages leave sqrt's domain (evaluation_failed at step 0), its fallback input empties the plant,
// whose integration fails; the report says both, where its table alone showed a run of one step.
TEST(Cli, CompareReportSaysWhyARunEndedAndHintsAtTheRk4Domain) {
  const fs::path out = fresh_dir("compare_domain");
  const fs::path scenario = out.parent_path() / "compare_domain.toml";
  std::ofstream(scenario) << "name = \"tank\"\nTs = 1.0\nN = 10\nsteps = 8\nx0 = [0.3]\n"
                             "[model]\nstates = [\"h\"]\ncontrols = [\"q\"]\n[model.ode]\nh = \"q - sqrt(h)\"\n"
                             "[cost]\nQ = [10.0]\nR = [1.0]\nxs = [0.0]\n"
                             "[constraints]\nu_min = [0.0]\nu_max = [1.0]\nx_min = [0.05]\n";
  const Outcome o = nmpc("compare " + scenario.string() + " --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream f(out / "report.md");
  const std::string report((std::istreambuf_iterator<char>(f)), {});
  EXPECT_NE(report.find("**multiple-shooting / sqp ended after 1 of 8 steps**: plant integration failed"),
            std::string::npos)
      << report.substr(0, 4000);
  EXPECT_NE(report.find("Multiple shooting / sqp: 1 step where the model was not finite"), std::string::npos);
  EXPECT_NE(report.find("`[multiple_shooting] rk4_steps`, here 1"), std::string::npos);
  EXPECT_EQ(report.find("collocation / sqp ended after"), std::string::npos);  // collocation runs every step
  fs::remove_all(out);
  fs::remove(scenario);
}

TEST(Cli, CompareRunsEveryMethodOnAUserScenario) {
  const fs::path out = fresh_dir("compare");
  const Outcome o = nmpc("compare " + example("vdp.toml") + " --steps 3 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_TRUE(fs::exists(out / "report.md"));
  EXPECT_TRUE(fs::exists(out / "vdp" / "successive-linearization-qp" / "summary.json"));
  fs::remove_all(out);
}

}  // namespace

namespace {

TEST(Cli, BenchWritesEveryMethodAndSolverWithTheSpecifiedFields) {
  const fs::path out = fresh_dir("bench");
  const Outcome o = nmpc("bench --repeat 2 --steps 3 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream js(out / "bench.json");
  const nlohmann::json rows = nlohmann::json::parse(js);
  ASSERT_TRUE(rows.is_array());
  std::set<std::string> seen;
  for (const auto& r : rows) {
    for (const char* k : {"scenario", "method", "solver", "median_step_s", "p95_step_s", "max_step_s", "steps",
                          "u_diff_vs_ipopt", "speedup_vs_ipopt", "mean_iterations"})
      ASSERT_TRUE(r.contains(k)) << k;
    EXPECT_EQ(r.at("steps"), 6);  // 2 closed loops of 3 steps, every step a sample
    EXPECT_GT(r.at("median_step_s").get<double>(), 0.0);
    EXPECT_LE(r.at("median_step_s").get<double>(), r.at("p95_step_s").get<double>());
    EXPECT_LE(r.at("p95_step_s").get<double>(), r.at("max_step_s").get<double>());
    EXPECT_GT(r.at("median_feedback_s").get<double>(), 0.0);
    EXPECT_LE(r.at("median_feedback_s").get<double>(), r.at("median_step_s").get<double>());
    if (r.at("solver") == "ipopt") {
      EXPECT_EQ(r.at("u_diff_vs_ipopt").get<double>(), 0.0);
    } else if (r.at("solver") == "sqp-rti") {
      // Real-time iteration tracks the solution instead of converging (SqpRealTimeIteration tests).
      EXPECT_LT(r.at("u_diff_vs_ipopt").get<double>(), 1e-2) << r.dump();
    } else {
      // Our solvers solve the same problems as IPOPT: the inputs agree to its tolerance.
      EXPECT_LT(r.at("u_diff_vs_ipopt").get<double>(), 1e-5) << r.dump();
      EXPECT_EQ(r.at("median_feedback_s").get<double>(), r.at("median_step_s").get<double>());  // one phase
    }
    // Every solver takes at least one iteration per step, but our QP's condensed active set,
    // which counts its changes of the active set: none where the unconstrained minimum is
    // feasible (the VdP's successive linearization, measured 0.00), some on the CSTR (0.16).
    const double iterations = r.at("mean_iterations").get<double>();
    if (r.at("solver") != "qp") {
      EXPECT_GE(iterations, 1.0) << r.dump();
    } else if (r.at("scenario") == "cstr") {
      EXPECT_GT(iterations, 0.0) << r.dump();
    } else {
      EXPECT_TRUE(std::isfinite(iterations) && iterations >= 0.0) << r.dump();
    }
    seen.insert(r.at("scenario").get<std::string>() + "/" + r.at("method").get<std::string>() + "/" +
                r.at("solver").get<std::string>());
  }
  // speedup_vs_ipopt: the IPOPT row's median step of the same scenario and method over this row's,
  // from the numbers in the file (sqp-rti against its method's IPOPT row, successive
  // linearization's qp against its ipopt row); every row here has an IPOPT twin.
  std::map<std::string, double> ipopt_median;
  for (const auto& r : rows)
    if (r.at("solver") == "ipopt")
      ipopt_median[r.at("scenario").get<std::string>() + "/" + r.at("method").get<std::string>()] =
          r.at("median_step_s").get<double>();
  for (const auto& r : rows) {
    const auto twin = ipopt_median.find(r.at("scenario").get<std::string>() + "/" + r.at("method").get<std::string>());
    ASSERT_NE(twin, ipopt_median.end()) << r.dump();
    ASSERT_TRUE(r.at("speedup_vs_ipopt").is_number()) << r.dump();
    const double speedup = r.at("speedup_vs_ipopt").get<double>();
    EXPECT_GT(speedup, 0.0) << r.dump();
    EXPECT_DOUBLE_EQ(speedup, twin->second / r.at("median_step_s").get<double>()) << r.dump();
    if (r.at("solver") == "ipopt") {
      EXPECT_EQ(speedup, 1.0) << r.dump();
    }
  }
  for (const char* key : {"vdp/multiple-shooting/ipopt", "vdp/collocation/ipopt", "vdp/successive-linearization/qp",
                          "cstr/successive-linearization/ipopt", "vdp/multiple-shooting/sqp-rti",
                          "cstr/collocation/sqp-rti"})
    EXPECT_TRUE(seen.count(key)) << key;
  fs::remove_all(out);
}

// `failures` counts the failed steps of every repeated closed loop, as `steps` counts all steps:
// IPOPT capped at one iteration fails each of the 2 x 3 steps (until session 7 only the last
// closed loop's 3 were counted).
TEST(Cli, BenchCountsTheFailuresOfEveryRepeat) {
  // examples/vdp.toml with its IPOPT cap (max_iterations = 100, the file's only one) at 1.
  std::ifstream in(example("vdp.toml"));
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string cap = "max_iterations = 100";
  const std::size_t at = text.find(cap);
  ASSERT_NE(at, std::string::npos);
  ASSERT_EQ(text.find(cap, at + 1), std::string::npos);
  text.replace(at, cap.size(), "max_iterations = 1");
  const fs::path scenario = fs::temp_directory_path() / ("nmpc_capped_" + std::to_string(::getpid()) + ".toml");
  std::ofstream(scenario) << text;
  const fs::path out = fresh_dir("bench_failures");
  const Outcome o = nmpc("bench " + scenario.string() + " --repeat 2 --steps 3 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream js(out / "bench.json");
  const nlohmann::json rows = nlohmann::json::parse(js);
  int ipopt_rows = 0;
  for (const auto& r : rows) {
    ASSERT_TRUE(r.contains("failures")) << r.dump();
    EXPECT_EQ(r.at("steps"), 6) << r.dump();
    if (r.at("solver") == "ipopt") {
      ++ipopt_rows;
      EXPECT_EQ(r.at("failures"), 6) << r.dump();
    } else {
      EXPECT_EQ(r.at("failures"), 0) << r.dump();
    }
  }
  EXPECT_EQ(ipopt_rows, 3);
  fs::remove_all(out);
  fs::remove(scenario);
}

}  // namespace

namespace {

// tests/data/malformed: every file refused with its expected message, exit status 2, nothing written.
TEST(Cli, MalformedScenarioCorpus) {
  const fs::path dir = fs::path(NMPC_TEST_DATA_DIR) / "malformed";
  const fs::path out = fresh_dir("malformed");
  int cases = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".toml") continue;
    std::ifstream e(fs::path(entry.path()).replace_extension(".expect"));
    std::string expected;
    ASSERT_TRUE(std::getline(e, expected)) << entry.path();
    const Outcome o = nmpc("run '" + entry.path().string() + "' --out " + out.string());
    const std::string name = entry.path().filename().string();
    EXPECT_EQ(o.exit_code, 2) << name << ": " << o.err;
    EXPECT_NE(o.err.find(expected), std::string::npos) << name << "\nexpected: " << expected << "\nstderr: " << o.err;
    EXPECT_NE(o.err.find(entry.path().string()), std::string::npos) << name << " does not name the file: " << o.err;
    EXPECT_EQ(std::count(o.err.begin(), o.err.end(), '\n'), 1) << name << ": " << o.err;
    EXPECT_FALSE(fs::exists(out)) << name;
    ++cases;
  }
  EXPECT_GE(cases, 40);
}

}  // namespace
