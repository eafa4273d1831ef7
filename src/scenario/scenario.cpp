#include "nmpc/scenario/scenario.hpp"

#include "nmpc/core/hash.hpp"
#include "nmpc/core/names.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <limits>
#include <cstdio>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <vector>

namespace nmpc {
namespace {

std::string one_line(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (unsigned char c : text) {
    if (c == '\n') out += "\\n";
    else if (c == '\r') out += "\\r";
    else if (c == '\t') out += "\\t";
    else if (c < 0x20 || c == 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else out += static_cast<char>(c);
  }
  return out;
}

// The keys each table may hold; "" is the top level.
const std::map<std::string, std::vector<std::string>>& schema() {
  static const std::map<std::string, std::vector<std::string>> s = {
      {"", {"name", "model", "method", "solver", "Ts", "N", "steps", "x0", "parameters", "cost",
            "constraints", "multiple_shooting", "collocation", "successive_linearization", "initial_guess",
            "retry_from_rollout", "apply_least_violation", "time_budget", "ipopt", "qp", "sqp", "plant", "sweep",
            "reference", "scaling"}},
      {"scaling", {"mode", "x", "u"}},
      {"reference", {"changes", "file"}},
      {"cost", {"Q", "R", "QN", "xs", "us"}},
      {"constraints", {"x_min", "x_max", "u_min", "u_max", "du_min", "du_max", "soft_state_bounds", "soft_l1",
                       "soft_l2", "path", "terminal"}},
      {"multiple_shooting", {"rk4_steps"}},
      {"collocation", {"degree", "points", "cost"}},
      {"successive_linearization", {"update", "linearization_point"}},
      {"ipopt", {"tolerance", "max_iterations", "print_level", "max_cpu_time", "linear_solver",
                 "bound_relax_factor"}},
      {"sweep", {"samples", "grid", "seed", "x0_min", "x0_max", "pairs", "tolerance", "plant_parameters"}},
      {"plant", {"rtol", "atol", "max_steps", "parameters", "noise_std", "disturbance_std", "seed"}},
      {"qp", {"tolerance", "max_iterations", "warm_start", "warm_start_shift", "solver", "active_set", "active_set_warm_rounds",
              "stage_active_set", "warm_start_restart_after", "elastic_fallback", "elastic_penalty", "elastic_penalty_max",
              "relaxed_feasibility"}},
      {"sqp", {"tolerance", "max_iterations", "hessian", "globalization", "min_eigenvalue", "real_time_iteration",
               "real_time_qp_tolerance", "min_eigenvalue_relative", "watchdog_trigger", "max_soc", "elastic_mode", "elastic_penalty", "gauss_newton_restart",
               "newton_near_solution", "newton_stays", "trial_derivatives", "hessian_shift_initial", "hessian_shift_trials", "print_level", "qp"}},
      {"sqp.qp", {"tolerance", "max_iterations", "warm_start", "tolerance_factor", "tolerance_max", "solver",
                  "active_set", "active_set_warm_rounds", "stage_active_set", "warm_start_restart_after"}},
  };
  return s;
}

class Reader {
 public:
  Reader(const toml::table& root, std::string source) : root_(root), source_(std::move(source)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& what, const toml::node* at = nullptr) const {
    std::ostringstream msg;
    msg << source_;
    if (at != nullptr && at->source().begin.line > 0) msg << ':' << at->source().begin.line;
    msg << ": " << key << ": " << what;
    throw ScenarioError(msg.str());
  }

  void check_keys() const {
    for (const auto& [table_name, allowed] : schema()) {
      // A dotted name is a sub-table ([sqp.qp]).
      const toml::node* at = table_name.empty() ? nullptr : root_.at_path(table_name).node();
      const toml::table* t = table_name.empty() ? &root_ : (at != nullptr ? at->as_table() : nullptr);
      if (t == nullptr) {
        if (at != nullptr) fail(table_name, "must be a table ([" + table_name + "])", at);
        continue;
      }
      for (const auto& [k, node] : *t) {
        const std::string key(k.str());
        if (std::find(allowed.begin(), allowed.end(), key) != allowed.end()) continue;
        if (table_name == "parameters") continue;
        const std::string best = closest_name(key, allowed);
        const std::string full = table_name.empty() ? key : table_name + "." + key;
        fail(full, "unknown key" + (best.empty() ? std::string() : " (did you mean '" + best + "'?)"), &node);
      }
    }
  }

  const toml::node* node(const std::string& key) const { return root_.at_path(key).node(); }
  bool has(const std::string& key) const { return node(key) != nullptr; }

  double number(const std::string& key, const toml::node* n) const {
    if (auto v = n->value<double>(); v && (n->is_floating_point() || n->is_integer())) {
      if (std::isnan(*v)) fail(key, "is NaN", n);
      return *v;
    }
    fail(key, "must be a number", n);
  }

  double real(const std::string& key, bool required, double fallback, bool finite = true) const {
    const toml::node* n = node(key);
    if (n == nullptr) {
      if (required) fail(key, "missing required key");
      return fallback;
    }
    const double v = number(key, n);
    if (finite && !std::isfinite(v)) fail(key, "must be finite", n);
    return v;
  }

  long long integer(const std::string& key, bool required, long long fallback) const {
    const toml::node* n = node(key);
    if (n == nullptr) {
      if (required) fail(key, "missing required key");
      return fallback;
    }
    if (!n->is_integer()) fail(key, "must be an integer", n);
    return n->value<long long>().value();
  }

  // An optional integer option stored as int: a value outside int's range is refused (a cast
  // would wrap it silently: 4294967297 iterations would become 1).
  int int_option(const std::string& key, int fallback) const {
    const long long v = integer(key, false, fallback);
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) {
      fail(key, "must be an integer in " + std::to_string(std::numeric_limits<int>::min()) + " .. " +
                    std::to_string(std::numeric_limits<int>::max()),
           node(key));
    }
    return static_cast<int>(v);
  }

  bool boolean(const std::string& key, bool required, bool fallback) const {
    const toml::node* n = node(key);
    if (n == nullptr) {
      if (required) fail(key, "missing required key");
      return fallback;
    }
    if (!n->is_boolean()) fail(key, "must be true or false", n);
    return n->value<bool>().value();
  }

  std::string text(const std::string& key, bool required, const std::string& fallback) const {
    const toml::node* n = node(key);
    if (n == nullptr) {
      if (required) fail(key, "missing required key");
      return fallback;
    }
    if (!n->is_string()) fail(key, "must be a string", n);
    return n->value<std::string>().value();
  }

  /// A vector of exactly `size` numbers; an absent key gives `fallback`.
  Vector vector(const std::string& key, int size, bool required, const Vector& fallback, bool finite) const {
    const toml::node* n = node(key);
    if (n == nullptr) {
      if (required) fail(key, "missing required key");
      return fallback;
    }
    return vector_at(key, n, size, finite);
  }

  /// The vector held by node n (named `key` in messages).
  Vector vector_at(const std::string& key, const toml::node* n, int size, bool finite) const {
    const toml::array* a = n->as_array();
    if (a == nullptr) fail(key, "must be an array of " + std::to_string(size) + " numbers", n);
    if (static_cast<int>(a->size()) != size)
      fail(key, "expected " + std::to_string(size) + " entries, got " + std::to_string(a->size()), n);
    Vector v(size);
    for (int i = 0; i < size; ++i) {
      const std::string ki = key + "[" + std::to_string(i + 1) + "]";
      v[i] = number(ki, a->get(i));
      if (finite && !std::isfinite(v[i])) fail(ki, "must be finite", a->get(i));
    }
    return v;
  }

  /// A weight: a flat array of `size` numbers (the diagonal) or a size x size array of arrays.
  Matrix weight(const std::string& key, int size, bool required, const Matrix& fallback) const {
    const toml::node* n = node(key);
    if (n == nullptr) {
      if (required) fail(key, "missing required key");
      return fallback;
    }
    const toml::array* a = n->as_array();
    if (a == nullptr) fail(key, "must be an array (diagonal) or an array of arrays (matrix)", n);
    if (!a->empty() && a->get(0)->is_array()) {
      if (static_cast<int>(a->size()) != size)
        fail(key, "expected a " + std::to_string(size) + "x" + std::to_string(size) + " matrix, got " +
                      std::to_string(a->size()) + " rows", n);
      Matrix W(size, size);
      for (int r = 0; r < size; ++r) {
        const toml::array* row = a->get(r)->as_array();
        const std::string kr = key + "[" + std::to_string(r + 1) + "]";
        if (row == nullptr || static_cast<int>(row->size()) != size)
          fail(kr, "expected a row of " + std::to_string(size) + " numbers", a->get(r));
        for (int c = 0; c < size; ++c) {
          W(r, c) = number(kr + "[" + std::to_string(c + 1) + "]", row->get(c));
          if (!std::isfinite(W(r, c))) fail(kr, "must be finite", row->get(c));
        }
      }
      return W;
    }
    return vector(key, size, true, Vector(), true).asDiagonal();
  }

 private:
  const toml::table& root_;
  std::string source_;
};

std::string safe_file_name(const std::string& stem) {
  std::string out;
  for (char c : stem.substr(0, 100)) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
                    c == '-' || c == '_';
    out += ok ? c : '_';
  }
  if (out.empty() || out == "." || out == "..") out = "scenario";
  return out;
}

// Sets the parameters `name = value` of `table` (scenario key `prefix`) on the model; a name the
// model does not have, or a value that is not a finite number, is refused. Returns them in order.
std::vector<std::pair<std::string, double>> set_parameters(const Reader& in, const toml::table& table,
                                                          const std::string& prefix, Model& model) {
  std::vector<std::pair<std::string, double>> set;
  for (const auto& [k, node] : table) {
    const std::string name(k.str()), key = prefix + "." + name;
    const double v = in.number(key, &node);
    if (!std::isfinite(v)) in.fail(key, "must be finite", &node);
    try {
      model.set_parameter(name, v);
    } catch (const SetupError& e) {
      in.fail(key, e.what(), &node);
    }
    set.emplace_back(name, v);
  }
  return set;
}

// The keys of a [model] table that defines a model.
const std::vector<std::string>& text_model_keys() {
  static const std::vector<std::string> k = {"name",          "states",    "controls",    "state_units",
                                             "control_units", "time_unit", "parameters", "definitions",
                                             "ode"};
  return k;
}

std::vector<std::string> string_array(const Reader& in, const toml::table& table, const std::string& key,
                                      bool required) {
  const std::string full = "model." + key;
  const toml::node* n = table.get(key);
  if (n == nullptr) {
    if (required) in.fail(full, "missing required key", &table);
    return {};
  }
  const toml::array* a = n->as_array();
  if (a == nullptr) in.fail(full, "must be an array of strings", n);
  std::vector<std::string> out;
  for (size_t i = 0; i < a->size(); ++i) {
    const toml::node* e = a->get(i);
    if (!e->is_string()) in.fail(full + "[" + std::to_string(i + 1) + "]", "must be a string", e);
    out.push_back(e->value<std::string>().value());
  }
  return out;
}

// A [model] table: the names, parameters, definitions and equations, parsed into a graph and
// compiled (or found in the cache).
std::unique_ptr<Model> read_text_model(const Reader& in, const toml::table& table, Scenario& s,
                                       const ScenarioLimits& limits) {
  std::map<std::string, const toml::node*> where;  // scenario key -> node, for line numbers
  for (const auto& [k, node] : table) {
    const std::string key(k.str());
    const auto& allowed = text_model_keys();
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end()) {
      const std::string best = closest_name(key, allowed);
      in.fail("model." + key, "unknown key" + (best.empty() ? std::string() : " (did you mean '" + best + "'?)"),
              &node);
    }
  }
  TextModelSpec spec;
  spec.name = s.name;
  if (const toml::node* n = table.get("name")) {
    if (!n->is_string()) in.fail("model.name", "must be a string", n);
    spec.name = n->value<std::string>().value();
  }
  spec.states = string_array(in, table, "states", true);
  spec.controls = string_array(in, table, "controls", true);
  spec.state_units = string_array(in, table, "state_units", false);
  spec.control_units = string_array(in, table, "control_units", false);
  if (const toml::node* n = table.get("time_unit")) {
    if (!n->is_string()) in.fail("model.time_unit", "must be a string", n);
    spec.time_unit = n->value<std::string>().value();
  }
  where["model.states"] = table.get("states");
  where["model.controls"] = table.get("controls");
  where["model.state_units"] = table.get("state_units");
  where["model.control_units"] = table.get("control_units");
  // name = value or name = "expression" tables, in the file's order.
  const auto entries = [&](const char* sub, bool strings, bool required) {
    const std::string key = std::string("model.") + sub;
    const toml::node* n = table.get(sub);
    if (n == nullptr) {
      if (required) in.fail(key, std::string("missing required table ([model.") + sub + "])", &table);
      return;
    }
    const toml::table* t = n->as_table();
    if (t == nullptr) in.fail(key, std::string("must be a table ([model.") + sub + "])", n);
    where[key] = n;
    for (const auto& [k, node] : *t) {
      const std::string name(k.str());
      const std::string full = key + "." + name;
      where[full] = &node;
      if (strings) {
        if (!node.is_string()) in.fail(full, "must be a string (an expression)", &node);
        const std::string text = node.value<std::string>().value();
        (std::string(sub) == "ode" ? spec.ode : spec.definitions).emplace_back(name, text);
      } else {
        const double v = in.number(full, &node);
        if (!std::isfinite(v)) in.fail(full, "must be finite", &node);
        spec.parameters.emplace_back(name, v);
      }
    }
  };
  entries("parameters", false, false);
  entries("definitions", true, false);
  entries("ode", true, true);
  // toml++ orders a table's keys alphabetically; keep the file's order of declaration where it
  // matters to the user (parameters are listed in reports in the order written).
  const auto line_of = [&](const std::string& name, const std::string& table_key) {
    auto it = where.find(table_key + "." + name);
    return it == where.end() ? 0u : it->second->source().begin.line;
  };
  std::stable_sort(spec.parameters.begin(), spec.parameters.end(), [&](const auto& a, const auto& b) {
    return line_of(a.first, "model.parameters") < line_of(b.first, "model.parameters");
  });

