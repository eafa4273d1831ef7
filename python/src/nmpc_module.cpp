// The extension module nmpc._nmpc: scenarios, the closed loop, the controller for the user's own
// loop, the plant, and the campaigns (compare, paper, bench), on the C++ library. The package
// python/nmpc/__init__.py wraps it (Result, from_dict, plot) and is what users import.
//
// Conventions: every solve and closed loop runs with the GIL released; arrays cross the boundary as
// copies with their shape checked (a wrong shape raises ValueError, a non-number TypeError, never a
// silent conversion); ScenarioError/SetupError become ValueError with the C++ message.
#include "nmpc/core/process_tuning.hpp"
#include "nmpc/report/campaign.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

namespace py = pybind11;

namespace nmpc::python {
namespace {

// MUMPS is not thread-safe and IPOPT guards its calls to it only from 3.14 on (coin-or/Ipopt#733);
// Debian 12 has IPOPT 3.11.9. So every IPOPT solve started from Python holds this lock: such solves
// are serialized, never concurrent. Our SQP and QP solvers share no state and run in parallel.
std::mutex& ipopt_mutex() {
  static std::mutex m;
  return m;
}

bool uses_ipopt(SolverKind solver) { return solver == SolverKind::Ipopt; }

// numpy's way: (3,) or (2, 3).
std::string shape_text(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// Numbers as a numpy array of doubles; TypeError for anything that is not numbers (str, None,
// objects, booleans), ValueError for a ragged nesting.
py::array_t<double> number_array(py::handle obj, const std::string& name) {
  if (py::isinstance<py::str>(obj) || py::isinstance<py::bytes>(obj) || obj.is_none())
    throw py::type_error(name + ": expected numbers, got " + std::string(py::str(py::type::of(obj).attr("__name__"))));
  // A float64 array is taken as it is (the fast path of Controller.step).
  if (py::isinstance<py::array_t<double>>(obj)) return py::reinterpret_borrow<py::array_t<double>>(obj);
  // numpy.asarray, looked up once (a leaked reference: the module outlives every call).
  static const py::handle asarray = py::object(py::module_::import("numpy").attr("asarray")).release();
  py::array a;
  try {
    a = asarray(obj);
  } catch (py::error_already_set& e) {
    if (e.matches(PyExc_ValueError)) throw py::value_error(name + ": not a rectangular array of numbers");
    throw py::type_error(name + ": expected numbers");
  }
  const char kind = a.dtype().kind();
  if (kind != 'i' && kind != 'u' && kind != 'f')
    throw py::type_error(name + ": expected numbers, got an array of dtype " + std::string(py::str(a.dtype())));
  return py::array_t<double, py::array::forcecast>(a);
}

std::string entry(const std::string& name, Index i) { return name + "[" + std::to_string(i + 1) + "]"; }

/// A vector of exactly n numbers (a 1-d array of shape (n,)); NaN refused, inf only if allowed.
Vector vector_arg(py::handle obj, Index n, const std::string& name, const std::string& what, bool allow_inf) {
  const py::array_t<double> a = number_array(obj, name);
  if (a.ndim() != 1 || a.shape(0) != n)
    throw py::value_error(name + ": expected " + std::to_string(n) + " values (" + what + "), got shape " +
                          shape_text(a));
  Vector v(n);
  auto r = a.unchecked<1>();
  for (Index i = 0; i < n; ++i) {
    v[i] = r(i);
    if (std::isnan(v[i])) throw py::value_error(entry(name, i) + ": is NaN");
    if (!allow_inf && !std::isfinite(v[i])) throw py::value_error(entry(name, i) + ": must be finite");
  }
  return v;
}

/// An n x n matrix of finite numbers.
Matrix matrix_arg(py::handle obj, Index n, const std::string& name) {
  const py::array_t<double> a = number_array(obj, name);
  if (a.ndim() != 2 || a.shape(0) != n || a.shape(1) != n)
    throw py::value_error(name + ": expected a " + std::to_string(n) + "x" + std::to_string(n) +
                          " matrix, got shape " + shape_text(a));
  Matrix m(n, n);
  auto r = a.unchecked<2>();
  for (Index i = 0; i < n; ++i)
    for (Index j = 0; j < n; ++j) m(i, j) = r(i, j);
  return m;
}

/// A rows x cols matrix of finite numbers; a 1-d array of cols numbers is repeated in every row.
Matrix rows_arg(py::handle obj, Index rows, Index cols, const std::string& name, const std::string& what) {
  const py::array_t<double> a = number_array(obj, name);
  const bool one = a.ndim() == 1 && a.shape(0) == cols;
  if (!one && (a.ndim() != 2 || a.shape(0) != rows || a.shape(1) != cols))
    throw py::value_error(name + ": expected shape (" + std::to_string(rows) + ", " + std::to_string(cols) + ") (" +
                          what + ") or (" + std::to_string(cols) + ",) for every stage, got shape " + shape_text(a));
  Matrix m(rows, cols);
  if (one) {
    auto r = a.unchecked<1>();
    for (Index i = 0; i < rows; ++i)
      for (Index j = 0; j < cols; ++j) m(i, j) = r(j);
  } else {
    auto r = a.unchecked<2>();
    for (Index i = 0; i < rows; ++i)
      for (Index j = 0; j < cols; ++j) m(i, j) = r(i, j);
  }
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j)
      if (!std::isfinite(m(i, j)))
        throw py::value_error(name + "[" + std::to_string(i) + ", " + std::to_string(j) + "]: must be finite");
  return m;
}

long long integer_arg(py::handle obj, const std::string& name) {
  if (py::isinstance<py::bool_>(obj) || !PyIndex_Check(obj.ptr()))
    throw py::type_error(name + ": expected an integer, got " + std::string(py::str(py::type::of(obj).attr("__name__"))));
  return py::cast<long long>(py::reinterpret_steal<py::object>(PyNumber_Index(obj.ptr())));
}

double real_arg(py::handle obj, const std::string& name) {
  if (py::isinstance<py::bool_>(obj) || !(py::isinstance<py::float_>(obj) || PyIndex_Check(obj.ptr()) ||
                                          py::hasattr(obj, "__float__")) ||
      py::isinstance<py::str>(obj))
    throw py::type_error(name + ": expected a number, got " + std::string(py::str(py::type::of(obj).attr("__name__"))));
  return py::cast<double>(py::reinterpret_steal<py::object>(PyNumber_Float(obj.ptr())));
}

py::array_t<double> to_numpy(const Vector& v) {
  py::array_t<double> a(v.size());
  auto w = a.mutable_unchecked<1>();
  for (Index i = 0; i < v.size(); ++i) w(i) = v[i];
  return a;
}

py::array_t<double> to_numpy(const Matrix& m, Index rows) {
  py::array_t<double> a({static_cast<py::ssize_t>(rows), static_cast<py::ssize_t>(m.cols())});
  auto w = a.mutable_unchecked<2>();
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < m.cols(); ++j) w(i, j) = m(i, j);
  return a;
}

// Sets one field of the control problem, checking the whole problem as a run would (OcpProblem's
// message, e.g. "Q: must be symmetric").
template <class F>
void set_problem(Scenario& s, F&& assign) {
  OcpProblem p = s.problem;
  assign(p);
  try {
    p.validate();
  } catch (const SetupError& e) {
    throw py::value_error(e.what());
  }
  s.problem = std::move(p);
}

std::string source_of(const Scenario& s) { return s.path.empty() ? s.name : s.path.string(); }

// The method and solver of a run: the arguments, else the scenario's, else the method's default
// solver: the rules of `nmpc run --method --solver`. Errors name the argument.
std::pair<Method, SolverKind> resolve(const Scenario& s, const std::optional<std::string>& method,
                                      const std::optional<std::string>& solver) {
  Method m = s.controller.method;
  SolverKind k = s.controller.solver;
  try {
    if (method) m = parse_method(*method);
  } catch (const SetupError& e) {
    throw py::value_error(std::string("method: ") + e.what());
  }
  if (!s.solver_given) k = default_solver(m);
  try {
    if (solver) k = parse_solver(*solver);
  } catch (const SetupError& e) {
    throw py::value_error(std::string("solver: ") + e.what());
  }
  return {m, k};
}

Scenario load(const std::filesystem::path& path) {
  try {
    return load_scenario(path);
  } catch (const ScenarioError& e) {
    // A file that cannot be read is an OSError (FileNotFoundError when missing, IsADirectoryError
    // for a folder) with the library's message alone, as the command line prints it.
    std::error_code ec;
    const bool readable = std::filesystem::is_regular_file(path, ec) && std::ifstream(path).good();
    if (readable) throw;
    PyObject* type = !std::filesystem::exists(path, ec)       ? PyExc_FileNotFoundError
                     : std::filesystem::is_directory(path, ec) ? PyExc_IsADirectoryError
                                                               : PyExc_OSError;
    PyErr_SetString(type, e.what());
    throw py::error_already_set();
  }
}

// After a closed-loop step, at most every 50 ms: a pending Ctrl-C (in the main thread) ends the
// run with KeyboardInterrupt. Python handles signals in the main thread only; elsewhere the check
// returns at once.
std::function<void(int)> signal_check() {
  auto last = std::make_shared<std::chrono::steady_clock::time_point>(std::chrono::steady_clock::now());
  return [last](int) {
    const auto now = std::chrono::steady_clock::now();
    if (now - *last < std::chrono::milliseconds(50)) return;
    *last = now;
    py::gil_scoped_acquire gil;
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
  };
}

py::dict run_closed_loop(const Scenario& scenario, const std::optional<std::string>& method,
                         const std::optional<std::string>& solver, bool progress) {
  const auto [m, k] = resolve(scenario, method, solver);
  const Scenario s = scenario;  // the run's own copy: Python may change `scenario` meanwhile
  RunRecord r;
  {
    py::gil_scoped_release release;
    std::unique_lock<std::mutex> lock(ipopt_mutex(), std::defer_lock);
    if (uses_ipopt(k)) lock.lock();
    r = run_scenario(s, m, k, progress, signal_check());
  }
  const Index steps = r.log.steps();
  py::array_t<double> t(steps), time(steps);
  py::array_t<long long> iters(steps);
  py::list status;
  for (Index i = 0; i < steps; ++i) {
    t.mutable_at(i) = static_cast<double>(i) * r.log.Ts;
    time.mutable_at(i) = r.log.solve_time_s[i];
    iters.mutable_at(i) = r.log.iterations[i];
    status.append(r.log.status[i]);
  }
  py::dict d;
  d["scenario"] = r.scenario;
  d["method"] = r.method;
  d["solver"] = r.solver;
  d["t"] = t;
  d["x"] = to_numpy(r.log.X, steps);
  d["u"] = to_numpy(r.log.U, steps);
  d["solve_time_s"] = time;
  d["iterations"] = iters;
  d["status"] = status;
  d["final_state"] = to_numpy(Vector(r.log.X.row(r.log.X.rows() - 1).transpose()));
  d["summary_json"] = summary_json({r.scenario, r.method, r.solver}, s.problem, r.log, r.metrics);
  d["termination"] = r.log.termination;
  return d;
}

/// A controller for the user's own loop.
class Controller {
 public:
  Controller(const Scenario& scenario, const std::optional<std::string>& method,
             const std::optional<std::string>& solver)
      : scenario_(scenario) {
    const auto [m, k] = resolve(scenario_, method, solver);
    options_ = scenario_.controller;
    options_.method = m;
    options_.solver = k;
    build();
  }

