// Uses the installed headers and library: a model of its own (not built in), one closed loop.
#include <nmpc/closed_loop/closed_loop_simulator.hpp>
#include <nmpc/model/ode_model.hpp>

#include <cmath>
#include <cstdio>

// A damped pendulum driven by a torque u, to be brought from 0.5 rad to rest at 0.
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

int main() {
  nmpc::OcpProblem p;
  p.model = std::make_shared<nmpc::OdeModel<Pendulum>>();
  p.N = 20;
  p.Ts = 0.05;
  p.Q = nmpc::Matrix::Identity(2, 2);
  p.R = 0.01 * nmpc::Matrix::Identity(1, 1);
  p.u_min = nmpc::Vector::Constant(1, -5.0);
  p.u_max = nmpc::Vector::Constant(1, 5.0);
  p.fill_defaults();
  nmpc::ControllerOptions options;
  options.method = nmpc::Method::Collocation;
  auto controller = nmpc::make_controller(p, options);
  nmpc::CvodesIntegrator plant(*p.model);
  nmpc::Vector x0(2);
  x0 << 0.5, 0.0;
  const nmpc::ClosedLoopLog log = nmpc::simulate_closed_loop(p, *controller, plant, x0, 120);
  const double final_angle = log.X(log.X.rows() - 1, 0);
  std::printf("final angle %.3e rad after %d steps\n", final_angle, log.steps());
  for (const auto& s : log.status)
    if (s != "ok") return 1;
  return std::abs(final_angle) < 1e-3 ? 0 : 1;
}