  TextModelGraph graph;
  try {
    graph = build_text_model_graph(spec, limits.text_model);
  } catch (const TextModelError& e) {
    std::string key = e.key();
    const std::string what = e.column() > 0 ? "column " + std::to_string(e.column()) + ": " + e.problem()
                                            : e.problem();
    // model.states[2] -> the line of model.states
    const std::string base = key.substr(0, key.find('['));
    auto it = where.find(key);
    if (it == where.end()) it = where.find(base);
    in.fail(key, what, it == where.end() ? &table : it->second);
  }
  s.text_model = spec;
  if (limits.build_text_model) {
    try {
      return limits.build_text_model(graph, s.model_load);
    } catch (const SetupError& e) {
      in.fail("model", e.what(), &table);
    }
  }
  return compile_text_model(graph, JitOptions::from_environment(), &s.model_load);
}

// [constraints.path.NAME] or [constraints.terminal.NAME] tables: expr, min and/or max, soft.
// The expressions are of the model's names (and a text model's definitions), compiled into one
// stage function per kind.
NonlinearConstraints read_nonlinear_constraints(const Reader& in, const std::string& kind, const Model& model,
                                                const Scenario& s, const ScenarioLimits& limits) {
  NonlinearConstraints c;
  const std::string prefix = "constraints." + kind;
  const toml::node* n = in.node(prefix);
  if (n == nullptr) return c;
  const toml::table* t = n->as_table();
  if (t == nullptr) in.fail(prefix, "must be a table of named constraints ([" + prefix + ".NAME])", n);
  // The file's order (toml++ keeps keys sorted).
  std::vector<std::pair<std::string, const toml::node*>> entries;
  for (const auto& [k, node] : *t) entries.emplace_back(std::string(k.str()), &node);
  std::stable_sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) {
    return a.second->source().begin.line < b.second->source().begin.line;
  });
  if (static_cast<int>(entries.size()) > limits.max_nonlinear_constraints)
    in.fail(prefix, std::to_string(entries.size()) + " constraints exceed the limit of " +
                        std::to_string(limits.max_nonlinear_constraints), n);
  static const std::vector<std::string> keys = {"expr", "min", "max", "soft"};
  TextFunctionSpec function;
  function.inputs_allowed = kind == "path";
  std::vector<double> lower, upper;
  for (const auto& [name, node] : entries) {
    const std::string key = prefix + "." + name;
    const toml::table* row = node->as_table();
    if (row == nullptr) in.fail(key, "must be a table with expr and min and/or max", node);
    if (name.empty() || name.size() > 64 ||
        !std::all_of(name.begin(), name.end(), [](unsigned char ch) { return std::isalnum(ch) || ch == '_' || ch == '-'; }))
      in.fail(key, "a constraint's name is letters, digits, '_' and '-' (at most 64 characters)", node);
    for (const auto& [k, v] : *row) {
      const std::string sub(k.str());
      if (std::find(keys.begin(), keys.end(), sub) != keys.end()) continue;
      const std::string best = closest_name(sub, keys);
      in.fail(key + "." + sub, "unknown key" + (best.empty() ? std::string() : " (did you mean '" + best + "'?)"), &v);
    }
    const std::string expr = in.text(key + ".expr", true, "");
    const double lo = in.real(key + ".min", false, -kInf);
    const double hi = in.real(key + ".max", false, kInf);
    if (!in.has(key + ".min") && !in.has(key + ".max")) in.fail(key, "needs min, max or both", node);
    if (lo > hi) in.fail(key + ".min", "exceeds max", in.node(key + ".min"));
    c.soft.push_back(in.boolean(key + ".soft", false, false));
    c.names.push_back(name);
    c.expressions.push_back(expr);
    lower.push_back(lo);
    upper.push_back(hi);
    function.outputs.emplace_back(key + ".expr", expr);
  }
  if (entries.empty()) return NonlinearConstraints{};
  c.lower = Eigen::Map<const Vector>(lower.data(), static_cast<Index>(lower.size()));
  c.upper = Eigen::Map<const Vector>(upper.data(), static_cast<Index>(upper.size()));

  // The names the expressions may use: the model's, with its current parameter values.
  TextModelSpec names = s.text_model ? *s.text_model : TextModelSpec{};
  const ModelInfo& info = model.info();
  names.states = info.state_names;
  names.controls = info.control_names;
  names.parameters.clear();
  for (size_t i = 0; i < info.parameter_names.size(); ++i)
    names.parameters.emplace_back(info.parameter_names[i], info.parameter_values[i]);
  TextModelGraph graph;
  try {
    graph = build_text_function_graph(names, function, limits.text_model);
  } catch (const TextModelError& e) {
    const std::string what = e.column() > 0 ? "column " + std::to_string(e.column()) + ": " + e.problem()
                                            : e.problem();
    const toml::node* at = in.node(e.key());
    in.fail(e.key(), what, at != nullptr ? at : n);
  }
  JitLoad load;
  try {
    c.function = limits.build_text_function ? limits.build_text_function(graph, load)
                                            : compile_text_function(graph, JitOptions::from_environment(), &load);
  } catch (const SetupError& e) {
    in.fail(prefix, e.what(), n);
  }
  return c;
}