  bool prepare() {
    std::unique_lock<std::mutex> busy = claim("prepare");
    py::gil_scoped_release release;
    return controller_->prepare(u_prev_);
  }

  py::array_t<double> step(py::handle x_obj, py::handle u_prev_obj, bool feedback = false) {
    const Vector x = vector_arg(x_obj, scenario_.problem.nx(), "x", "one per state", false);
    const Vector u_prev = u_prev_obj.is_none()
                              ? u_prev_
                              : vector_arg(u_prev_obj, scenario_.problem.nu(), "u_prev", "one per input", false);
    std::unique_lock<std::mutex> busy = claim("step");
    Vector u(scenario_.problem.nu());
    ControlStep st;
    {
      py::gil_scoped_release release;
      std::unique_lock<std::mutex> lock(ipopt_mutex(), std::defer_lock);
      if (uses_ipopt(options_.solver)) lock.lock();
      const auto start = std::chrono::steady_clock::now();
      st = feedback ? controller_->feedback(x, u_prev, u) : controller_->step(x, u_prev, u);
      call_time_s_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    }
    last_ = st;
    u_prev_ = u;
    ++steps_;
    return to_numpy(u);
  }

  void set_reference(py::handle xs_obj, py::handle us_obj) {
    const OcpProblem& p = scenario_.problem;
    const Matrix Xs = rows_arg(xs_obj, p.N + 1, p.nx(), "xs", "stage k's state reference, k = 0..N");
    const Matrix Us = rows_arg(us_obj, p.N, p.nu(), "us", "stage k's input reference, k = 0..N-1");
    std::unique_lock<std::mutex> busy = claim("set_reference");
    controller_->set_reference(Xs, Us);  // sizes and values checked above
  }

