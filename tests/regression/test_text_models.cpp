// Text models end to end: the VdP and CSTR text twins give the built-ins' closed loops with every
// method x solver; the jit's cache (a hit does not recompile, a change does, two processes at
// once); a compiler that fails or is missing; files written only under --out.
#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "nmpc/model/model_jit.hpp"
#include "nmpc/report/metrics.hpp"
#include "nmpc/scenario/scenario.hpp"
#include "support/cli_runner.hpp"
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <random>
#include <thread>

namespace nmpc {
namespace {

namespace fs = std::filesystem;
using test::nmpc;
using test::Outcome;

struct TwinCase {
  std::string builtin_file, text_file;
  Method method;
  SolverKind solver;
};

class TextTwinClosedLoop : public ::testing::TestWithParam<TwinCase> {};

TEST_P(TextTwinClosedLoop, EqualsTheBuiltInModelsClosedLoop) {
  const TwinCase& c = GetParam();
  const Scenario builtin = test::load_example(c.builtin_file);
  const Scenario text = test::load_example(c.text_file);
  ASSERT_TRUE(text.text_model.has_value());
  const ClosedLoopLog a = test::run_closed_loop(builtin, c.method, c.solver, builtin.controller.initial_guess);
  const ClosedLoopLog b = test::run_closed_loop(text, c.method, c.solver, text.controller.initial_guess);
  ASSERT_EQ(a.steps(), b.steps());
  EXPECT_LE(test::scaled_difference(a.X, b.X), 1e-9);
  EXPECT_LE(test::scaled_difference(a.U, b.U), 1e-9);
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.iterations, b.iterations);
}

std::vector<TwinCase> twin_cases() {
  std::vector<TwinCase> cases;
  const std::vector<std::pair<Method, SolverKind>> pairs = {
      {Method::MultipleShooting, SolverKind::Ipopt},        {Method::MultipleShooting, SolverKind::Sqp},
      {Method::Collocation, SolverKind::Ipopt},             {Method::Collocation, SolverKind::Sqp},
      {Method::SuccessiveLinearization, SolverKind::Qp},    {Method::SuccessiveLinearization, SolverKind::Ipopt}};
  for (const auto& [m, s] : pairs) {
    cases.push_back({"vdp.toml", "vdp_text.toml", m, s});
    cases.push_back({"cstr.toml", "cstr_text.toml", m, s});
  }
  return cases;
}

INSTANTIATE_TEST_SUITE_P(EveryMethodAndSolver, TextTwinClosedLoop, ::testing::ValuesIn(twin_cases()),
                         [](const auto& param_info) {
                           const TwinCase& c = param_info.param;
                           return c.builtin_file.substr(0, c.builtin_file.find('.')) + "_" +
                                  std::string(to_string(c.method)) .substr(0, 4) + "_" + to_string(c.solver);
                         });

// The two text-model examples beyond the paper (examples/quadrotor.toml: trigonometric dynamics,
// a height bound active on arrival; examples/quadruple_tank.toml: square roots, level bounds):
// every method x solver reaches the setpoint without a failed step.
class BeyondThePaper : public ::testing::TestWithParam<std::string> {};

TEST_P(BeyondThePaper, EveryMethodAndSolverReachesTheSetpointWithoutAFailure) {
  const Scenario s = test::load_example(GetParam());
  ASSERT_TRUE(s.text_model.has_value());
  const std::vector<std::pair<Method, SolverKind>> pairs = {
      {Method::MultipleShooting, SolverKind::Ipopt},     {Method::MultipleShooting, SolverKind::Sqp},
      {Method::Collocation, SolverKind::Ipopt},          {Method::Collocation, SolverKind::Sqp},
      {Method::SuccessiveLinearization, SolverKind::Qp}, {Method::SuccessiveLinearization, SolverKind::Ipopt}};
  // Each state's scale: its reference's magnitude, at least 1 (positions, angles and rates at 0).
  const Vector scale = s.problem.xs.cwiseAbs().cwiseMax(1.0);
  for (const auto& [method, solver] : pairs) {
    const ClosedLoopLog log = test::run_closed_loop(s, method, solver, s.controller.initial_guess);
    const ClosedLoopMetrics m = compute_metrics(s.problem, log);
    const std::string label = std::string(to_string(method)) + "/" + to_string(solver);
    EXPECT_EQ(m.failures, 0) << label;
    ASSERT_EQ(log.steps(), s.steps) << label << ": " << log.termination;
    const Vector x_final = log.X.row(log.X.rows() - 1).transpose();
    const Vector error = (x_final - s.problem.xs).cwiseQuotient(scale);
    EXPECT_LT(error.cwiseAbs().maxCoeff(), 1e-3) << label << ": final state " << x_final.transpose();
    // Successive linearization predicts with a linear model: the plant may cross a bound by a little.
    EXPECT_LT(m.max_constraint_violation, method == Method::SuccessiveLinearization ? 1e-4 : 1e-7) << label;
  }
}

INSTANTIATE_TEST_SUITE_P(Examples, BeyondThePaper, ::testing::Values("quadrotor.toml", "quadruple_tank.toml"),
                         [](const auto& param_info) {
                           return param_info.param.substr(0, param_info.param.find('.'));
                         });

TextModelSpec small_model(const std::string& rhs) {
  TextModelSpec spec;
  spec.states = {"x"};
  spec.controls = {"u"};
  spec.ode = {{"x", rhs}};
  return spec;
}

fs::path fresh_cache(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("nmpc_jit_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

int count_files(const fs::path& dir, const std::string& extension) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == extension) ++n;
  return n;
}

TEST(TextModelCache, AHitDoesNotRecompileAndAChangeDoes) {
  JitOptions options = JitOptions::from_environment();
  options.cache_dir = fresh_cache("hit");
  // A model no other test compiles, so that no process has it loaded yet.
  const TextModelGraph g1 = build_text_model_graph(small_model("-0.123456789*x + u"));
  JitLoad first, second, changed;
  compile_text_model(g1, options, &first);
  EXPECT_FALSE(first.cache_hit);
  EXPECT_TRUE(fs::is_regular_file(first.library));
  EXPECT_EQ(count_files(options.cache_dir, ".so"), 1);
  const auto written = fs::last_write_time(first.library);
  compile_text_model(g1, options, &second);
  EXPECT_TRUE(second.cache_hit);
  EXPECT_EQ(second.key, first.key);
  EXPECT_EQ(fs::last_write_time(first.library), written);
  EXPECT_LT(second.seconds, 0.5);
  compile_text_model(build_text_model_graph(small_model("-0.123456789*x + 2*u")), options, &changed);
  EXPECT_FALSE(changed.cache_hit);
  EXPECT_NE(changed.key, first.key);
  EXPECT_EQ(count_files(options.cache_dir, ".so"), 2);
  // Other flags are another library.
  JitOptions other = options;
  other.flags.push_back("-DNMPC_TEST_FLAG=1");
  JitLoad flagged;
  compile_text_model(g1, other, &flagged);
  EXPECT_FALSE(flagged.cache_hit);
  EXPECT_NE(flagged.key, first.key);
  fs::remove_all(options.cache_dir);
}

// Where the CPU has AVX2 and FMA the jit adds -mavx2 -mfma -ffp-contract=off: the model's Dual
// and SecondOrder arithmetic vectorized, every operation rounded as in the baseline build. The
// cart-pole's and the quadrotor's text models built both ways give the same bits: values,
// Jacobians and Hessians through RK4, at points from a fixed seed.
TEST(TextModelJit, TheVectorizedBuildGivesTheBaselineBuildsBits) {
  JitOptions vectorized = JitOptions::from_environment();
  const std::vector<std::string> added = {"-mavx2", "-mfma", "-ffp-contract=off"};
  const auto at = std::search(vectorized.flags.begin(), vectorized.flags.end(), added.begin(), added.end());
  if (at == vectorized.flags.end()) GTEST_SKIP() << "no AVX2 + FMA here (or NMPC_DISABLE_AVX2): one build only";
  JitOptions baseline = vectorized;
  baseline.flags.erase(baseline.flags.begin() + (at - vectorized.flags.begin()),
                       baseline.flags.begin() + (at - vectorized.flags.begin()) + 3);
  vectorized.cache_dir = baseline.cache_dir = fresh_cache("vectorized");
  std::mt19937 rng(20261225);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  for (const char* file : {"cartpole.toml", "quadrotor.toml"}) {
    const Scenario s = test::load_example(file);
    ASSERT_TRUE(s.text_model.has_value()) << file;
    const TextModelGraph g = build_text_model_graph(*s.text_model);
    JitLoad a, b;
    const std::unique_ptr<Model> wide = compile_text_model(g, vectorized, &a);
    const std::unique_ptr<Model> narrow = compile_text_model(g, baseline, &b);
    ASSERT_NE(a.key, b.key) << file;
    const int nx = wide->nx(), nu = wide->nu();
    for (int trial = 0; trial < 20; ++trial) {
      Vector x(nx), u(nu), lambda(nx);
      for (int i = 0; i < nx; ++i) x[i] = 2.0 * uniform(rng);
      for (int i = 0; i < nu; ++i) u[i] = 5.0 * uniform(rng);
      for (int i = 0; i < nx; ++i) lambda[i] = uniform(rng);
      Vector y1(nx), y2(nx);
      Matrix J1(nx, nx + nu), J2(nx, nx + nu), H1(nx + nu, nx + nu), H2(nx + nu, nx + nu);
      ASSERT_TRUE(wide->rk4(x, u, 0.05, 2, y1) && narrow->rk4(x, u, 0.05, 2, y2)) << file;
      EXPECT_EQ(y1, y2) << file << ", trial " << trial;
      ASSERT_TRUE(wide->rk4_jacobian(x, u, 0.05, 2, y1, J1) && narrow->rk4_jacobian(x, u, 0.05, 2, y2, J2)) << file;
      EXPECT_EQ(y1, y2) << file << ", trial " << trial;
      EXPECT_EQ(J1, J2) << file << ", trial " << trial;
      ASSERT_TRUE(wide->rk4_hessian(x, u, 0.05, 2, lambda, H1) && narrow->rk4_hessian(x, u, 0.05, 2, lambda, H2))
          << file;
      EXPECT_EQ(H1, H2) << file << ", trial " << trial;
    }
  }
  fs::remove_all(vectorized.cache_dir);
}

// The CLI in a new process finds the library a previous process compiled, and loads it in well
// under a second; a library whose stored source does not match is rebuilt, not loaded.
TEST(TextModelCache, ASecondProcessLoadsFromTheCacheAndAStaleEntryIsRebuilt) {
  const fs::path cache = fresh_cache("process");
  const std::string env = "NMPC_CACHE_DIR=" + cache.string();
  const fs::path out = test::fresh_dir("text_cache_run");
  const std::string run = "run " + test::example("vdp_text.toml") + " --method sl --out " + out.string();
  const Outcome first = nmpc(run, env);
  ASSERT_EQ(first.exit_code, 0) << first.err;
  ASSERT_EQ(count_files(cache, ".so"), 1);
  fs::path so;
  for (const auto& e : fs::directory_iterator(cache))
    if (e.path().extension() == ".so") so = e.path();
  const auto written = fs::last_write_time(so);
  const Outcome second = nmpc(run, env);
  ASSERT_EQ(second.exit_code, 0) << second.err;
  EXPECT_EQ(fs::last_write_time(so), written);
  // Tamper with the stored source: the entry no longer proves what the library is.
  fs::path cpp = so;
  cpp.replace_extension(".cpp");
  {
    std::ofstream f(cpp, std::ios::app);
    f << "// changed\n";
  }
  const Outcome third = nmpc(run, env);
  ASSERT_EQ(third.exit_code, 0) << third.err;
  EXPECT_NE(fs::last_write_time(so), written);
  fs::remove_all(cache);
  fs::remove_all(out);
}

// Two processes compile the same model into an empty cache at once: both succeed, with the same
// closed loop, and the cache holds one library and no temporary files.
TEST(TextModelCache, TwoProcessesCompilingTheSameModelAtOnce) {
  const fs::path cache = fresh_cache("concurrent");
  const std::string env = "NMPC_CACHE_DIR=" + cache.string();
  const fs::path out_a = test::fresh_dir("text_concurrent_a"), out_b = test::fresh_dir("text_concurrent_b");
  Outcome a, b;
  std::thread ta([&] { a = nmpc("run " + test::example("cstr_text.toml") + " --method sl --out " + out_a.string(), env); });
  std::thread tb([&] { b = nmpc("run " + test::example("cstr_text.toml") + " --method sl --out " + out_b.string(), env); });
  ta.join();
  tb.join();
  ASSERT_EQ(a.exit_code, 0) << a.err;
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_EQ(count_files(cache, ".so"), 1);
  for (const auto& e : fs::directory_iterator(cache))
    EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << e.path();
  std::ifstream sa(out_a / "summary.json"), sb(out_b / "summary.json");
  const auto ja = nlohmann::json::parse(sa), jb = nlohmann::json::parse(sb);
  EXPECT_EQ(ja["final_state"], jb["final_state"]);
  EXPECT_EQ(ja["closed_loop_cost"], jb["closed_loop_cost"]);
  fs::remove_all(cache);
  fs::remove_all(out_a);
  fs::remove_all(out_b);
}

// A compiler that fails: exit status 1, one line with the compiler's own first words, nothing
// written. A compiler that is missing: the same, naming it.
TEST(TextModelCache, AFailedCompileIsAnErrorThatSaysWhatHappened) {
  const fs::path cache = fresh_cache("fail");
  fs::create_directories(cache);
  const fs::path fake = cache / "fake-cxx";
  {
    std::ofstream f(fake);
    f << "#!/bin/sh\necho 'model.cpp:3:1: error: the fake compiler refuses' >&2\nexit 1\n";
  }
  fs::permissions(fake, fs::perms::owner_all);
  const fs::path out = test::fresh_dir("text_fail");
  const std::string run = "run " + test::example("vdp_text.toml") + " --out " + out.string();
  const Outcome failed = nmpc(run, "NMPC_CACHE_DIR=" + cache.string() + " NMPC_CXX=" + fake.string());
  EXPECT_EQ(failed.exit_code, 1) << failed.err;
  EXPECT_NE(failed.err.find("error: the fake compiler refuses"), std::string::npos) << failed.err;
  EXPECT_NE(failed.err.find("failed (exit 1)"), std::string::npos) << failed.err;
  EXPECT_EQ(std::count(failed.err.begin(), failed.err.end(), '\n'), 1) << failed.err;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_EQ(count_files(cache, ".so"), 0);
  const Outcome missing = nmpc(run, "NMPC_CACHE_DIR=" + cache.string() + " NMPC_CXX=/nonexistent/c++");
  EXPECT_EQ(missing.exit_code, 1) << missing.err;
  EXPECT_NE(missing.err.find("/nonexistent/c++"), std::string::npos) << missing.err;
  EXPECT_FALSE(fs::exists(out));
  fs::remove_all(cache);
}

// Every file a command writes stays under --out: a scenario name that is not a plain file name
// is refused (exit 2, nothing written); a file name that is not one is mapped to one.
TEST(TextModelPaths, EveryWrittenFileStaysUnderOut) {
  const fs::path work = test::fresh_dir("paths");
  fs::create_directories(work / "in");
  std::ifstream src(test::example("vdp_text.toml"));
  std::string text((std::istreambuf_iterator<char>(src)), {});
  const auto replace_name = [&](const std::string& name) {
    std::string t = text;
    t.replace(t.find("name = \"vdp-text\""), std::string("name = \"vdp-text\"").size(), "name = \"" + name + "\"");
    return t;
  };
  for (const std::string bad : {"../../escape", "/tmp/escape", "..", "a/b", "x\\\\y"}) {
    const fs::path f = work / "in" / "bad.toml";
    std::ofstream(f) << replace_name(bad);
    for (const std::string cmd : {"run", "compare", "bench"}) {
      const fs::path out = work / ("out_" + cmd);
      const Outcome o = nmpc(cmd + " " + f.string() + " --out " + out.string() +
                             (cmd == "run" ? "" : " --steps 2") + (cmd == "bench" ? " --repeat 1" : ""));
      EXPECT_EQ(o.exit_code, 2) << cmd << " " << bad << ": " << o.err;
      EXPECT_NE(o.err.find("cannot name an output folder"), std::string::npos) << o.err;
      EXPECT_FALSE(fs::exists(out)) << cmd << " " << bad;
    }
  }
  EXPECT_FALSE(fs::exists(work / "escape"));
  EXPECT_FALSE(fs::exists("/tmp/escape"));
  // No name in the file: the file's stem, made safe, names the run folders.
  std::string unnamed = text;
  unnamed.erase(unnamed.find("name = \"vdp-text\""), std::string("name = \"vdp-text\"").size());
  const fs::path odd = work / "in" / "my plant;rm -rf.toml";
  std::ofstream(odd) << unnamed;
  const fs::path out = work / "out_compare";
  const Outcome o = nmpc("compare '" + odd.string() + "' --steps 2 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_TRUE(fs::is_directory(out / "my_plant_rm_-rf" / "multiple-shooting-sqp")) << o.out;
  for (const auto& e : fs::recursive_directory_iterator(work)) {
    const std::string p = fs::relative(e.path(), work).string();
    EXPECT_TRUE(p.rfind("in", 0) == 0 || p.rfind("out_compare", 0) == 0) << p;
  }
  fs::remove_all(work);
}

TEST(TextModelPaths, BenchRunsAnyScenarioFilesNamedByTheirNames) {
  const fs::path out = test::fresh_dir("text_bench");
  const Outcome o = nmpc("bench " + test::example("vdp.toml") + " " + test::example("vdp_text.toml") +
                         " --repeat 1 --steps 3 --out " + out.string());
  ASSERT_EQ(o.exit_code, 0) << o.err;
  std::ifstream f(out / "bench.json");
  const auto rows = nlohmann::json::parse(f);
  ASSERT_EQ(rows.size(), 16u);  // 6 method x solver rows and 2 real-time iteration rows per scenario
  int text_rows = 0;
  for (const auto& r : rows) {
    EXPECT_TRUE(r["scenario"] == "vdp" || r["scenario"] == "vdp-text") << r;
    if (r["scenario"] == "vdp-text") {
      ++text_rows;
      EXPECT_TRUE(r["text_model"].get<bool>());
    }
  }
  EXPECT_EQ(text_rows, 8);
  fs::remove_all(out);
}

}  // namespace
}  // namespace nmpc