// A CSV file of the scenario ([reference] file): a relative path inside the scenario file's
// folder (no absolute path, no "..", no symbolic link out of the folder), a regular file of at
// most max_file_bytes. Returns its text.
std::string read_scenario_file(const Reader& in, const std::string& key, const std::string& name,
                               const std::filesystem::path& folder, const ScenarioLimits& limits) {
  namespace fs = std::filesystem;
  const toml::node* at = in.node(key);
  if (name.empty()) in.fail(key, "must name a file", at);
  if (name.find('\0') != std::string::npos) in.fail(key, "must be a file name", at);
  const fs::path rel(name);
  if (rel.is_absolute() || rel.has_root_name() || rel.has_root_directory())
    in.fail(key, "'" + name + "' must be a path relative to the scenario file's folder", at);
  for (const fs::path& part : rel)
    if (part == "..") in.fail(key, "'" + name + "' must not leave the scenario file's folder ('..')", at);
  std::error_code ec;
  const fs::path base = fs::weakly_canonical(folder.empty() ? fs::path(".") : folder, ec);
  if (ec) in.fail(key, "cannot resolve the scenario file's folder", at);
  const fs::path full = base / rel;
  if (!fs::exists(full, ec)) in.fail(key, "'" + name + "': no such file (relative to " + base.string() + ")", at);
  const fs::path real = fs::canonical(full, ec);
  if (ec) in.fail(key, "'" + name + "': cannot resolve the path", at);
  const auto [end, _] = std::mismatch(base.begin(), base.end(), real.begin(), real.end());
  if (end != base.end()) in.fail(key, "'" + name + "' leads out of the scenario file's folder", at);
  if (!fs::is_regular_file(real, ec)) in.fail(key, "'" + name + "' is not a regular file", at);
  const auto size = fs::file_size(real, ec);
  if (ec) in.fail(key, "'" + name + "': cannot read the file size", at);
  if (size > limits.max_file_bytes)
    in.fail(key, "'" + name + "': file of " + std::to_string(size) + " bytes exceeds the limit of " +
                     std::to_string(limits.max_file_bytes), at);
  std::ifstream f(real, std::ios::binary);
  if (!f) in.fail(key, "'" + name + "': cannot open", at);
  std::stringstream buf;
  buf << f.rdbuf();
  return buf.str();
}