  py::tuple reference_preview(py::handle t_obj) const {
    const double t = real_arg(t_obj, "t");
    if (!std::isfinite(t)) throw py::value_error("t: must be finite");
    Matrix Xs, Us;
    scenario_.problem.reference_preview(t, Xs, Us);
    return py::make_tuple(to_numpy(Xs, Xs.rows()), to_numpy(Us, Us.rows()));
  }

  py::array_t<double> predicted_states() {
    std::unique_lock<std::mutex> busy = claim("predicted_states");
    Matrix X, U;
    controller_->prediction(X, U);
    return to_numpy(X, X.rows());
  }
  py::array_t<double> predicted_controls() {
    std::unique_lock<std::mutex> busy = claim("predicted_controls");
    Matrix X, U;
    controller_->prediction(X, U);
    return to_numpy(U, U.rows());
  }

  void reset() {
    std::unique_lock<std::mutex> busy = claim("reset");
    build();
  }

  const ControlStep& last() const { return last_; }
  int steps() const { return steps_; }
  double call_time_s() const { return call_time_s_; }
  const Vector& u_prev() const { return u_prev_; }
  const ControllerOptions& options() const { return options_; }
  const Scenario& scenario() const { return scenario_; }

 private:
  void build() {
    try {
      controller_ = make_controller(scenario_.problem, options_);
    } catch (const SetupError& e) {
      throw ScenarioError(source_of(scenario_) + ": " + e.what());  // as run_scenario says it
    }
    // u_{-1}: the input reference at t = 0, as simulate_closed_loop's (us unless it moves).
    Matrix Xs, Us;
    scenario_.problem.reference_preview(0.0, Xs, Us);
    u_prev_ = Us.row(0).transpose();
    last_ = ControlStep{};
    last_.status_word = "";
    steps_ = 0;
  }

