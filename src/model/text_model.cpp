#include "nmpc/model/text_model.hpp"

#include "nmpc/core/names.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

namespace nmpc {

TextModelError::TextModelError(std::string key, int column, const std::string& what)
    : SetupError(key + ": " + (column > 0 ? "column " + std::to_string(column) + ": " : std::string()) + what),
      key_(std::move(key)),
      column_(column),
      problem_(what) {}

namespace {

std::string quoted_list(const std::vector<std::string>& names) {
  std::string s;
  for (const std::string& n : names) s += (s.empty() ? "" : ", ") + n;
  return s.empty() ? "none" : s;
}

// One name of the model: where it is declared and what it stands for.
struct Declared {
  std::string key;  // e.g. "model.states[2]"
  enum Kind { State, Control, Parameter, Definition } kind;
  int index;
};

void check_name(const std::string& name, const std::string& key, const char* what) {
  if (!is_identifier(name))
    throw TextModelError(key, 0, std::string(what) + " name '" + name +
                                     "' is not an identifier (letters, digits and '_', not starting with a digit)");
  if (is_reserved_name(name))
    throw TextModelError(key, 0, std::string(what) + " name '" + name + "' is reserved (a function of the "
                                     "expression language, or the constant pi)");
}

}  // namespace

namespace {

// The model's names and definitions parsed into one graph; then either the model's equations
// (function == nullptr) or the outputs of a stage function of its states and inputs.
TextModelGraph build_graph(const TextModelSpec& spec, const TextModelLimits& limits, const TextFunctionSpec* function) {
  TextModelGraph m;
  const int nx = static_cast<int>(spec.states.size());
  const int nu = static_cast<int>(spec.controls.size());
  if (nx == 0) throw TextModelError("model.states", 0, "the model needs at least one state");
  if (nu == 0) throw TextModelError("model.controls", 0, "the model needs at least one control");
  if (nx > limits.max_states)
    throw TextModelError("model.states", 0, std::to_string(nx) + " states exceed the limit of " +
                                                std::to_string(limits.max_states));
  if (nu > limits.max_controls)
    throw TextModelError("model.controls", 0, std::to_string(nu) + " controls exceed the limit of " +
                                                  std::to_string(limits.max_controls));
  if (nx + nu > limits.max_states_plus_controls)
    throw TextModelError("model.controls", 0, std::to_string(nx + nu) + " states and controls exceed the limit of " +
                                                  std::to_string(limits.max_states_plus_controls));
  if (!spec.state_units.empty() && static_cast<int>(spec.state_units.size()) != nx)
    throw TextModelError("model.state_units", 0, "expected " + std::to_string(nx) + " entries (one per state), got " +
                                                     std::to_string(spec.state_units.size()));
  if (!spec.control_units.empty() && static_cast<int>(spec.control_units.size()) != nu)
    throw TextModelError("model.control_units", 0, "expected " + std::to_string(nu) +
                                                       " entries (one per control), got " +
                                                       std::to_string(spec.control_units.size()));

  // Every name is declared once, and is an identifier that is not the language's.
  std::map<std::string, Declared> names;
  std::vector<std::string> all_names{"pi"};
  const auto declare = [&](const std::string& name, const std::string& key, const char* what, Declared::Kind kind,
                           int index) {
    check_name(name, key, what);
    if (auto it = names.find(name); it != names.end())
      throw TextModelError(key, 0, "'" + name + "' is declared twice (also " + it->second.key + ")");
    names.emplace(name, Declared{key, kind, index});
    all_names.push_back(name);
  };
  for (int i = 0; i < nx; ++i)
    declare(spec.states[static_cast<size_t>(i)], "model.states[" + std::to_string(i + 1) + "]", "state",
            Declared::State, i);
  for (int i = 0; i < nu; ++i)
    declare(spec.controls[static_cast<size_t>(i)], "model.controls[" + std::to_string(i + 1) + "]", "control",
            Declared::Control, i);
  for (size_t i = 0; i < spec.parameters.size(); ++i) {
    const auto& [name, value] = spec.parameters[i];
    declare(name, "model.parameters." + name, "parameter", Declared::Parameter, static_cast<int>(i));
    if (!std::isfinite(value)) throw TextModelError("model.parameters." + name, 0, "must be finite");
  }
  for (size_t i = 0; i < spec.definitions.size(); ++i) {
    const std::string& name = spec.definitions[i].first;
    declare(name, "model.definitions." + name, "definition", Declared::Definition, static_cast<int>(i));
  }

  const auto suggest = [&](std::string_view word) { return closest_name(word, all_names); };
  const auto as_text_error = [](const std::string& key, const ExpressionError& e) {
    return TextModelError(key, e.column(), e.what());
  };

  // Definitions in dependency order (Kahn's algorithm: no recursion, cycles left over).
  const size_t nd = spec.definitions.size();
  std::vector<std::vector<size_t>> dependents(nd);
  std::vector<int> unresolved(nd, 0);
  std::vector<std::vector<size_t>> depends_on(nd);
  for (size_t i = 0; i < nd; ++i) {
    const auto& [name, text] = spec.definitions[i];
    const std::string key = "model.definitions." + name;
    std::vector<std::string> refs;
    try {
      refs = referenced_names(text);
    } catch (const ExpressionError& e) {
      throw as_text_error(key, e);
    }
    for (const std::string& r : refs) {
      auto it = names.find(r);
      if (it == names.end() || it->second.kind != Declared::Definition) continue;  // unknown: parse says so
      const auto j = static_cast<size_t>(it->second.index);
      if (j == i) throw TextModelError(key, 0, "the definition of '" + name + "' refers to itself");
      dependents[j].push_back(i);
      depends_on[i].push_back(j);
      ++unresolved[i];
    }
  }
  std::vector<size_t> order, ready;
  for (size_t i = 0; i < nd; ++i)
    if (unresolved[i] == 0) ready.push_back(i);
  while (!ready.empty()) {
    const size_t i = ready.back();
    ready.pop_back();
    order.push_back(i);
    for (size_t d : dependents[i])
      if (--unresolved[d] == 0) ready.push_back(d);
  }
  if (order.size() != nd) {
    // Walk unresolved dependencies from one definition left over until a name repeats: a cycle.
    size_t start = 0;
    while (unresolved[start] == 0) ++start;
    std::vector<size_t> path{start};
    std::vector<bool> on_path(nd, false);
    on_path[start] = true;
    for (;;) {
      size_t next = nd;
      for (size_t j : depends_on[path.back()])
        if (unresolved[j] > 0) next = j;
      if (next == nd || on_path[next]) {
        std::string cycle;
        const auto from = next == nd ? path.begin() : std::find(path.begin(), path.end(), next);
        for (auto it = from; it != path.end(); ++it) cycle += spec.definitions[*it].first + " -> ";
        cycle += spec.definitions[next == nd ? start : next].first;
        throw TextModelError("model.definitions." + spec.definitions[*from].first, 0,
                             "definitions refer to each other in a cycle (" + cycle + ")");
      }
      on_path[next] = true;
      path.push_back(next);
    }
  }

  ExpressionGraph& g = m.graph;
  std::vector<int> definition_root(nd, -1);
  const auto resolve = [&](std::string_view word) -> int {
    auto it = names.find(std::string(word));
    if (it == names.end()) return -1;
    const Declared& d = it->second;
    if (d.kind == Declared::Control && function != nullptr && !function->inputs_allowed)
      throw ExpressionError(0, "'" + std::string(word) + "' is an input, and a terminal constraint depends on the state only");
    switch (d.kind) {
      case Declared::State: return g.leaf(NodeOp::State, d.index);
      case Declared::Control: return g.leaf(NodeOp::Control, d.index);
      case Declared::Parameter: return g.leaf(NodeOp::Parameter, d.index);
      case Declared::Definition: return definition_root[static_cast<size_t>(d.index)];
    }
    return -1;
  };
  for (size_t i : order) {
    const auto& [name, text] = spec.definitions[i];
    try {
      definition_root[i] = parse_expression(text, resolve, g, suggest);
    } catch (const ExpressionError& e) {
      throw as_text_error("model.definitions." + name, e);
    }
  }

  if (function != nullptr) {
    for (const auto& [key, text] : function->outputs) {
      try {
        m.outputs.push_back(parse_expression(text, resolve, g, suggest));
      } catch (const ExpressionError& e) {
        throw as_text_error(key, e);
      }
    }
  }
  // Exactly one equation per state.
  if (function == nullptr) m.outputs.assign(static_cast<size_t>(nx), -1);
  for (const auto& [state, text] : function != nullptr ? decltype(spec.ode){} : spec.ode) {
    const std::string key = "model.ode." + state;
    auto it = names.find(state);
    if (it == names.end() || it->second.kind != Declared::State) {
      const std::string s = closest_name(state, spec.states);
      throw TextModelError(key, 0, "'" + state + "' is not a state (states: " + quoted_list(spec.states) + ")" +
                                       (s.empty() ? "" : "; did you mean '" + s + "'?"));
    }
    const auto i = static_cast<size_t>(it->second.index);
    if (m.outputs[i] >= 0) throw TextModelError(key, 0, "a second equation for state '" + state + "'");
    try {
      m.outputs[i] = parse_expression(text, resolve, g, suggest);
    } catch (const ExpressionError& e) {
      throw as_text_error(key, e);
    }
  }
  for (int i = 0; i < nx && function == nullptr; ++i)
    if (m.outputs[static_cast<size_t>(i)] < 0)
      throw TextModelError("model.ode", 0, "no equation for state '" + spec.states[static_cast<size_t>(i)] +
                                               "' (write model.ode." + spec.states[static_cast<size_t>(i)] + ")");

  // The generated functor holds its intermediate values on the stack in every AD type.
  const std::size_t nz = static_cast<std::size_t>(nx + nu);
  const std::size_t second_order_bytes = (1 + nz + nz * (nz + 1) / 2) * sizeof(double);
  if (static_cast<std::size_t>(g.size()) * second_order_bytes > limits.max_stack_bytes)
    throw TextModelError("model", 0, "the model has " + std::to_string(g.size()) +
                                         " distinct subexpressions, too many for its second derivatives in " +
                                         std::to_string(nz) + " directions (limit " +
                                         std::to_string(limits.max_stack_bytes / second_order_bytes) + ")");

  ModelInfo& info = m.info;
  info.name = spec.name;
  info.state_names = spec.states;
  info.control_names = spec.controls;
  info.state_units = spec.state_units.empty() ? std::vector<std::string>(spec.states.size()) : spec.state_units;
  info.control_units =
      spec.control_units.empty() ? std::vector<std::string>(spec.controls.size()) : spec.control_units;
  info.time_unit = spec.time_unit;
  for (const auto& [name, value] : spec.parameters) {
    info.parameter_names.push_back(name);
    info.parameter_values.push_back(value);
  }
  return m;
}

}  // namespace

TextModelGraph build_text_model_graph(const TextModelSpec& spec, const TextModelLimits& limits) {
  return build_graph(spec, limits, nullptr);
}

TextModelGraph build_text_function_graph(const TextModelSpec& model, const TextFunctionSpec& function,
                                         const TextModelLimits& limits) {
  if (function.outputs.empty()) throw TextModelError("constraints", 0, "a stage function needs at least one output");
  return build_graph(model, limits, &function);
}

std::vector<bool> outputs_depend_on_controls(const TextModelGraph& model) {
  // A node depends on the controls when one of its arguments does; the nodes are in topological
  // order (arguments first).
  const ExpressionGraph& g = model.graph;
  std::vector<bool> depends(static_cast<size_t>(g.size()), false);
  for (int i = 0; i < g.size(); ++i) {
    const ExpressionNode& node = g.node(i);
    depends[static_cast<size_t>(i)] = node.op == NodeOp::Control ||
                                      (node.a >= 0 && depends[static_cast<size_t>(node.a)]) ||
                                      (node.b >= 0 && depends[static_cast<size_t>(node.b)]);
  }
  std::vector<bool> out;
  for (int o : model.outputs) out.push_back(depends[static_cast<size_t>(o)]);
  return out;
}

void evaluate_text_model(const TextModelGraph& model, const double* x, const double* u, const double* p,
                         double* xdot) {
  std::vector<double> values;
  evaluate_graph(model.graph, x, u, p, values);
  for (size_t i = 0; i < model.outputs.size(); ++i) xdot[i] = values[static_cast<size_t>(model.outputs[i])];
}

// ---------------------------------------------------------------------------------------------
// Code generation. Only the graph's nodes reach the source: the numbers as round-trip literals,
// the operations from a fixed table, and identifiers of the generator's own (x, u, p, xdot, T,
// vN); no name or text of the file.

namespace {

std::string literal(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return v < 0 ? "(" + s + ")" : s;
}

const char* function_name(NodeOp op) {
  switch (op) {
    case NodeOp::Sin: return "sin";
    case NodeOp::Cos: return "cos";
    case NodeOp::Tan: return "tan";
    case NodeOp::Asin: return "asin";
    case NodeOp::Acos: return "acos";
    case NodeOp::Atan: return "atan";
    case NodeOp::Sinh: return "sinh";
    case NodeOp::Cosh: return "cosh";
    case NodeOp::Tanh: return "tanh";
    case NodeOp::Exp: return "exp";
    case NodeOp::Log: return "log";
    case NodeOp::Log10: return "log10";
    case NodeOp::Sqrt: return "sqrt";
    case NodeOp::Abs: return "abs";
    case NodeOp::Pow: return "pow";
    case NodeOp::Atan2: return "atan2";
    case NodeOp::Min: return "min";
    case NodeOp::Max: return "max";
    default: return nullptr;
  }
}

// Deepest nesting of a subexpression written inline before it is given a variable of its own.
constexpr int kMaxInlineDepth = 6;
// Models with more nodes are written in chunks of kChunkNodes (see generate_text_model_code).
constexpr int kChunkThreshold = 250;
constexpr int kChunkNodes = 100;

}  // namespace

std::string generate_text_model_code(const TextModelGraph& model, const std::string& key, GeneratedCode kind) {
  const bool function = kind == GeneratedCode::StageFunction;
  const ExpressionGraph& g = model.graph;
  const auto n = static_cast<size_t>(g.size());
  std::vector<int> uses(n, 0);
  for (const ExpressionNode& node : g.nodes()) {
    if (node.a >= 0) ++uses[static_cast<size_t>(node.a)];
    if (node.b >= 0) ++uses[static_cast<size_t>(node.b)];
  }
  for (int o : model.outputs) ++uses[static_cast<size_t>(o)];

  // A large model is written in chunks: every intermediate value in one array v of T, each chunk
  // a function of its own computing the next kChunkNodes nodes. The compiler's time then grows
  // with the model's size, not faster; a small model stays one function of named values.
  const bool chunked = g.size() > kChunkThreshold;
  std::vector<std::string> ref(n);  // how a parent writes node i
  std::vector<int> depth(n, 0);
  std::vector<bool> simple(n, false);  // ref is an identifier or an element: no parentheses needed
  std::ostringstream body, chunks;
  int chunk_count = 0, in_chunk = 0;
  const auto open_chunk = [&] {
    chunks << "  template <class T>\n  __attribute__((noinline)) static void chunk" << chunk_count
           << "(const T* x, const T* u, const double* p, T* v) {\n"
           << "    namespace f = nmpc::textfn;\n    (void)x, (void)u, (void)p, (void)v;\n";
    body << "    chunk" << chunk_count << "(x, u, p, v);\n";
  };
  for (size_t i = 0; i < n; ++i) {
    const ExpressionNode& node = g.node(static_cast<int>(i));
    switch (node.op) {
      case NodeOp::Constant: ref[i] = literal(node.value), simple[i] = node.value >= 0; continue;
      case NodeOp::State: ref[i] = "x[" + std::to_string(node.index) + "]", simple[i] = true; continue;
      case NodeOp::Control: ref[i] = "u[" + std::to_string(node.index) + "]", simple[i] = true; continue;
      case NodeOp::Parameter: ref[i] = "p[" + std::to_string(node.index) + "]", simple[i] = true; continue;
      default: break;
    }
    const auto a = static_cast<size_t>(node.a);
    const auto b = node.b >= 0 ? static_cast<size_t>(node.b) : a;
    const auto arg = [&](size_t k) { return simple[k] ? ref[k] : "(" + ref[k] + ")"; };
    // Two arguments of different kinds (one varying, one not) meet as T in the binary functions.
    const auto as_t = [&](size_t k) {
      return (node.varying || chunked) && !g.node(static_cast<int>(k)).varying ? "static_cast<T>(" + ref[k] + ")"
                                                                                : ref[k];
    };
    std::string e;
    switch (node.op) {
      case NodeOp::Neg: e = "-" + arg(a); break;
      case NodeOp::Add: e = ref[a] + " + " + arg(b); break;
      case NodeOp::Sub: e = ref[a] + " - " + arg(b); break;
      case NodeOp::Mul: e = arg(a) + " * " + arg(b); break;
      case NodeOp::Div: e = arg(a) + " / " + arg(b); break;
      case NodeOp::PowInt:
        if (node.index >= 2 && node.index <= 4 && simple[a]) {
          e = ref[a];
          for (int k = 1; k < node.index; ++k) e += " * " + ref[a];
        } else {
          e = "f::powi(" + ref[a] + ", " + std::to_string(node.index) + ")";
        }
        break;
      case NodeOp::Pow: e = "f::pow(" + ref[a] + ", " + ref[b] + ")"; break;
      case NodeOp::Atan2:
      case NodeOp::Min:
      case NodeOp::Max:
        e = std::string("f::") + function_name(node.op) + "(" + as_t(a) + ", " + as_t(b) + ")";
        break;
      default: e = std::string("f::") + function_name(node.op) + "(" + ref[a] + ")"; break;
    }
    depth[i] = 1 + std::max(depth[a], depth[b]);
    if (chunked) {
      if (in_chunk == 0) open_chunk();
      chunks << "    v[" << i << "] = " << e << ";\n";
      ref[i] = "v[" + std::to_string(i) + "]";
      simple[i] = true;
      depth[i] = 0;
      if (++in_chunk == kChunkNodes) {
        chunks << "  }\n";
        ++chunk_count;
        in_chunk = 0;
      }
    } else if (uses[i] > 1 || depth[i] > kMaxInlineDepth) {
      body << "    const " << (node.varying ? "T" : "double") << " v" << i << " = " << e << ";\n";
      ref[i] = "v" + std::to_string(i);
      simple[i] = true;
      depth[i] = 0;
    } else {
      ref[i] = e;
      simple[i] = false;
    }
  }
  if (in_chunk > 0) {
    chunks << "  }\n";
    ++chunk_count;
  }
  for (size_t k = 0; k < model.outputs.size(); ++k)
    body << "    xdot[" << k << "] = " << ref[static_cast<size_t>(model.outputs[k])] << ";\n";

  std::ostringstream src;
  src << "// Generated by nmpc from a text model; do not edit.\n"
      << (function ? "#include \"nmpc/model/stage_function.hpp\"\n" : "#include \"nmpc/model/ode_model.hpp\"\n")
      << "#include \"nmpc/model/text_model_functions.hpp\"\n\n"
      << "namespace {\n\n"
      << "struct Functor {\n"
      << "  static constexpr int nx = " << model.nx() << ";\n"
      << "  static constexpr int nu = " << model.nu() << ";\n";
  if (function) {
    const std::vector<bool> depends = outputs_depend_on_controls(model);
    src << "  static constexpr int ny = " << model.outputs.size() << ";\n"
        << "  static bool depends_on_input(int row) {\n"
        << "    static constexpr bool depends[ny] = {";
    for (size_t i = 0; i < depends.size(); ++i) src << (i ? ", " : "") << (depends[i] ? "true" : "false");
    src << "};\n    return row >= 0 && row < ny && depends[row];\n  }\n";
  } else {
    src << "  static nmpc::ModelInfo info() { return {}; }\n";
  }
  src << chunks.str()
      << "  template <class T>\n"
      << "  void operator()(const T* x, const T* u, const double* p, T* xdot) const {\n"
      << "    namespace f = nmpc::textfn;\n"
      << "    (void)x, (void)u, (void)p;\n"
      << (chunked ? "    T v[" + std::to_string(n) + "];\n" : std::string())
      << body.str() << "  }\n"
      << "};\n\n"
      << "}  // namespace\n\n"
      << "extern \"C\" __attribute__((visibility(\"default\"))) int nmpc_text_model_abi() { return "
      << kTextModelAbi << "; }\n"
      << "extern \"C\" __attribute__((visibility(\"default\"))) const char* nmpc_text_model_key() { return \"" << key
      << "\"; }\n"
      << "extern \"C\" __attribute__((visibility(\"default\"))) void* nmpc_text_model_create(\n"
      << "    const nmpc::ModelInfo* info) {\n"
      << "  try {\n"
      << (function ? "    return static_cast<nmpc::StageFunction*>(\n"
                     "        new nmpc::AdStageFunction<Functor>(Functor(), info->parameter_values));\n"
                   : "    return static_cast<nmpc::Model*>(new nmpc::OdeModel<Functor>(Functor(), *info));\n")
      << "  } catch (...) {\n"
      << "    return nullptr;\n"
      << "  }\n"
      << "}\n";
  return src.str();
}

}  // namespace nmpc
