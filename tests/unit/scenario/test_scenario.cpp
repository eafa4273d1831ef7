// Scenario files: the shipped ones load as SPEC.md defines them; malformed ones are refused with
// one line naming the file, the key and the problem.
#include "nmpc/scenario/scenario.hpp"

#include <gtest/gtest.h>

#include <string>

namespace nmpc {
namespace {

std::string example(const std::string& name) { return std::string(NMPC_SOURCE_DIR) + "/examples/" + name; }

TEST(Scenario, ShippedVanDerPolMatchesSpec) {
  const Scenario s = load_scenario(example("vdp.toml"));
  EXPECT_EQ(s.name, "vdp");
  EXPECT_EQ(s.problem.model->info().name, "van-der-pol");
  EXPECT_EQ(s.problem.N, 10);
  EXPECT_EQ(s.problem.Ts, 0.25);
  EXPECT_EQ(s.steps, 40);
  EXPECT_EQ(s.x0, (Vector(2) << 0.0, 1.0).finished());
  EXPECT_EQ(s.problem.Q, Matrix::Identity(2, 2));
  EXPECT_EQ(s.problem.QN, Matrix::Identity(2, 2));
  EXPECT_EQ(s.problem.R, Matrix::Identity(1, 1));
  EXPECT_EQ(s.problem.u_min[0], -0.75);
  EXPECT_EQ(s.problem.u_max[0], 1.0);
  EXPECT_TRUE(std::isinf(s.problem.du_max[0]));
  EXPECT_EQ(s.controller.initial_guess, InitialGuess::Zeros);
  EXPECT_EQ(s.plant.rtol, 1e-8);
}

TEST(Scenario, ShippedCstrMatchesSpec) {
  const Scenario s = load_scenario(example("cstr.toml"));
  EXPECT_EQ(s.problem.model->info().name, "cstr");
  EXPECT_EQ(s.problem.N, 15);
  EXPECT_EQ(s.steps, 100);
  EXPECT_EQ(s.problem.Ts, 0.25);
  const Vector xs = (Vector(3) << 0.8778, 324.5, 0.659).finished();
  EXPECT_EQ(s.problem.xs, xs);
  // The paper's printed Q is 0.5 diag(xs)^-2 to about 5e-5 relative; R = 2 diag(us)^-2; QN = 10 Q.
  EXPECT_EQ(s.problem.Q(0, 0), 6.48869e-1);
  EXPECT_EQ(s.problem.Q(1, 1), 4.74840e-6);
  EXPECT_EQ(s.problem.Q(2, 2), 1.15132);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(s.problem.Q(i, i), 0.5 / (xs[i] * xs[i]), 1e-4 * s.problem.Q(i, i));
  EXPECT_NEAR(s.problem.R(0, 0), 2.0 / (300.0 * 300.0), 1e-5 * s.problem.R(0, 0));
  EXPECT_NEAR(s.problem.R(1, 1), 2.0 / (0.1 * 0.1), 1e-9);
  EXPECT_LT((s.problem.QN - 10.0 * s.problem.Q).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(s.problem.du_max, (Vector(2) << 3.0, 0.03).finished());
  EXPECT_EQ(s.problem.model->parameter("k0"), 7.2e10);
  EXPECT_EQ(s.controller.initial_guess, InitialGuess::Reference);
}

const char* kValid = R"(
model = "van-der-pol"
Ts = 0.25
N = 10
steps = 5
x0 = [0.0, 1.0]
[cost]
Q = [1.0, 1.0]
R = [1.0]
)";

TEST(Scenario, MinimalFileUsesDefaults) {
  const Scenario s = parse_scenario(kValid, "mini.toml");
  EXPECT_EQ(s.name, "mini");
  EXPECT_EQ(s.problem.QN, s.problem.Q);
  EXPECT_EQ(s.controller.method, Method::MultipleShooting);
  EXPECT_EQ(s.controller.initial_guess, InitialGuess::Shift);
  EXPECT_TRUE(std::isinf(s.problem.u_max[0]));
}

TEST(Scenario, SqpGlobalizationAndRegularizationKeysAreRead) {
  const Scenario d = parse_scenario(kValid, "mini.toml");
  EXPECT_EQ(d.controller.sqp.globalization, SqpGlobalization::FilterLineSearch);
  const Scenario s = parse_scenario(kValid + std::string("[sqp]\nglobalization = \"merit-line-search\"\n"
                                                         "min_eigenvalue_relative = 1e-6\nwatchdog_trigger = 0\n"
                                                         "max_soc = 2\nreal_time_qp_tolerance = 1e-9\n"),
                                    "sqp.toml");
  EXPECT_EQ(d.controller.sqp.real_time_qp_tolerance, 1e-8);
  EXPECT_EQ(s.controller.sqp.real_time_qp_tolerance, 1e-9);
  EXPECT_THROW(parse_scenario(kValid + std::string("[sqp]\nreal_time_qp_tolerance = 0.0\n"), "bad.toml"), ScenarioError);
  EXPECT_EQ(s.controller.sqp.globalization, SqpGlobalization::MeritLineSearch);
  EXPECT_EQ(s.controller.sqp.min_eigenvalue_relative, 1e-6);
  EXPECT_EQ(s.controller.sqp.watchdog_trigger, 0);
  EXPECT_EQ(s.controller.sqp.max_soc, 2);
  try {
    parse_scenario(kValid + std::string("[sqp]\nmax_soc = -1\n"), "bad.toml");
    ADD_FAILURE() << "a negative max_soc was accepted";
  } catch (const SetupError& e) {
    EXPECT_NE(std::string(e.what()).find("max_soc"), std::string::npos) << e.what();
  }
}

TEST(Scenario, ElasticScalingAndShiftKeysAreRead) {
  const Scenario d = parse_scenario(kValid, "mini.toml");
  EXPECT_TRUE(d.controller.sqp.elastic_mode);
  EXPECT_TRUE(d.controller.sqp.newton_stays);
  EXPECT_TRUE(d.controller.sqp.trial_derivatives);
  EXPECT_EQ(d.controller.scaling.mode, ScalingMode::None);
  EXPECT_TRUE(d.controller.qp_warm_start_shift);
  EXPECT_EQ(d.controller.qp.warm_start_restart_after, RiccatiIpmOptions{}.warm_start_restart_after);
  EXPECT_EQ(d.controller.sqp.qp.warm_start_restart_after, RiccatiIpmOptions{}.warm_start_restart_after);
  const Scenario s = parse_scenario(kValid + std::string("[sqp]\nelastic_mode = false\nelastic_penalty = 5e3\nnewton_stays = false\n"
                                                         "trial_derivatives = false\n"
                                                         "[sqp.qp]\nwarm_start_restart_after = 0\n"
                                                         "[qp]\nwarm_start_shift = false\nwarm_start_restart_after = 7\n"
                                                         "[scaling]\nmode = \"auto\"\n"),
                                    "keys.toml");
  EXPECT_FALSE(s.controller.sqp.elastic_mode);
  EXPECT_FALSE(s.controller.sqp.newton_stays);
  EXPECT_FALSE(s.controller.sqp.trial_derivatives);
  EXPECT_EQ(s.controller.sqp.elastic_penalty, 5e3);
  EXPECT_FALSE(s.controller.qp_warm_start_shift);
  EXPECT_EQ(s.controller.qp.warm_start_restart_after, 7);
  EXPECT_EQ(s.controller.sqp.qp.warm_start_restart_after, 0);
  EXPECT_EQ(s.controller.scaling.mode, ScalingMode::Automatic);
  const Scenario g = parse_scenario(kValid + std::string("[scaling]\nx = [2.0, 3.0]\nu = [0.5]\n"), "given.toml");
  EXPECT_EQ(g.controller.scaling.mode, ScalingMode::Given);
  EXPECT_EQ(g.controller.scaling.x[1], 3.0);
  EXPECT_THROW(parse_scenario(kValid + std::string("[scaling]\nx = [2.0, -3.0]\nu = [0.5]\n"), "bad.toml"), ScenarioError);
  EXPECT_THROW(parse_scenario(kValid + std::string("[scaling]\nmode = \"auto\"\nx = [2.0, 3.0]\n"), "bad.toml"),
               ScenarioError);
  EXPECT_THROW(parse_scenario(kValid + std::string("[scaling]\nmode = \"fast\"\n"), "bad.toml"), ScenarioError);
}

TEST(Scenario, SqpQpSubproblemKeysAreRead) {
  const Scenario d = parse_scenario(kValid, "mini.toml");
  EXPECT_EQ(d.controller.sqp.qp.tol_stationarity, default_sqp_qp_options().tol_stationarity);
  EXPECT_EQ(d.controller.sqp.qp.max_iterations, default_sqp_qp_options().max_iterations);
  EXPECT_TRUE(d.controller.sqp.qp_warm_start);
  const Scenario s = parse_scenario(
      kValid + std::string("[sqp]\nmax_soc = 2\n[sqp.qp]\ntolerance = 1e-11\nmax_iterations = 80\nwarm_start = false\n"),
      "sqp_qp.toml");
  EXPECT_EQ(s.controller.sqp.max_soc, 2);
  EXPECT_EQ(s.controller.sqp.qp.tol_stationarity, 1e-11);
  EXPECT_EQ(s.controller.sqp.qp.tol_equality, 1e-11);
  EXPECT_EQ(s.controller.sqp.qp.tol_inequality, 1e-11);
  EXPECT_EQ(s.controller.sqp.qp.tol_complementarity, 1e-11);
  EXPECT_EQ(s.controller.sqp.qp.max_iterations, 80);
  EXPECT_FALSE(s.controller.sqp.qp_warm_start);
  // The solver `qp`'s own options are not the SQP's subproblems'.
  EXPECT_EQ(s.controller.qp.max_iterations, RiccatiIpmOptions{}.max_iterations);
  const auto message = [](const std::string& text) {
    try {
      parse_scenario(text, "bad.toml");
    } catch (const ScenarioError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message(kValid + std::string("[sqp.qp]\nmax_iteration = 3\n")).find("sqp.qp.max_iteration: unknown key (did you mean 'max_iterations'?)"),
            std::string::npos);
  EXPECT_NE(message(kValid + std::string("[sqp.qp]\nmax_iterations = 0\n")).find("sqp.qp: "), std::string::npos);
  EXPECT_NE(message(kValid + std::string("[sqp.qp]\ntolerance = -1.0\n")).find("sqp.qp: "), std::string::npos);
  EXPECT_NE(message(kValid + std::string("[sqp]\nqp = 3\n")).find("sqp.qp: must be a table"), std::string::npos);
}

TEST(Scenario, FullMatrixWeightsAreAccepted) {
  std::string text = kValid;
  text.replace(text.find("Q = [1.0, 1.0]"), 14, "Q = [[2.0, 0.5], [0.5, 1.0]]");
  const Scenario s = parse_scenario(text, "full.toml");
  EXPECT_EQ(s.problem.Q(0, 1), 0.5);
  EXPECT_EQ(s.problem.Q(0, 0), 2.0);
}

struct BadCase {
  const char* what;
  std::string text;
  std::string expected;  // substring of the message
};

std::string with(const std::string& from, const std::string& to) {
  std::string t = kValid;
  const size_t at = t.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return t.replace(at, from.size(), to);
}

std::vector<BadCase> bad_cases() {
  return {
      {"not_toml", "model = [unclosed", "bad.toml:1: not valid TOML"},
      // Found by the fuzzer: the parser quotes the offending newline; it is escaped.
      {"newline_in_parser_message", "a = n\n", "saw 'n\\n'"},
      {"missing_model", with("model = \"van-der-pol\"\n", ""), "bad.toml: model: missing required key"},
      {"unknown_model", with("van-der-pol", "pendulum"), "model: unknown model 'pendulum'"},
      {"missing_N", with("N = 10\n", ""), "N: missing required key"},
      {"missing_Q", with("Q = [1.0, 1.0]\n", ""), "cost.Q: missing required key"},
      {"unknown_top_key", with("steps = 5", "steps = 5\nhorizn = 3"), "horizn: unknown key"},
      {"misspelt_key", with("steps = 5", "step = 5"), "step: unknown key (did you mean 'steps'?)"},
      {"unknown_cost_key", with("R = [1.0]", "R = [1.0]\nQf = [1.0, 1.0]"), "cost.Qf: unknown key (did you mean 'Q'?)"},
      {"wrong_dimension_x0", with("x0 = [0.0, 1.0]", "x0 = [0.0, 1.0, 2.0]"), "x0: expected 2 entries, got 3"},
      {"wrong_dimension_Q", with("Q = [1.0, 1.0]", "Q = [1.0]"), "cost.Q: expected 2 entries, got 1"},
      {"wrong_matrix_rows", with("Q = [1.0, 1.0]", "Q = [[1.0, 0.0]]"), "cost.Q: expected a 2x2 matrix"},
      {"lb_above_ub", kValid + std::string("[constraints]\nu_min = [2.0]\nu_max = [1.0]\n"),
       "constraints.u_min[1]: lower bound 2.000000 exceeds constraints.u_max[1]"},
      {"negative_Ts", with("Ts = 0.25", "Ts = -0.25"), "Ts: must be positive"},
      {"zero_Ts", with("Ts = 0.25", "Ts = 0.0"), "Ts: must be positive"},
      {"zero_N", with("N = 10", "N = 0"), "N: must be a positive integer"},
      {"negative_N", with("N = 10", "N = -3"), "N: must be a positive integer"},
      {"fractional_N", with("N = 10", "N = 2.5"), "N: must be an integer"},
      {"huge_N", with("N = 10", "N = 1000000000"), "N: exceeds the limit"},
      {"huge_steps", with("steps = 5", "steps = 1000000000"), "steps: exceeds the limit"},
      {"nan_x0", with("x0 = [0.0, 1.0]", "x0 = [nan, 1.0]"), "x0[1]: is NaN"},
      {"inf_x0", with("x0 = [0.0, 1.0]", "x0 = [inf, 1.0]"), "x0[1]: must be finite"},
      {"inf_Ts", with("Ts = 0.25", "Ts = inf"), "Ts: must be finite"},
      {"string_for_number", with("Ts = 0.25", "Ts = \"fast\""), "Ts: must be a number"},
      {"non_symmetric_Q", with("Q = [1.0, 1.0]", "Q = [[1.0, 0.5], [0.0, 1.0]]"), "cost.Q: must be symmetric"},
      {"indefinite_R", with("R = [1.0]", "R = [-1.0]"), "cost.R: must be positive definite"},
      {"bad_method", with("steps = 5", "steps = 5\nmethod = \"single-shooting\""), "method: unknown method"},
      {"bad_guess", with("steps = 5", "steps = 5\ninitial_guess = \"random\""), "initial_guess: initial guess must be"},
      {"bad_retry", with("steps = 5", "steps = 5\nretry_from_rollout = \"yes\""), "retry_from_rollout: must be true or false"},
      {"bad_least_violation", with("steps = 5", "steps = 5\napply_least_violation = 1"),
       "apply_least_violation: must be true or false"},
      {"bad_active_set", kValid + std::string("[qp]\nactive_set = 1\n"), "qp.active_set: must be true or false"},
      {"bad_sqp_active_set", kValid + std::string("[sqp.qp]\nactive_set = \"no\"\n"), "sqp.qp.active_set: must be true or false"},
      {"wrapping_max_iterations", kValid + std::string("[qp]\nmax_iterations = 4294967297\n"),
       "qp.max_iterations: must be an integer in -2147483648 .. 2147483647"},
      {"bad_shift_trials", kValid + std::string("[sqp]\nhessian_shift_trials = 61\n"),
       "sqp.hessian_shift_trials: must be an integer in 0 .. 60"},
      {"bad_shift_initial", kValid + std::string("[sqp]\nhessian_shift_initial = 0.0\n"),
       "hessian_shift_initial must be > 0"},
      {"bad_warm_rounds", kValid + std::string("[qp]\nactive_set_warm_rounds = -1\n"),
       "qp.active_set_warm_rounds: must be an integer in 0 .. 1000"},
      {"huge_sqp_warm_rounds", kValid + std::string("[sqp.qp]\nactive_set_warm_rounds = 99999999999\n"),
       "sqp.qp.active_set_warm_rounds: must be an integer in 0 .. 1000"},
      {"bad_restart_after", kValid + std::string("[qp]\nwarm_start_restart_after = -3\n"),
       "qp.warm_start_restart_after: must be an integer in 0 .. 1000"},
      {"fractional_sqp_restart_after", kValid + std::string("[sqp.qp]\nwarm_start_restart_after = 2.5\n"),
       "sqp.qp.warm_start_restart_after"},
      {"bad_degree", kValid + std::string("[collocation]\ndegree = 12\n"), "collocation.degree: must be in 1..9"},
      {"bad_points", kValid + std::string("[collocation]\npoints = \"chebyshev\"\n"), "collocation.points"},
      {"bad_parameter", with("steps = 5", "steps = 5\n[parameters]\nmu = 1.0"), "parameters.mu: model 'van-der-pol' has no parameter"},
      {"bad_tolerance", kValid + std::string("[ipopt]\ntolerance = -1.0\n"), "ipopt.tolerance: must be a positive number"},
      {"bad_rtol", kValid + std::string("[plant]\nrtol = 0.0\n"), "plant.rtol: must be a positive number"},
      {"bad_update", kValid + std::string("[successive_linearization]\nupdate = \"sometimes\"\n"),
       "successive_linearization.update: must be \"full\" or \"shift\""},
      {"table_as_value", with("steps = 5", "steps = 5\nplant = 3"), "plant: must be a table"},
      {"redefined_table", with("steps = 5", "steps = 5\ncost = 3"), "not valid TOML"},
  };
}

TEST(Scenario, RolloutGuessAndItsRetryAreRead) {
  const Scenario d = parse_scenario(kValid, "mini.toml");
  EXPECT_TRUE(d.controller.retry_from_rollout);
  const Scenario r = parse_scenario(with("steps = 5", "steps = 5\ninitial_guess = \"rollout\"\nretry_from_rollout = false"),
                                    "rollout.toml");
  EXPECT_EQ(r.controller.initial_guess, InitialGuess::Rollout);
  EXPECT_FALSE(r.controller.retry_from_rollout);
  // A time budget turns the retry off (it can double a failing step's time) unless it is asked for.
  const Scenario b = parse_scenario(with("steps = 5", "steps = 5\ntime_budget = 0.01"), "budget.toml");
  EXPECT_FALSE(b.controller.retry_from_rollout);
  const Scenario a = parse_scenario(with("steps = 5", "steps = 5\ntime_budget = 0.01\nretry_from_rollout = true"),
                                    "asked.toml");
  EXPECT_TRUE(a.controller.retry_from_rollout);
  // The least-violation input of an infeasible step: on unless turned off.
  EXPECT_TRUE(d.controller.apply_least_violation);
  const Scenario off = parse_scenario(with("steps = 5", "steps = 5\napply_least_violation = false"), "off.toml");
  EXPECT_FALSE(off.controller.apply_least_violation);
}

class BadScenario : public ::testing::TestWithParam<BadCase> {};

TEST_P(BadScenario, IsRefusedWithOneLineNamingFileKeyAndProblem) {
  const BadCase& c = GetParam();
  try {
    parse_scenario(c.text, "bad.toml");
    FAIL() << "accepted: " << c.what;
  } catch (const ScenarioError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(c.expected), std::string::npos) << "message: " << msg;
    EXPECT_EQ(msg.rfind("bad.toml", 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

INSTANTIATE_TEST_SUITE_P(Corpus, BadScenario, ::testing::ValuesIn(bad_cases()),
                         [](const auto& param_info) { return std::string(param_info.param.what); });

TEST(Scenario, MissingAndOversizedFilesAreRefused) {
  EXPECT_THROW(load_scenario("/nonexistent/scenario.toml"), ScenarioError);
  ScenarioLimits tiny;
  tiny.max_file_bytes = 10;
  try {
    load_scenario(example("vdp.toml"), tiny);
    FAIL();
  } catch (const ScenarioError& e) {
    EXPECT_NE(std::string(e.what()).find("exceeds the limit"), std::string::npos);
  }
}

TEST(Scenario, ErrorsCarryTheLineNumber) {
  try {
    parse_scenario(with("steps = 5", "steps = -5"), "bad.toml");
    FAIL();
  } catch (const ScenarioError& e) {
    EXPECT_EQ(std::string(e.what()), "bad.toml:5: steps: must be a positive integer");
  }
}

}  // namespace
}  // namespace nmpc