  // The controller is used by one thread at a time: a second one is refused, not queued.
  std::unique_lock<std::mutex> claim(const char* what) {
    std::unique_lock<std::mutex> lock(busy_, std::try_to_lock);
    if (!lock.owns_lock())
      throw std::runtime_error(std::string("Controller.") + what +
                               ": the controller is busy in another thread (use one controller per thread)");
    return lock;
  }

  Scenario scenario_;
  ControllerOptions options_;
  std::unique_ptr<MpcController> controller_;
  Vector u_prev_;
  ControlStep last_;
  int steps_ = 0;
  double call_time_s_ = 0.0;  // the C++ call of the last step, destructors included
  std::mutex busy_;
};

/// The scenario's plant (CVODES over one sample), for a Python loop around a Controller.
class Plant {
 public:
  explicit Plant(const Scenario& s) : problem_(s.problem), integrator_(s.plant_or_model(), s.plant) {}
  py::array_t<double> step(py::handle x_obj, py::handle u_obj) {
    const Vector x = vector_arg(x_obj, problem_.nx(), "x", "one per state", false);
    const Vector u = vector_arg(u_obj, problem_.nu(), "u", "one per input", false);
    std::unique_lock<std::mutex> lock(busy_, std::try_to_lock);
    if (!lock.owns_lock()) throw std::runtime_error("Plant.step: the plant is busy in another thread");
    Vector x_next(problem_.nx());
    IntegrationResult r;
    {
      py::gil_scoped_release release;
      r = integrator_.integrate(x, u, problem_.Ts, x_next);
    }
    if (!r.ok) throw std::runtime_error("Plant.step: integration failed (" + r.message + ")");
    return to_numpy(x_next);
  }

 private:
  OcpProblem problem_;
  CvodesIntegrator integrator_;
  std::mutex busy_;
};

// A list (or tuple) of str, nothing else (a str is not a list of its letters).
std::vector<std::string> string_list(py::handle obj, const std::string& name) {
  if (py::isinstance<py::str>(obj) || !(py::isinstance<py::list>(obj) || py::isinstance<py::tuple>(obj)))
    throw py::type_error(name + ": expected a list of str, got " + std::string(py::str(py::type::of(obj).attr("__name__"))));
  std::vector<std::string> out;
  for (py::handle h : obj) {
    if (!py::isinstance<py::str>(h)) throw py::type_error(name + ": expected a list of str");
    out.push_back(h.cast<std::string>());
  }
  return out;
}

void rename(Scenario& s, const std::vector<std::string>& states, const std::vector<std::string>& controls) {
  std::unique_ptr<Model> model = s.problem.model->clone();
  model->rename(states, controls);  // SetupError -> ValueError
  s.problem.model = std::shared_ptr<const Model>(std::move(model));
}

py::dict vector_dict(const std::vector<std::string>& names, const std::vector<double>& values) {
  py::dict d;
  for (size_t i = 0; i < names.size(); ++i) d[py::str(names[i])] = values[i];
  return d;
}

std::vector<Scenario> scenario_list(const py::handle& obj) {
  std::vector<Scenario> out;
  for (py::handle h : obj) {
    if (!py::isinstance<Scenario>(h)) throw py::type_error("scenarios: expected Scenario objects");
    out.push_back(h.cast<Scenario>());
  }
  return out;
}

void with_steps(std::vector<Scenario>& scenarios, const std::optional<long long>& steps) {
  if (!steps) return;
  if (*steps <= 0) throw py::value_error("steps: must be a positive integer");
  for (Scenario& s : scenarios) s.steps = static_cast<int>(*steps);
}

std::string compare_impl(std::vector<Scenario> scenarios, const std::string& out, const ReportOptions& options,
                         bool progress) {
  py::gil_scoped_release release;
  std::lock_guard<std::mutex> lock(ipopt_mutex());
  compare_scenarios(scenarios, out, options, progress);
  return (std::filesystem::path(out) / "report.md").string();
}

}  // namespace
}  // namespace nmpc::python