// The fields of one CSV line, split at commas, surrounding blanks (and a trailing '\r') removed.
std::vector<std::string> csv_fields(const std::string& line) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    std::string f = line.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    const auto first = f.find_first_not_of(" \t\r");
    const auto last = f.find_last_not_of(" \t\r");
    out.push_back(first == std::string::npos ? std::string() : f.substr(first, last - first + 1));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

// [reference] file = "ref.csv": a header `t,<state names>,<control names>` (every name exactly
// once, in any order after t), then rows of numbers with strictly increasing finite t.
ReferenceSchedule read_reference_table(const Reader& in, const std::string& text, const std::string& name,
                                       const ModelInfo& info) {
  const std::string key = "reference.file";
  const toml::node* at = in.node(key);
  const auto fail = [&](std::size_t line, const std::string& what) {
    in.fail(key, name + (line > 0 ? " line " + std::to_string(line) : std::string()) + ": " + what, at);
  };
  constexpr std::size_t kMaxRows = 100000;
  const int nx = static_cast<int>(info.state_names.size()), nu = static_cast<int>(info.control_names.size());
  std::vector<std::string> columns = {"t"};
  columns.insert(columns.end(), info.state_names.begin(), info.state_names.end());
  columns.insert(columns.end(), info.control_names.begin(), info.control_names.end());
  std::istringstream lines(text);
  std::string line;
  std::size_t number = 0;
  std::vector<int> target;  // column j of the file -> index into columns
  std::vector<double> times;
  std::vector<std::vector<double>> rows;
  while (std::getline(lines, line)) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;  // blank line
    const std::vector<std::string> fields = csv_fields(line);
    if (target.empty()) {
      std::vector<bool> seen(columns.size(), false);
      for (std::size_t j = 0; j < fields.size(); ++j) {
        const auto it = std::find(columns.begin(), columns.end(), fields[j]);
        if (it == columns.end()) {
          const std::string best = closest_name(fields[j], columns);
          fail(number, "unknown column '" + fields[j] + "'" +
                           (best.empty() ? std::string() : " (did you mean '" + best + "'?)") +
                           "; the header is t, then the state names, then the input names");
        }
        const auto c = static_cast<std::size_t>(it - columns.begin());
        if (seen[c]) fail(number, "column '" + fields[j] + "' appears twice");
        if (j == 0 && c != 0) fail(number, "the first column must be 't'");
        seen[c] = true;
        target.push_back(static_cast<int>(c));
      }
      for (std::size_t c = 0; c < columns.size(); ++c)
        if (!seen[c]) fail(number, "missing column '" + columns[c] + "'");
      continue;
    }
    if (fields.size() != target.size())
      fail(number, "expected " + std::to_string(target.size()) + " columns, got " + std::to_string(fields.size()));
    if (rows.size() >= kMaxRows) fail(number, "more than " + std::to_string(kMaxRows) + " rows");
    std::vector<double> row(columns.size());
    for (std::size_t j = 0; j < fields.size(); ++j) {
      const std::string& f = fields[j];
      char* stop = nullptr;
      const double v = f.empty() ? std::nan("") : std::strtod(f.c_str(), &stop);
      if (f.empty() || stop != f.c_str() + f.size() || !std::isfinite(v))
        fail(number, "column '" + columns[static_cast<std::size_t>(target[j])] + "': '" + f.substr(0, 40) +
                         "' is not a finite number");
      row[static_cast<std::size_t>(target[j])] = v;
    }
    if (!times.empty() && !(row[0] > times.back()))
      fail(number, "t = " + fields[0] + " does not increase (the times must increase strictly)");
    times.push_back(row[0]);
    rows.push_back(std::move(row));
  }
  if (target.empty()) fail(number, "empty file: expected a header t," + [&] {
    std::string h;
    for (std::size_t c = 1; c < columns.size(); ++c) h += (c > 1 ? "," : "") + columns[c];
    return h;
  }());
  if (rows.empty()) fail(number, "no rows after the header");
  Matrix Xs(static_cast<Index>(rows.size()), nx), Us(static_cast<Index>(rows.size()), nu);
  for (std::size_t r = 0; r < rows.size(); ++r) {
    for (int i = 0; i < nx; ++i) Xs(static_cast<Index>(r), i) = rows[r][static_cast<std::size_t>(1 + i)];
    for (int i = 0; i < nu; ++i) Us(static_cast<Index>(r), i) = rows[r][static_cast<std::size_t>(1 + nx + i)];
  }
  try {
    return ReferenceSchedule::table(times, Xs, Us);
  } catch (const SetupError& e) {
    in.fail(key, name + ": " + e.what(), at);
  }
}

