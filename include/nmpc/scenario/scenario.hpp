// Scenario: a closed-loop experiment read from a TOML file (format: docs/scenario_format.md):
// the model and its parameters, the control problem, the closed-loop length and initial state,
// and every method's, solver's and plant's options.
//
//     Scenario s = load_scenario("examples/vdp.toml");    // throws ScenarioError
//     auto mpc = make_controller(s.problem, s.controller);
//
// Every key is checked before anything runs: an unknown key (named with the closest valid one),
// a missing required key, a wrong type or dimension, lb > ub, a non-positive Ts or N, a
// non-finite number where one must be finite, or a file that is not TOML. The error message is one
// line: "FILE[:LINE]: KEY: what is wrong".
#pragma once

#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/integrate/cvodes_integrator.hpp"
#include "nmpc/model/model_jit.hpp"
#include "nmpc/model/text_model.hpp"

#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

namespace nmpc {

/// A scenario file that cannot be used; what() is the one-line message (control characters
/// from the file, such as a newline quoted by the TOML parser, are escaped).
class ScenarioError : public SetupError {
 public:
  explicit ScenarioError(const std::string& message);
};

/// Sizes beyond which a scenario is refused rather than attempted.
struct ScenarioLimits {
  int max_horizon = 10000;         ///< N
  int max_steps = 1000000;         ///< closed-loop steps
  std::uintmax_t max_file_bytes = 1 << 20;
  TextModelLimits text_model;      ///< sizes of a model written in the file
  /// Turns a text model's graph into a Model; empty: the jit (compile_text_model with
  /// JitOptions::from_environment()). A SetupError it throws is reported against `model`.
  std::function<std::unique_ptr<Model>(const TextModelGraph&, JitLoad&)> build_text_model;
  /// The same for the path and terminal constraints' stage functions (compile_text_function);
  /// a SetupError it throws is reported against `constraints.path` or `constraints.terminal`.
  std::function<std::unique_ptr<StageFunction>(const TextModelGraph&, JitLoad&)> build_text_function;
  int max_nonlinear_constraints = 100;  ///< per kind (path, terminal)
};

/// True for a name that can be a file-name component: letters, digits, '.', '-' and '_', at most
/// 100 characters, not "." or "..".
bool is_safe_file_name(const std::string& name);

/// A campaign over initial states and plant parameters ([sweep], `nmpc sweep`, sweep.hpp).
struct SweepSpec {
  int samples = 0;         ///< seeded uniform initial states in the box (or a grid)
  std::vector<int> grid;   ///< points per state (nx entries); empty: samples
  std::uint64_t seed = 1;  ///< of the samples, the drawn parameters and each case's noise
  Vector x0_min, x0_max;   ///< the box of initial states
  std::vector<std::pair<Method, SolverKind>> pairs;  ///< empty: every pair
  double tolerance = 1e-2;  ///< converged: no failed step, final scaled |x - xs| below this
  /// Plant parameters drawn uniformly per case: name, lower, upper.
  std::vector<std::tuple<std::string, double, double>> plant_parameters;
  /// Cases in the campaign: samples, or the product of the grid.
  long long cases() const;
};

struct Scenario {
  /// `name`, or the file's stem with every character that is not safe in a file name replaced
  /// by '_': it names output folders (is_safe_file_name holds).
  std::string name;
  std::filesystem::path path;
  OcpProblem problem;          ///< with model (parameters applied), weights, bounds
  Vector x0;                   ///< initial plant state
  int steps = 0;               ///< closed-loop steps
  ControllerOptions controller;  ///< method, solver, initial guess and their options
  bool method_given = false;   ///< the file chose the method (`method` key)
  bool solver_given = false;   ///< the file chose the solver (`solver` key)
  CvodesOptions plant;
  /// The plant's model when it differs from the controller's ([plant.parameters]); null: the same.
  std::shared_ptr<const Model> plant_model;
  std::vector<std::pair<std::string, double>> plant_parameters;  ///< as written in [plant.parameters]
  PlantDisturbance disturbance;  ///< [plant] noise_std, disturbance_std, seed
  /// The model the plant integrates: plant_model, or the controller's.
  const Model& plant_or_model() const { return plant_model ? *plant_model : *problem.model; }
  std::optional<TextModelSpec> text_model;  ///< the model as written, when the file defines it
  std::optional<SweepSpec> sweep;           ///< the [sweep] table, if any
  std::string source_digest;                ///< hash of the file's text and of its reference CSV, if any (a sweep's identity)
  JitLoad model_load;                       ///< how the text model was obtained (compiled or cached)
};

/// Reads and validates a scenario file. Throws ScenarioError.
Scenario load_scenario(const std::filesystem::path& path, const ScenarioLimits& limits = {});
/// Same, from TOML text; `source_name` is used in messages.
Scenario parse_scenario(const std::string& text, const std::string& source_name,
                        const ScenarioLimits& limits = {});

}  // namespace nmpc
