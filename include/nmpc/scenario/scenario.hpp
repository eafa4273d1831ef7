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

#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/integrate/cvodes_integrator.hpp"

#include <filesystem>
#include <string>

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
};

struct Scenario {
  std::string name;            ///< `name`, or the file's stem
  std::filesystem::path path;
  OcpProblem problem;          ///< with model (parameters applied), weights, bounds
  Vector x0;                   ///< initial plant state
  int steps = 0;               ///< closed-loop steps
  ControllerOptions controller;  ///< method, solver, initial guess and their options
  bool method_given = false;   ///< the file chose the method (`method` key)
  bool solver_given = false;   ///< the file chose the solver (`solver` key)
  CvodesOptions plant;
};

/// Reads and validates a scenario file. Throws ScenarioError.
Scenario load_scenario(const std::filesystem::path& path, const ScenarioLimits& limits = {});
/// Same, from TOML text; `source_name` is used in messages.
Scenario parse_scenario(const std::string& text, const std::string& source_name,
                        const ScenarioLimits& limits = {});

}  // namespace nmpc