// [[reference.changes]]: t, then xs and/or us; a key left out keeps its value.
ReferenceSchedule read_reference_changes(const Reader& in, const OcpProblem& p) {
  const std::string key = "reference.changes";
  const toml::node* n = in.node(key);
  const toml::array* a = n->as_array();
  if (a == nullptr || !a->is_array_of_tables() || a->empty())
    in.fail(key, "must be one or more [[reference.changes]] tables (t, and xs and/or us)", n);
  constexpr std::size_t kMaxChanges = 10000;
  if (a->size() > kMaxChanges) in.fail(key, "more than " + std::to_string(kMaxChanges) + " changes", n);
  const int nx = p.nx(), nu = p.nu();
  std::vector<double> times;
  Matrix Xs(static_cast<Index>(a->size()), nx), Us(static_cast<Index>(a->size()), nu);
  Vector xs = p.xs, us = p.us;
  const std::vector<std::string> keys = {"t", "xs", "us"};
  for (std::size_t i = 0; i < a->size(); ++i) {
    const std::string ki = key + "[" + std::to_string(i + 1) + "]";
    const toml::table& t = *a->get(i)->as_table();
    for (const auto& [k, node] : t) {
      const std::string name(k.str());
      if (std::find(keys.begin(), keys.end(), name) != keys.end()) continue;
      const std::string best = closest_name(name, keys);
      in.fail(ki + "." + name, "unknown key" + (best.empty() ? std::string() : " (did you mean '" + best + "'?)"),
              &node);
    }
    // Keys name the change 1-based; toml++ paths would count from 0, so read the table itself.
    const toml::node* tn = t.get("t");
    if (tn == nullptr) in.fail(ki + ".t", "missing required key", a->get(i));
    const double time = in.number(ki + ".t", tn);
    if (!std::isfinite(time)) in.fail(ki + ".t", "must be finite", tn);
    if (!times.empty() && !(time > times.back())) in.fail(ki + ".t", "must be later than the previous change's t", tn);
    const toml::node* xn = t.get("xs");
    const toml::node* un = t.get("us");
    if (xn == nullptr && un == nullptr) in.fail(ki, "gives neither xs nor us", a->get(i));
    if (xn != nullptr) xs = in.vector_at(ki + ".xs", xn, nx, true);
    if (un != nullptr) us = in.vector_at(ki + ".us", un, nu, true);
    times.push_back(time);
    Xs.row(static_cast<Index>(i)) = xs.transpose();
    Us.row(static_cast<Index>(i)) = us.transpose();
  }
  return ReferenceSchedule::changes(p.xs, p.us, times, Xs, Us);
}

// The [sweep] table: a campaign over initial states (samples in a box, or a grid) and plant
// parameters, with the method x solver pairs to compare.
SweepSpec read_sweep(const Reader& in, const Scenario& s) {
  SweepSpec w;
  const int nx = s.problem.nx();
  const bool has_samples = in.has("sweep.samples"), has_grid = in.has("sweep.grid");
  if (has_samples == has_grid)
    in.fail("sweep", "give exactly one of samples (seeded uniform initial states) and grid (points per state)",
            in.node("sweep"));
  constexpr long long kMaxCases = 10000000;
  if (has_samples) {
    const long long n = in.integer("sweep.samples", true, 0);
    if (n < 1 || n > kMaxCases)
      in.fail("sweep.samples", "must be in 1.." + std::to_string(kMaxCases), in.node("sweep.samples"));
    w.samples = static_cast<int>(n);
  } else {
    const toml::array* a = in.node("sweep.grid")->as_array();
    if (a == nullptr || static_cast<int>(a->size()) != nx)
      in.fail("sweep.grid", "must be an array of " + std::to_string(nx) + " integers (points per state)",
              in.node("sweep.grid"));
    long long total = 1;
    for (size_t i = 0; i < a->size(); ++i) {
      const toml::node* e = a->get(i);
      const std::string key = "sweep.grid[" + std::to_string(i + 1) + "]";
      if (!e->is_integer() || e->value<long long>().value() < 1 || e->value<long long>().value() > kMaxCases)
        in.fail(key, "must be a positive integer", e);
      total *= e->value<long long>().value();
      if (total > kMaxCases) in.fail("sweep.grid", "more than " + std::to_string(kMaxCases) + " cases", e);
      w.grid.push_back(static_cast<int>(e->value<long long>().value()));
    }
  }
  const long long seed = in.integer("sweep.seed", false, 1);
  if (seed < 0) in.fail("sweep.seed", "must be a non-negative integer", in.node("sweep.seed"));
  w.seed = static_cast<std::uint64_t>(seed);
  w.x0_min = in.vector("sweep.x0_min", nx, true, Vector(), true);
  w.x0_max = in.vector("sweep.x0_max", nx, true, Vector(), true);
  for (int i = 0; i < nx; ++i)
    if (w.x0_min[i] > w.x0_max[i])
      in.fail("sweep.x0_min[" + std::to_string(i + 1) + "]", "exceeds sweep.x0_max[" + std::to_string(i + 1) + "]",
              in.node("sweep.x0_min"));
  w.tolerance = in.real("sweep.tolerance", false, w.tolerance);
  if (!(w.tolerance > 0.0)) in.fail("sweep.tolerance", "must be positive", in.node("sweep.tolerance"));
  if (const toml::node* n = in.node("sweep.pairs")) {
    const toml::array* a = n->as_array();
    if (a == nullptr || a->empty()) in.fail("sweep.pairs", "must be a non-empty array of \"method:solver\" strings", n);
    for (size_t i = 0; i < a->size(); ++i) {
      const toml::node* e = a->get(i);
      const std::string key = "sweep.pairs[" + std::to_string(i + 1) + "]";
      if (!e->is_string()) in.fail(key, "must be a string \"method:solver\"", e);
      const std::string word = e->value<std::string>().value();
      const auto colon = word.find(':');
      if (colon == std::string::npos) in.fail(key, "'" + word + "' is not \"method:solver\" (e.g. \"ms:sqp\")", e);
      try {
        const Method m = parse_method(word.substr(0, colon));
        const SolverKind k = parse_solver(word.substr(colon + 1));
        if (m == Method::SuccessiveLinearization ? k == SolverKind::Sqp : k == SolverKind::Qp)
          in.fail(key, "'" + word + "': solver " + to_string(k) + " does not solve " + to_string(m), e);
        for (const auto& [pm, pk] : w.pairs)
          if (pm == m && pk == k) in.fail(key, "'" + word + "' is listed twice", e);
        w.pairs.emplace_back(m, k);
      } catch (const ScenarioError&) {
        throw;
      } catch (const SetupError& err) {
        in.fail(key, err.what(), e);
      }
    }
  }
  if (const toml::node* n = in.node("sweep.plant_parameters")) {
    const toml::table* t = n->as_table();
    if (t == nullptr) in.fail("sweep.plant_parameters", "must be a table ([sweep.plant_parameters])", n);
    for (const auto& [k, node] : *t) {
      const std::string name(k.str());
      const std::string key = "sweep.plant_parameters." + name;
      const toml::array* a = node.as_array();
      if (a == nullptr || a->size() != 2) in.fail(key, "must be [lower, upper]", &node);
      const double lo = in.number(key + "[1]", a->get(0)), hi = in.number(key + "[2]", a->get(1));
      if (!std::isfinite(lo) || !std::isfinite(hi) || lo > hi) in.fail(key, "must be finite with lower <= upper", &node);
      try {
        (void)s.problem.model->parameter(name);
      } catch (const SetupError& err) {
        in.fail(key, err.what(), &node);
      }
      w.plant_parameters.emplace_back(name, lo, hi);
    }
  }
  return w;
}

}  // namespace

long long SweepSpec::cases() const {
  if (grid.empty()) return samples;
  long long n = 1;
  for (int g : grid) n *= g;
  return n;
}

