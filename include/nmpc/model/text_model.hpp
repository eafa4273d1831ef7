// Text models: a plant written in a scenario file ([model] with states, controls, parameters,
// definitions and ode; SPEC.md "Text models", docs/text_models.md), turned into a Model that is
// as fast and exact as a built-in one.
//
// The way there: the file's strings are parsed into one expression graph (expression.hpp: the
// security boundary, nothing of the text passes through as code); C++ for a model functor is
// generated from the graph's nodes, with identifiers of its own; the jit (model_jit.hpp) compiles
// that functor into OdeModel<Functor>, so every derivative path is the one the built-in models
// use, and loads it.
//
//     TextModelSpec spec;                        // as read from the file
//     spec.states = {"x1", "x2"}; spec.controls = {"u"};
//     spec.ode = {{"x1", "(1 - x2^2)*x1 - x2 + u"}, {"x2", "x1"}};
//     TextModelGraph g = build_text_model_graph(spec);   // throws TextModelError
//     std::unique_ptr<Model> m = compile_text_model(g);  // throws JitError (model_jit.hpp)
#pragma once

#include "nmpc/core/types.hpp"
#include "nmpc/model/expression.hpp"
#include "nmpc/model/model.hpp"

#include <string>
#include <utility>
#include <vector>

namespace nmpc {

/// Version of the interface between nmpc and a generated model library (its entry points and
/// the layout of what they exchange); a library of another version is recompiled.
inline constexpr int kTextModelAbi = 2;

/// A model as the scenario file writes it: every string as written.
struct TextModelSpec {
  std::string name = "text-model";
  std::vector<std::string> states;
  std::vector<std::string> controls;
  std::vector<std::string> state_units;    ///< empty, or one per state
  std::vector<std::string> control_units;  ///< empty, or one per control
  std::string time_unit = "s";
  std::vector<std::pair<std::string, double>> parameters;        ///< name, default value
  std::vector<std::pair<std::string, std::string>> definitions;  ///< name, expression
  std::vector<std::pair<std::string, std::string>> ode;          ///< state name, expression
};

/// Sizes beyond which a text model is refused.
struct TextModelLimits {
  int max_states = 40;
  int max_controls = 20;
  int max_states_plus_controls = 40;
  /// Stack bytes of the intermediate values of one second-order evaluation (each a value, a
  /// gradient and a Hessian triangle in nx + nu directions).
  std::size_t max_stack_bytes = std::size_t{2} << 20;
};

/// A text model that cannot be built: `key()` names the scenario key (as "model.ode.T"),
/// `column()` the 1-based column in that key's expression (0 when not about one column).
class TextModelError : public SetupError {
 public:
  TextModelError(std::string key, int column, const std::string& what);
  const std::string& key() const { return key_; }
  int column() const { return column_; }
  /// The message without the key and column.
  const std::string& problem() const { return problem_; }

 private:
  std::string key_;
  int column_;
  std::string problem_;
};

/// The parsed model: one graph, one output node per state (in the order of `states`).
struct TextModelGraph {
  ModelInfo info;  ///< names, units, parameter names and defaults
  ExpressionGraph graph;
  std::vector<int> outputs;
  int nx() const { return static_cast<int>(info.state_names.size()); }
  int nu() const { return static_cast<int>(info.control_names.size()); }
};

/// Validates the names (identifiers, no clash with each other, with a function name or `pi`),
/// orders the definitions by dependency (cycles refused), parses every expression and checks
/// that every state has exactly one equation. Throws TextModelError.
TextModelGraph build_text_model_graph(const TextModelSpec& spec, const TextModelLimits& limits = {});

/// xdot = f(x, u; p) by interpreting the graph (for tests and diagnostics; the compiled model is
/// what runs).
void evaluate_text_model(const TextModelGraph& model, const double* x, const double* u, const double* p,
                         double* xdot);

/// The outputs of a stage function (stage_function.hpp) written as expressions of a model's
/// states, inputs, parameters and definitions: the text form of nonlinear constraints.
struct TextFunctionSpec {
  std::vector<std::pair<std::string, std::string>> outputs;  ///< scenario key (for messages), expression
  bool inputs_allowed = true;  ///< false for a terminal constraint (x_N only)
};

/// The stage function's graph: `model`'s names and definitions (its `ode` is not read), one output
/// node per entry of `function.outputs`. Throws TextModelError naming the output's key.
TextModelGraph build_text_function_graph(const TextModelSpec& model, const TextFunctionSpec& function,
                                         const TextModelLimits& limits = {});
/// Per output node of the graph: whether it depends on a control.
std::vector<bool> outputs_depend_on_controls(const TextModelGraph& graph);

/// What generated code builds: an OdeModel or an AdStageFunction of the graph's outputs.
enum class GeneratedCode { Model, StageFunction };

/// The C++ source of the functor and of the loader's entry points (model_jit.hpp).
/// `key` is embedded so that a loaded library can be checked to be the one asked for.
std::string generate_text_model_code(const TextModelGraph& model, const std::string& key,
                                     GeneratedCode kind = GeneratedCode::Model);

}  // namespace nmpc