using namespace nmpc;
using namespace nmpc::python;

PYBIND11_MODULE(_nmpc, m) {
  m.doc() = "nmpc's C++ core (nonlinear MPC by multiple shooting, collocation, successive linearization). "
            "Import the package `nmpc`, not this module.";
  m.attr("__version__") = NMPC_VERSION;

  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const SetupError& e) {  // ScenarioError included: bad input
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const std::filesystem::filesystem_error& e) {
      PyErr_SetString(PyExc_OSError, e.what());
    }
  });

  py::class_<Scenario>(m, "Scenario", R"doc(A closed-loop experiment: model, control problem, horizon, initial state,
method and solver options (docs/scenario_format.md).

Make one with nmpc.load_scenario(path), Scenario.from_toml(text) or Scenario.from_dict(d).
Fields are read as copies and set whole (sc.x0 = [0.5, 1.0], sc.N = 20); a value of the wrong
shape raises ValueError, a non-number TypeError.)doc")
      .def_static(
          "from_toml",
          [](const std::string& text, const std::string& source) { return parse_scenario(text, source); },
          py::arg("text"), py::arg("source") = "<string>",
          "Parses a scenario from TOML text (the format of a scenario file). `source` names it in error "
          "messages. Raises ValueError with the message `nmpc run` prints for the same file.")
      .def("copy", [](const Scenario& s) { return Scenario(s); }, "An independent copy.")
      .def("__copy__", [](const Scenario& s) { return Scenario(s); })
      .def("__deepcopy__", [](const Scenario& s, py::handle) { return Scenario(s); }, py::arg("memo"))
      .def_property(
          "name", [](const Scenario& s) { return s.name; },
          [](Scenario& s, const std::string& v) {
            if (v.empty()) throw py::value_error("name: must not be empty");
            s.name = v;
          },
          "The scenario's name (the report's and summary.json's `scenario`).")
      .def_property_readonly("path", [](const Scenario& s) { return s.path.string(); },
                             "The file it was read from ('' for text).")
      .def_property_readonly("model", [](const Scenario& s) { return s.problem.model->info().name; },
                             "The model's name.")
      .def_property_readonly("nx", [](const Scenario& s) { return s.problem.nx(); }, "Number of states.")
      .def_property_readonly("nu", [](const Scenario& s) { return s.problem.nu(); }, "Number of inputs.")
      .def_property(
          "state_names", [](const Scenario& s) { return s.problem.model->info().state_names; },
          [](Scenario& s, py::handle v) {
            rename(s, string_list(v, "state_names"), s.problem.model->info().control_names);
          },
          "The states' names, in the order of x (summary.json, figures); set as a list of nx strings.")
      .def_property(
          "control_names", [](const Scenario& s) { return s.problem.model->info().control_names; },
          [](Scenario& s, py::handle v) {
            rename(s, s.problem.model->info().state_names, string_list(v, "control_names"));
          },
          "The inputs' names, in the order of u; set as a list of nu strings.")
      .def_property_readonly("state_units", [](const Scenario& s) { return s.problem.model->info().state_units; },
                             "The states' units ('' when dimensionless).")
      .def_property_readonly("control_units",
                             [](const Scenario& s) { return s.problem.model->info().control_units; },
                             "The inputs' units.")
      .def_property_readonly("time_unit", [](const Scenario& s) { return s.problem.model->info().time_unit; },
                             "The unit of t and Ts.")
      .def_property_readonly(
          "parameters",
          [](const Scenario& s) {
            const ModelInfo& i = s.problem.model->info();
            return vector_dict(i.parameter_names, i.parameter_values);
          },
          "The model's parameters (name -> value), a copy; change one with set_parameter.")
      .def(
          "set_parameter",
          [](Scenario& s, const std::string& name, py::handle value) {
            const double v = real_arg(value, "parameters." + name);
            std::unique_ptr<Model> model = s.problem.model->clone();
            model->set_parameter(name, v);
            s.problem.model = std::shared_ptr<const Model>(std::move(model));
          },
          py::arg("name"), py::arg("value"),
          "Sets a parameter of the controller's model (and of the plant, unless [plant] gives the plant its own "
          "parameters). ValueError if the model has no such parameter.")
      .def_property(
          "N", [](const Scenario& s) { return s.problem.N; },
          [](Scenario& s, py::handle v) {
            const long long n = integer_arg(v, "N");
            if (n <= 0) throw py::value_error("N: must be a positive integer");
            if (n > ScenarioLimits{}.max_horizon)
              throw py::value_error("N: exceeds the limit of " + std::to_string(ScenarioLimits{}.max_horizon));
            set_problem(s, [&](OcpProblem& p) { p.N = static_cast<int>(n); });
          },
          "Horizon: number of intervals.")
      .def_property(
          "Ts", [](const Scenario& s) { return s.problem.Ts; },
          [](Scenario& s, py::handle v) {
            const double ts = real_arg(v, "Ts");
            if (!(ts > 0.0) || !std::isfinite(ts)) throw py::value_error("Ts: must be a positive finite number");
            set_problem(s, [&](OcpProblem& p) { p.Ts = ts; });
          },
          "Sampling time, in the model's time unit.")
      .def_property(
          "steps", [](const Scenario& s) { return s.steps; },
          [](Scenario& s, py::handle v) {
            const long long n = integer_arg(v, "steps");
            if (n <= 0) throw py::value_error("steps: must be a positive integer");
            if (n > ScenarioLimits{}.max_steps)
              throw py::value_error("steps: exceeds the limit of " + std::to_string(ScenarioLimits{}.max_steps));
            s.steps = static_cast<int>(n);
          },
          "Closed-loop steps.")
      .def_property(
          "x0", [](const Scenario& s) { return to_numpy(s.x0); },
          [](Scenario& s, py::handle v) { s.x0 = vector_arg(v, s.problem.nx(), "x0", "one per state", false); },
          "Initial plant state, shape (nx,).")