bool is_safe_file_name(const std::string& name) {
  return !name.empty() && name.size() <= 100 && name != "." && name != ".." && safe_file_name(name) == name;
}

ScenarioError::ScenarioError(const std::string& message) : SetupError(one_line(message)) {}

Scenario parse_scenario(const std::string& content, const std::string& source, const ScenarioLimits& limits) {
  toml::table root;
  try {
    root = toml::parse(content, source);
  } catch (const toml::parse_error& e) {
    std::ostringstream msg;
    msg << source;
    if (e.source().begin.line > 0) msg << ':' << e.source().begin.line;
    msg << ": not valid TOML: " << e.description();
    throw ScenarioError(msg.str());
  }
  Reader in(root, source);
  in.check_keys();

  Scenario s;
  if (in.has("name")) {
    s.name = in.text("name", true, "");
    if (!is_safe_file_name(s.name))
      in.fail("name", "'" + s.name + "' cannot name an output folder: use letters, digits, '.', '-' and '_' (at "
                      "most 100 characters, not '.' or '..')", in.node("name"));
  } else {
    s.name = safe_file_name(std::filesystem::path(source).stem().string());
  }
  std::unique_ptr<Model> model;
  const toml::node* model_node = in.node("model");
  if (model_node == nullptr) in.fail("model", "missing required key");
  if (const toml::table* table = model_node->as_table()) {
    model = read_text_model(in, *table, s, limits);
  } else if (model_node->is_string()) {
    try {
      model = make_builtin_model(model_node->value<std::string>().value());
    } catch (const SetupError& e) {
      in.fail("model", e.what(), model_node);
    }
  } else {
    in.fail("model", "must be the name of a built-in model (" + [] {
      std::string n;
      for (const std::string& m : builtin_model_names()) n += (n.empty() ? "" : ", ") + m;
      return n;
    }() + ") or a table defining one ([model] with states, controls and ode)", model_node);
  }
  if (const toml::table* params = root["parameters"].as_table()) set_parameters(in, *params, "parameters", *model);
  const int nx = model->nx(), nu = model->nu();

  OcpProblem& p = s.problem;
  p.Ts = in.real("Ts", true, 0.0);
  if (!(p.Ts > 0.0)) in.fail("Ts", "must be positive", in.node("Ts"));
  const long long N = in.integer("N", true, 0);
  if (N <= 0) in.fail("N", "must be a positive integer", in.node("N"));
  if (N > limits.max_horizon) in.fail("N", "exceeds the limit of " + std::to_string(limits.max_horizon), in.node("N"));
  p.N = static_cast<int>(N);
  const long long steps = in.integer("steps", true, 0);
  if (steps <= 0) in.fail("steps", "must be a positive integer", in.node("steps"));
  if (steps > limits.max_steps)
    in.fail("steps", "exceeds the limit of " + std::to_string(limits.max_steps), in.node("steps"));
  s.steps = static_cast<int>(steps);
  s.x0 = in.vector("x0", nx, true, Vector(), true);

  p.Q = in.weight("cost.Q", nx, true, Matrix());
  p.R = in.weight("cost.R", nu, true, Matrix());
  p.QN = in.weight("cost.QN", nx, false, p.Q);
  p.xs = in.vector("cost.xs", nx, false, Vector::Zero(nx), true);
  p.us = in.vector("cost.us", nu, false, Vector::Zero(nu), true);
  p.x_min = in.vector("constraints.x_min", nx, false, Vector::Constant(nx, -kInf), false);
  p.x_max = in.vector("constraints.x_max", nx, false, Vector::Constant(nx, kInf), false);
  p.u_min = in.vector("constraints.u_min", nu, false, Vector::Constant(nu, -kInf), false);
  p.u_max = in.vector("constraints.u_max", nu, false, Vector::Constant(nu, kInf), false);
  p.du_min = in.vector("constraints.du_min", nu, false, Vector::Constant(nu, -kInf), false);
  p.du_max = in.vector("constraints.du_max", nu, false, Vector::Constant(nu, kInf), false);
  const auto check_pair = [&](const char* lo_key, const Vector& lo, const char* hi_key, const Vector& hi) {
    for (Index i = 0; i < lo.size(); ++i)
      if (lo[i] > hi[i])
        in.fail(std::string(lo_key) + "[" + std::to_string(i + 1) + "]",
                "lower bound " + std::to_string(lo[i]) + " exceeds " + hi_key + "[" + std::to_string(i + 1) +
                    "] = " + std::to_string(hi[i]),
                in.node(lo_key));
  };
  check_pair("constraints.x_min", p.x_min, "constraints.x_max", p.x_max);
  check_pair("constraints.u_min", p.u_min, "constraints.u_max", p.u_max);
  check_pair("constraints.du_min", p.du_min, "constraints.du_max", p.du_max);
  p.soft_state_bounds = in.boolean("constraints.soft_state_bounds", false, false);
  p.soft_l1 = in.real("constraints.soft_l1", false, p.soft_l1);
  p.soft_l2 = in.real("constraints.soft_l2", false, p.soft_l2);
  if (p.soft_l1 < 0.0) in.fail("constraints.soft_l1", "must be >= 0", in.node("constraints.soft_l1"));
  if (p.soft_l2 < 0.0) in.fail("constraints.soft_l2", "must be >= 0", in.node("constraints.soft_l2"));
  p.path = read_nonlinear_constraints(in, "path", *model, s, limits);
  p.terminal = read_nonlinear_constraints(in, "terminal", *model, s, limits);
  p.model = std::shared_ptr<const Model>(std::move(model));
  try {
    p.validate();
  } catch (const SetupError& e) {
    const std::string what = e.what();
    // OcpProblem names its fields; the file's keys sit in [cost] or [constraints].
    const std::string field = what.substr(0, what.find(':'));
    const bool is_cost = field == "Q" || field == "R" || field == "QN" || field == "xs" || field == "us";
    const std::string key = (is_cost ? "cost." : "constraints.") + field;
    in.fail(key, what.substr(what.find(':') + 2), in.node(key));
  }

  std::string reference_text;  // the CSV's text: part of the scenario's identity (its digest)
  if (in.has("reference")) {
    const bool has_changes = in.has("reference.changes"), has_file = in.has("reference.file");
    if (has_changes == has_file)
      in.fail("reference", "give exactly one of [[reference.changes]] (setpoint changes) and file (a CSV table)",
              in.node("reference"));
    if (has_changes) {
      p.reference = read_reference_changes(in, p);
    } else {
      const std::string name = in.text("reference.file", true, "");
      reference_text =
          read_scenario_file(in, "reference.file", name, std::filesystem::path(source).parent_path(), limits);
      p.reference = read_reference_table(in, reference_text, name, p.model->info());
    }
  }

  ControllerOptions& c = s.controller;
  const auto word = [&](const std::string& key, const std::string& fallback, auto parse) {
    const std::string w = in.text(key, false, fallback);
    try {
      return parse(w);
    } catch (const SetupError& e) {
      in.fail(key, e.what(), in.node(key));
    }
  };
  s.method_given = in.has("method");
  s.solver_given = in.has("solver");
  c.method = word("method", "multiple-shooting", parse_method);
  c.solver = word("solver", to_string(default_solver(c.method)), parse_solver);
  c.initial_guess = word("initial_guess", "shift", parse_initial_guess);
  // The retry can double a failing step's time: off under a time budget unless asked for.
  c.retry_from_rollout = in.boolean("retry_from_rollout", false, !in.has("time_budget"));
  c.apply_least_violation = in.boolean("apply_least_violation", false, true);

  const long long rk4 = in.integer("multiple_shooting.rk4_steps", false, 1);
  if (rk4 < 1 || rk4 > 1000)
    in.fail("multiple_shooting.rk4_steps", "must be in 1..1000", in.node("multiple_shooting.rk4_steps"));
  c.multiple_shooting.rk4_steps = static_cast<int>(rk4);
  const long long degree = in.integer("collocation.degree", false, 3);
  if (degree < 1 || degree > 9) in.fail("collocation.degree", "must be in 1..9", in.node("collocation.degree"));
  c.collocation.degree = static_cast<int>(degree);
  c.collocation.points = word("collocation.points", "legendre", parse_collocation_points);
  c.collocation.cost = word("collocation.cost", "mesh-points", parse_collocation_cost);

  c.successive_linearization.update =
      word("successive_linearization.update", "full", parse_linearization_update);
  c.successive_linearization.point =
      word("successive_linearization.linearization_point", "same-index", parse_linearization_point);
  c.qp_warm_start = in.boolean("qp.warm_start", false, c.qp_warm_start);
  c.qp_warm_start_shift = in.boolean("qp.warm_start_shift", false, c.qp_warm_start_shift);
  c.qp_solver = word("qp.solver", to_string(c.qp_solver), parse_qp_solver);
  // [scaling]: x and u given (typical magnitudes), or mode = "auto".
  {
    const bool given = in.has("scaling.x") || in.has("scaling.u");
    c.scaling.mode = word("scaling.mode", given ? "given" : "none", parse_scaling_mode);
    if (c.scaling.mode == ScalingMode::Given) {
      c.scaling.x = in.vector("scaling.x", nx, true, Vector(), true);
      c.scaling.u = in.vector("scaling.u", nu, true, Vector(), true);
      for (int i = 0; i < nx; ++i)
        if (!(c.scaling.x[i] > 0.0)) in.fail("scaling.x[" + std::to_string(i + 1) + "]", "must be positive", in.node("scaling.x"));
      for (int i = 0; i < nu; ++i)
        if (!(c.scaling.u[i] > 0.0)) in.fail("scaling.u[" + std::to_string(i + 1) + "]", "must be positive", in.node("scaling.u"));
    } else if (given) {
      in.fail("scaling", "x and u are the scales of mode \"given\"", in.node("scaling"));
    }
  }
  RiccatiIpmOptions& qpo = c.qp;
  qpo.max_iterations = in.int_option("qp.max_iterations", qpo.max_iterations);
  const double qp_tol = in.real("qp.tolerance", false, qpo.tol_stationarity);
  qpo.tol_stationarity = qpo.tol_equality = qpo.tol_inequality = qpo.tol_complementarity = qp_tol;
  qpo.condensed_active_set = in.boolean("qp.active_set", false, qpo.condensed_active_set);
  // The active set's warm-start rounds: each costs about one interior-point iteration.
  // And the interior point's cold restart of a warm solve (0: never).
  auto warm_rounds = [&](const std::string& key, int fallback) {
    const long long v = in.integer(key, false, fallback);
    if (v < 0 || v > 1000) in.fail(key, "must be an integer in 0 .. 1000", in.node(key));
    return static_cast<int>(v);
  };
  qpo.active_set_warm_rounds = warm_rounds("qp.active_set_warm_rounds", qpo.active_set_warm_rounds);
  qpo.stage_active_set = in.boolean("qp.stage_active_set", false, qpo.stage_active_set);
  qpo.warm_start_restart_after = warm_rounds("qp.warm_start_restart_after", qpo.warm_start_restart_after);
  if (std::string err = qpo.validate(); !err.empty()) in.fail("qp", err, in.node("qp"));
  // Successive linearization's elastic fallback (ControllerOptions::qp_elastic_fallback).
  c.qp_elastic_fallback = in.boolean("qp.elastic_fallback", false, c.qp_elastic_fallback);
  c.qp_elastic_penalty = in.real("qp.elastic_penalty", false, c.qp_elastic_penalty);
  if (!(c.qp_elastic_penalty > 0.0)) in.fail("qp.elastic_penalty", "must be > 0", in.node("qp.elastic_penalty"));
  c.qp_elastic_penalty_max = in.real("qp.elastic_penalty_max", false, std::max(c.qp_elastic_penalty_max, c.qp_elastic_penalty));
  if (!(c.qp_elastic_penalty_max >= c.qp_elastic_penalty))
    in.fail("qp.elastic_penalty_max", "must be at least qp.elastic_penalty", in.node("qp.elastic_penalty_max"));
  c.qp_relaxed_feasibility = in.real("qp.relaxed_feasibility", false, c.qp_relaxed_feasibility);
  if (!(c.qp_relaxed_feasibility >= 0.0))
    in.fail("qp.relaxed_feasibility", "must be >= 0", in.node("qp.relaxed_feasibility"));

  IpoptOptions& ip = c.ipopt;
  ip.tolerance = in.real("ipopt.tolerance", false, ip.tolerance);
  ip.max_iterations = in.int_option("ipopt.max_iterations", ip.max_iterations);
  ip.print_level = in.int_option("ipopt.print_level", ip.print_level);
  ip.max_cpu_time = in.real("ipopt.max_cpu_time", false, ip.max_cpu_time);
  ip.linear_solver = in.text("ipopt.linear_solver", false, ip.linear_solver);
  ip.bound_relax_factor = in.real("ipopt.bound_relax_factor", false, ip.bound_relax_factor);
  if (std::string err = ip.validate(); !err.empty()) {
    const std::string field = err.substr(0, err.find(' '));
    in.fail("ipopt." + field, err.substr(err.find(' ') + 1), in.node("ipopt." + field));
  }
  SqpOptions& sq = c.sqp;
  const double sqp_tol = in.real("sqp.tolerance", false, sq.tol_stationarity);
  sq.tol_stationarity = sq.tol_equality = sq.tol_inequality = sq.tol_complementarity = sqp_tol;
  sq.max_iterations = in.int_option("sqp.max_iterations", sq.max_iterations);
  sq.hessian = word("sqp.hessian", "exact", parse_sqp_hessian);
  sq.globalization = word("sqp.globalization", to_string(sq.globalization), parse_sqp_globalization);
  sq.min_eigenvalue = in.real("sqp.min_eigenvalue", false, sq.min_eigenvalue);
  sq.min_eigenvalue_relative = in.real("sqp.min_eigenvalue_relative", false, sq.min_eigenvalue_relative);
  sq.watchdog_trigger = in.int_option("sqp.watchdog_trigger", sq.watchdog_trigger);
  sq.max_soc = in.int_option("sqp.max_soc", sq.max_soc);
  sq.real_time_iteration = in.boolean("sqp.real_time_iteration", false, false);
  sq.real_time_qp_tolerance = in.real("sqp.real_time_qp_tolerance", false, sq.real_time_qp_tolerance);
  sq.elastic_mode = in.boolean("sqp.elastic_mode", false, sq.elastic_mode);
  sq.elastic_penalty = in.real("sqp.elastic_penalty", false, sq.elastic_penalty);
  sq.gauss_newton_restart = in.boolean("sqp.gauss_newton_restart", false, sq.gauss_newton_restart);
  sq.newton_near_solution = in.real("sqp.newton_near_solution", false, sq.newton_near_solution);
  sq.newton_stays = in.boolean("sqp.newton_stays", false, sq.newton_stays);
  sq.trial_derivatives = in.boolean("sqp.trial_derivatives", false, sq.trial_derivatives);
  sq.hessian_shift_initial = in.real("sqp.hessian_shift_initial", false, sq.hessian_shift_initial);
  {
    const long long trials = in.integer("sqp.hessian_shift_trials", false, sq.hessian_shift_trials);
    if (trials < 0 || trials > 60) in.fail("sqp.hessian_shift_trials", "must be an integer in 0 .. 60", in.node("sqp.hessian_shift_trials"));
    sq.hessian_shift_trials = static_cast<int>(trials);
  }
  sq.print_level = in.int_option("sqp.print_level", sq.print_level);
  // The SQP's QP subproblems: tolerances at most the SQP's (SqpOptions::validate), 1e-10 by
  // default or the SQP's own where that is tighter.
  sq.qp_warm_start = in.boolean("sqp.qp.warm_start", false, sq.qp_warm_start);
  sq.qp.max_iterations = in.int_option("sqp.qp.max_iterations", sq.qp.max_iterations);
  const double sqp_qp_tol = in.real("sqp.qp.tolerance", false, std::min(sq.qp.tol_stationarity, sqp_tol));
  sq.qp.tol_stationarity = sq.qp.tol_equality = sq.qp.tol_inequality = sq.qp.tol_complementarity = sqp_qp_tol;
  sq.qp_solver = word("sqp.qp.solver", to_string(sq.qp_solver), parse_qp_solver);
  sq.qp.condensed_active_set = in.boolean("sqp.qp.active_set", false, sq.qp.condensed_active_set);
  sq.qp.active_set_warm_rounds = warm_rounds("sqp.qp.active_set_warm_rounds", sq.qp.active_set_warm_rounds);
  sq.qp.stage_active_set = in.boolean("sqp.qp.stage_active_set", false, sq.qp.stage_active_set);
  sq.qp.warm_start_restart_after = warm_rounds("sqp.qp.warm_start_restart_after", sq.qp.warm_start_restart_after);
  sq.qp_tolerance_factor = in.real("sqp.qp.tolerance_factor", false, sq.qp_tolerance_factor);
  sq.qp_tolerance_max = in.real("sqp.qp.tolerance_max", false, sq.qp_tolerance_max);
  if (std::string err = sq.qp.validate(); !err.empty()) in.fail("sqp.qp", err, in.node("sqp.qp"));
  if (std::string err = sq.validate(); !err.empty()) in.fail("sqp", err, in.node("sqp"));
  // One budget for every solver's step: IPOPT's CPU-time limit, the wall-time limit of our QP
  // solver, and that of the whole SQP solve (its QPs get what is left).
  if (in.has("time_budget")) {
    const double budget = in.real("time_budget", false, 0.0);
    if (!(budget > 0.0)) in.fail("time_budget", "must be a positive number of seconds", in.node("time_budget"));
    ip.max_cpu_time = budget;
    c.qp.max_time_s = budget;
    c.sqp.max_time_s = budget;
  }
  s.plant.rtol = in.real("plant.rtol", false, s.plant.rtol);
  s.plant.atol = in.real("plant.atol", false, s.plant.atol);
  s.plant.max_steps = static_cast<long>(in.integer("plant.max_steps", false, s.plant.max_steps));
  if (std::string err = s.plant.validate(); !err.empty()) {
    const std::string field = err.substr(0, err.find(' '));
    in.fail("plant." + field, err.substr(err.find(' ') + 1), in.node("plant." + field));
  }
  // The plant as it differs from the model: other parameter values, noise, a disturbance.
  if (const toml::node* n = in.node("plant.parameters")) {
    const toml::table* t = n->as_table();
    if (t == nullptr) in.fail("plant.parameters", "must be a table ([plant.parameters])", n);
    auto plant_model = p.model->clone();
    s.plant_parameters = set_parameters(in, *t, "plant.parameters", *plant_model);
    s.plant_model = std::shared_ptr<const Model>(std::move(plant_model));
  }
  const auto std_vector = [&](const char* key, int size) {
    Vector v = in.vector(key, size, false, Vector(), true);
    for (Index i = 0; i < v.size(); ++i)
      if (v[i] < 0.0) in.fail(std::string(key) + "[" + std::to_string(i + 1) + "]", "must be >= 0", in.node(key));
    return v;
  };
  s.disturbance.noise_std = std_vector("plant.noise_std", nx);
  s.disturbance.disturbance_std = std_vector("plant.disturbance_std", nu);
  const long long seed = in.integer("plant.seed", false, 1);
  if (seed < 0) in.fail("plant.seed", "must be a non-negative integer", in.node("plant.seed"));
  s.disturbance.seed = static_cast<std::uint64_t>(seed);
  if (in.has("sweep")) s.sweep = read_sweep(in, s);
  Hash128 digest;
  digest.add(content);
  if (!reference_text.empty()) digest.add(reference_text);
  s.source_digest = digest.hex();
  return s;
}

Scenario load_scenario(const std::filesystem::path& path, const ScenarioLimits& limits) {
  const std::string source = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw ScenarioError(source + ": not a readable file");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) throw ScenarioError(source + ": cannot read file size");
  if (size > limits.max_file_bytes)
    throw ScenarioError(source + ": file of " + std::to_string(size) + " bytes exceeds the limit of " +
                        std::to_string(limits.max_file_bytes));
  std::ifstream f(path, std::ios::binary);
  if (!f) throw ScenarioError(source + ": cannot open");
  std::stringstream buf;
  buf << f.rdbuf();
  Scenario s = parse_scenario(buf.str(), source, limits);
  s.path = path;
  return s;
}

}  // namespace nmpc
