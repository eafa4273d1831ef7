// A plant that is not built into nmpc, from model to report, using only the installed package:
// a damped pendulum driven by a torque, brought from 0.5 rad to rest, by multiple shooting and by
// collocation; each run's trajectory.csv and summary.json, then a comparison report.
//
//     custom_model OUT_DIR      (exit status 0 when both closed loops reach the origin)
#include <nmpc/closed_loop/closed_loop_simulator.hpp>
#include <nmpc/model/ode_model.hpp>
#include <nmpc/report/comparison_report.hpp>
#include <nmpc/report/run_output.hpp>

#include <cmath>
#include <cstdio>

// 1. The model: a functor templated on the scalar type; nmpc differentiates it.
struct Pendulum {
  static constexpr int nx = 2, nu = 1;
  static nmpc::ModelInfo info() {
    nmpc::ModelInfo i;
    i.name = "pendulum";
    i.state_names = {"theta", "omega"};
    i.state_units = {"rad", "rad/s"};
    i.control_names = {"torque"};
    i.control_units = {"N m"};
    i.parameter_names = {"g_over_l", "damping"};
    i.parameter_values = {9.81, 0.1};
    return i;
  }
  template <class T>
  void operator()(const T* x, const T* u, const double* p, T* xdot) const {
    using std::sin;
    xdot[0] = x[1];
    xdot[1] = -p[0] * sin(x[0]) - p[1] * x[1] + u[0];
  }
};

int main(int argc, char** argv) {
  const std::filesystem::path out = argc > 1 ? argv[1] : "pendulum_out";

  // 2. The control problem.
  nmpc::Scenario scenario;
  scenario.name = "pendulum";
  nmpc::OcpProblem& p = scenario.problem;
  p.model = std::make_shared<nmpc::OdeModel<Pendulum>>();
  p.N = 20;
  p.Ts = 0.05;
  p.Q = nmpc::Matrix::Identity(2, 2);
  p.R = 0.01 * nmpc::Matrix::Identity(1, 1);
  p.u_min = nmpc::Vector::Constant(1, -5.0);
  p.u_max = nmpc::Vector::Constant(1, 5.0);
  p.fill_defaults();
  scenario.x0 = (nmpc::Vector(2) << 0.5, 0.0).finished();
  scenario.steps = 120;

  // 3. Controller and closed loop, once per method; 4. files and report.
  nmpc::ScenarioRuns runs;
  runs.scenario = &scenario;
  bool ok = true;
  for (nmpc::Method method : {nmpc::Method::MultipleShooting, nmpc::Method::Collocation}) {
    nmpc::ControllerOptions options;
    options.method = method;
    auto controller = nmpc::make_controller(p, options);
    nmpc::CvodesIntegrator plant(*p.model);
    nmpc::RunRecord r{scenario.name, nmpc::to_string(method), "ipopt", {}, {}};
    r.log = nmpc::simulate_closed_loop(p, *controller, plant, scenario.x0, scenario.steps);
    r.metrics = nmpc::compute_metrics(p, r.log);
    nmpc::write_run_output(out / scenario.name / (r.method + "-ipopt"), {scenario.name, r.method, "ipopt"}, p,
                           r.log, r.metrics);
    const double final_angle = r.log.X(r.log.X.rows() - 1, 0);
    std::printf("%s: final angle %.3e rad, median step %.3f ms, %d failures\n", r.method.c_str(), final_angle,
                1e3 * r.metrics.solve_time.median, r.metrics.failures);
    ok = ok && r.metrics.failures == 0 && std::abs(final_angle) < 1e-3;
    runs.runs.push_back(std::move(r));
  }
  nmpc::ReportOptions report;
  report.title = "Pendulum: multiple shooting vs collocation";
  report.figures_note = "Draw the figures with share/nmpc/scripts/plot_runs.py " + out.string() + ".";
  nmpc::write_comparison_report(out / "report.md", {runs}, report);
  std::printf("report: %s\n", (out / "report.md").c_str());
  return ok ? 0 : 1;
}