#define NMPC_VECTOR_FIELD(field, size, what, inf, doc)                                                      \
  def_property(                                                                                             \
      #field, [](const Scenario& s) { return to_numpy(s.problem.field); },                                  \
      [](Scenario& s, py::handle v) {                                                                       \
        const Vector x = vector_arg(v, s.problem.size(), #field, what, inf);                                \
        set_problem(s, [&](OcpProblem& p) { p.field = x; });                                                \
      },                                                                                                    \
      doc)
      .NMPC_VECTOR_FIELD(xs, nx, "one per state", false, "State reference, shape (nx,).")
      .NMPC_VECTOR_FIELD(us, nu, "one per input", false, "Input reference, shape (nu,).")
      .NMPC_VECTOR_FIELD(x_min, nx, "one per state", true, "State lower bounds (-inf: none), shape (nx,).")
      .NMPC_VECTOR_FIELD(x_max, nx, "one per state", true, "State upper bounds (inf: none), shape (nx,).")
      .NMPC_VECTOR_FIELD(u_min, nu, "one per input", true, "Input lower bounds, shape (nu,).")
      .NMPC_VECTOR_FIELD(u_max, nu, "one per input", true, "Input upper bounds, shape (nu,).")
      .NMPC_VECTOR_FIELD(du_min, nu, "one per input", true, "Input-rate lower bounds per sample, shape (nu,).")
      .NMPC_VECTOR_FIELD(du_max, nu, "one per input", true, "Input-rate upper bounds per sample, shape (nu,).")
#undef NMPC_VECTOR_FIELD
#define NMPC_MATRIX_FIELD(field, size, doc)                                                                 \
  def_property(                                                                                             \
      #field, [](const Scenario& s) { return to_numpy(s.problem.field, s.problem.field.rows()); },          \
      [](Scenario& s, py::handle v) {                                                                       \
        const Matrix w = matrix_arg(v, s.problem.size(), #field);                                           \
        set_problem(s, [&](OcpProblem& p) { p.field = w; });                                                \
      },                                                                                                    \
      doc)
      .NMPC_MATRIX_FIELD(Q, nx, "State weight, shape (nx, nx).")
      .NMPC_MATRIX_FIELD(R, nu, "Input weight, shape (nu, nu).")
      .NMPC_MATRIX_FIELD(QN, nx, "Terminal weight, shape (nx, nx).")
#undef NMPC_MATRIX_FIELD
      .def_property(
          "method", [](const Scenario& s) { return std::string(to_string(s.controller.method)); },
          [](Scenario& s, const std::string& w) {
            try {
              s.controller.method = parse_method(w);
            } catch (const SetupError& e) {
              throw py::value_error(std::string("method: ") + e.what());
            }
            s.method_given = true;
          },
          "The scenario's method (used when run() is given none).")
      .def_property(
          "solver",
          [](const Scenario& s) {
            return std::string(to_string(s.solver_given ? s.controller.solver : default_solver(s.controller.method)));
          },
          [](Scenario& s, const std::string& w) {
            try {
              s.controller.solver = parse_solver(w);
            } catch (const SetupError& e) {
              throw py::value_error(std::string("solver: ") + e.what());
            }
            s.solver_given = true;
          },
          "The scenario's solver (used when run() is given none).")
      .def(
          "f",
          [](const Scenario& s, py::handle x_obj, py::handle u_obj) {
            const Vector x = vector_arg(x_obj, s.problem.nx(), "x", "one per state", false);
            const Vector u = vector_arg(u_obj, s.problem.nu(), "u", "one per input", false);
            Vector xdot(s.problem.nx());
            if (!s.problem.model->eval(x, u, xdot)) throw py::value_error("f: the model is not finite at this x, u");
            return to_numpy(xdot);
          },
          py::arg("x"), py::arg("u"), "The model's right-hand side x' = f(x, u), shape (nx,).")
      .def(
          "rk4",
          [](const Scenario& s, py::handle x_obj, py::handle u_obj, py::handle h_obj, py::handle m_obj) {
            const Vector x = vector_arg(x_obj, s.problem.nx(), "x", "one per state", false);
            const Vector u = vector_arg(u_obj, s.problem.nu(), "u", "one per input", false);
            const double h = real_arg(h_obj, "h");
            const long long steps = integer_arg(m_obj, "steps");
            if (!(h > 0.0) || !std::isfinite(h)) throw py::value_error("h: must be a positive finite number");
            if (steps < 1 || steps > 1000000) throw py::value_error("steps: must be an integer in [1, 1000000]");
            Vector x_next(s.problem.nx());
            if (!s.problem.model->rk4(x, u, h, static_cast<int>(steps), x_next))
              throw py::value_error("rk4: the model is not finite along the step");
            return to_numpy(x_next);
          },
          py::arg("x"), py::arg("u"), py::arg("h"), py::arg("steps") = 1,
          "`steps` classical RK4 steps of size h/steps with u held (the map multiple shooting "
          "uses), shape (nx,).")
      .def("__repr__", [](const Scenario& s) {
        return "<nmpc.Scenario '" + s.name + "': model " + s.problem.model->info().name + ", nx " +
               std::to_string(s.problem.nx()) + ", nu " + std::to_string(s.problem.nu()) + ", N " +
               std::to_string(s.problem.N) + ", Ts " + py::str(py::float_(s.problem.Ts)).cast<std::string>() +
               ", steps " + std::to_string(s.steps) + ">";
      });

  m.def("load_scenario", &load, py::arg("path"),
        "Reads and validates a scenario file. Raises FileNotFoundError (an OSError) for a missing file and "
        "ValueError for a bad one, with the message `nmpc run` prints.");

  m.def("_run", &run_closed_loop, py::arg("scenario"), py::arg("method") = py::none(),
        py::arg("solver") = py::none(), py::arg("progress") = false);

  py::class_<Controller>(m, "Controller", R"doc(Controller(scenario, method=None, solver=None)

The scenario's MPC as a feedback law for your own loop (simulator, gym environment, hardware):

    ctrl = nmpc.Controller(sc, method="ms", solver="sqp")
    u = ctrl.step(x)          # numpy array, shape (nu,)

method/solver default as in run(). The controller keeps the last applied input (the reference us
before the first step) for the rate bounds; step(x, u_prev=...) overrides it. The GIL is released
during the solve; one controller serves one thread at a time (a concurrent call raises RuntimeError).)doc")
      .def(py::init<const Scenario&, const std::optional<std::string>&, const std::optional<std::string>&>(),
           py::arg("scenario"), py::arg("method") = py::none(), py::arg("solver") = py::none())
      .def("step", [](Controller& c, py::handle x, py::handle u_prev) { return c.step(x, u_prev, false); },
           py::arg("x"), py::arg("u_prev") = py::none(),
           "Solves at measured state x (shape (nx,)) and returns the input to apply (shape (nu,)). Never "
           "raises for a failed solve: the input is then the fallback and `status` says why.")
      .def("prepare", &Controller::prepare,
           "Real-time iteration's preparation phase ([sqp] real_time_iteration = true): call it right after "
           "applying the last input, while the plant moves; it linearizes at the shifted plan and builds the "
           "QP. Returns False when there is nothing to prepare (another solver, no solution yet, a failure): "
           "feedback() is then a whole step.")
      .def("feedback", [](Controller& c, py::handle x, py::handle u_prev) { return c.step(x, u_prev, true); },
           py::arg("x"), py::arg("u_prev") = py::none(),
           "Real-time iteration's feedback phase: embeds the measured state x in the prepared QP, solves it and "
           "returns the input (as step(); solve_time_s is this phase's).")
      .def("set_reference", &Controller::set_reference, py::arg("xs"), py::arg("us"),
           "Sets the reference of the next steps per stage: xs of shape (N+1, nx) (stage k's state "
           "reference, x_N's last), us of shape (N, nu); a shape (nx,) / (nu,) is the same at every stage. "
           "It stays until set again (reset() restores the scenario's). For the scenario's own moving "
           "reference at time t: ctrl.set_reference(*ctrl.reference_preview(t)).")
      .def("reference_preview", &Controller::reference_preview, py::arg("t"),
           "The scenario's reference over the horizon seen at time t: (xs, us), shapes (N+1, nx) and (N, nu), "
           "row k at t + k Ts ([reference] of the scenario; its constant xs, us without one).")
      .def("predicted_states", &Controller::predicted_states,
           "The last solve's predicted states, shape (N+1, nx) (empty before a step).")
      .def("predicted_controls", &Controller::predicted_controls,
           "The last solve's planned inputs, shape (N, nu) (empty before a step).")
      .def("reset", &Controller::reset, "Forgets the warm start and the last input, as a new controller.")
      .def_property_readonly("status", [](const Controller& c) { return c.last().status_word; },
                             "The last step's status: 'ok' or the failure's word ('' before a step).")
      .def_property_readonly("solve_time_s", [](const Controller& c) { return c.last().time_s; },
                             "Wall time of the last step, seconds (the C++ step, as trajectory.csv's).")
      .def_property_readonly("iterations", [](const Controller& c) { return c.last().iterations; },
                             "The last step's solver iterations.")
      .def_property_readonly("fallback", [](const Controller& c) { return c.last().fallback; },
                             "True when the last input is the fallback, not the solver's.")
      .def_property_readonly("retried", [](const Controller& c) { return c.last().retried; },
                             "True when the last step's solve ran again from the rollout guess "
                             "(retry_from_rollout: its first solve failed from a guess that was no previous solution).")
      .def_property_readonly("_call_time_s", &Controller::call_time_s,
                             "Wall time of the last step's C++ call, seconds, measured around it in C++ "
                             "(solve_time_s is measured inside the controller; benchmarks compare the two).")
      .def_property_readonly("steps", &Controller::steps, "Steps since construction or reset().")
      .def_property_readonly("u_prev", [](const Controller& c) { return to_numpy(c.u_prev()); },
                             "The input the next step's rate bounds are measured from.")
      .def_property_readonly("method", [](const Controller& c) { return std::string(to_string(c.options().method)); })
      .def_property_readonly("solver", [](const Controller& c) { return std::string(to_string(c.options().solver)); })
      .def_property_readonly("scenario", [](const Controller& c) { return Scenario(c.scenario()); },
                             "A copy of the scenario it was made from.");

  py::class_<Plant>(m, "Plant", R"doc(Plant(scenario)

The scenario's plant as `nmpc run` simulates it (CVODES, the scenario's [plant] tolerances):
x_next = plant.step(x, u) integrates over one sample Ts with u held.)doc")
      .def(py::init<const Scenario&>(), py::arg("scenario"))
      .def("step", &Plant::step, py::arg("x"), py::arg("u"),
           "The state one sample later, shape (nx,). RuntimeError if the integration fails.");

  m.def(
      "_compare",
      [](const Scenario& s, const std::string& out, const std::optional<long long>& steps, bool progress) {
        std::vector<Scenario> scenarios{s};
        with_steps(scenarios, steps);
        return compare_impl(scenarios, out, compare_report_options(scenarios[0]), progress);
      },
      py::arg("scenario"), py::arg("out"), py::arg("steps") = py::none(), py::arg("progress") = false);
  m.def(
      "_paper",
      [](const std::string& out, const std::optional<long long>& steps, bool progress) {
        std::vector<Scenario> scenarios = paper_scenarios();
        with_steps(scenarios, steps);
        return compare_impl(scenarios, out, paper_report_options(), progress);
      },
      py::arg("out"), py::arg("steps") = py::none(), py::arg("progress") = false);
  m.def(
      "_bench",
      [](py::object scenarios_obj, const std::string& out, long long repeats, const std::optional<long long>& steps,
         bool verbose) {
        std::vector<Scenario> scenarios = scenarios_obj.is_none() ? paper_scenarios() : scenario_list(scenarios_obj);
        if (scenarios.empty()) throw py::value_error("scenarios: expected at least one scenario");
        if (repeats < 1 || repeats > 1000) throw py::value_error("repeat: must be an integer in [1, 1000]");
        with_steps(scenarios, steps);
        py::gil_scoped_release release;
        std::lock_guard<std::mutex> lock(ipopt_mutex());
        return run_bench(scenarios, static_cast<int>(repeats), out, verbose);
      },
      py::arg("scenarios"), py::arg("out"), py::arg("repeat"), py::arg("steps") = py::none(),
      py::arg("verbose") = false);
  m.def("keep_heap_mapped", &keep_heap_mapped,
        "Tells glibc to keep freed memory mapped, as the command line does at its start: IPOPT and MUMPS "
        "allocate and free megabytes per solve, and returning them to the system costs up to 40% of an "
        "IPOPT step. Process-wide, so never done on import; call it once in a control process that uses "
        "IPOPT. Returns True when glibc took every setting.");
  m.def("_shipped_dir", [](const std::string& sub) { return shipped_dir(sub).string(); }, py::arg("sub"));
}
