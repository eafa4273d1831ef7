#include "nmpc/closed_loop/closed_loop_simulator.hpp"

#include <chrono>
#include <random>

namespace nmpc {

ClosedLoopLog simulate_closed_loop(const OcpProblem& problem, MpcController& controller,
                                   CvodesIntegrator& plant, ConstVectorRef x0, int steps,
                                   const std::function<void(int)>& progress) {
  return simulate_closed_loop(problem, controller, plant, x0, steps, PlantDisturbance{}, progress);
}

ClosedLoopLog simulate_closed_loop(const OcpProblem& problem, MpcController& controller,
                                   CvodesIntegrator& plant, ConstVectorRef x0, int steps,
                                   const PlantDisturbance& disturbance, const std::function<void(int)>& progress) {
  const Index nx = x0.size(), nu = problem.us.size();
  ClosedLoopLog log;
  log.Ts = problem.Ts;
  log.X.resize(steps + 1, nx);
  log.U.resize(steps, nu);
  log.solve_time_s.reserve(steps);
  log.feedback_time_s.reserve(steps);
  log.iterations.reserve(steps);
  log.status.reserve(steps);

  // The reference: stage k of the step at t sees that of t + k Ts; the log keeps stage 0's.
  const bool moving = !problem.reference.empty();
  Matrix Xs, Us;
  problem.reference_preview(0.0, Xs, Us);
  log.Xref.resize(steps + 1, nx);
  log.Uref.resize(steps, nu);
  Vector x = x0, x_next(nx), u(nu), u_prev = Us.row(0).transpose();
  // Noise is drawn in a fixed order (the state's entries, then the input's) from one generator.
  std::mt19937_64 rng(disturbance.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const bool noisy = disturbance.noise_std.size() == nx && disturbance.noise_std.maxCoeff() > 0.0;
  const bool disturbed = disturbance.disturbance_std.size() == nu && disturbance.disturbance_std.maxCoeff() > 0.0;
  Vector measured(nx), applied(nu);
  log.X.row(0) = x.transpose();
  for (int k = 0; k < steps; ++k) {
    measured = x;
    if (noisy)
      for (Index i = 0; i < nx; ++i) measured[i] += disturbance.noise_std[i] * normal(rng);
    if (moving) {
      problem.reference_preview(k * problem.Ts, Xs, Us);
      controller.set_reference(Xs, Us);
    }
    log.Xref.row(k) = Xs.row(0);
    log.Uref.row(k) = Us.row(0);
    // Real-time iteration's preparation (a no-op for the other controllers): in a real loop it
    // runs while the plant moves after u_prev was applied; its time counts to this step's.
    double prepare_s = 0.0;
    if (k > 0) {
      const auto start = std::chrono::steady_clock::now();
      if (controller.prepare(u_prev))
        prepare_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    }
    const ControlStep s = controller.feedback(measured, u_prev, u);
    log.U.row(k) = u.transpose();
    log.solve_time_s.push_back(prepare_s + s.time_s);
    log.feedback_time_s.push_back(s.time_s);
    log.iterations.push_back(s.iterations);
    log.status.push_back(s.status_word);
    if (s.retried) ++log.retried_steps;
    applied = u;
    if (disturbed)
      for (Index i = 0; i < nu; ++i) applied[i] += disturbance.disturbance_std[i] * normal(rng);
    const IntegrationResult r = plant.integrate(x, applied, problem.Ts, x_next);
    if (!r.ok) {
      // Step k has no successor state: drop it and keep the rows consistent.
      log.termination = "plant integration failed at step " + std::to_string(k) + " (" + r.message + ")";
      log.X.conservativeResize(k + 1, nx);
      log.U.conservativeResize(k, nu);
      log.Xref.conservativeResize(k + 1, nx);
      log.Uref.conservativeResize(k, nu);
      log.solve_time_s.pop_back();
      log.feedback_time_s.pop_back();
      log.iterations.pop_back();
      log.status.pop_back();
      break;
    }
    x = x_next;
    u_prev = u;
    log.X.row(k + 1) = x.transpose();
    if (k + 1 == steps) {  // the final state's reference
      if (moving) problem.reference_preview((k + 1) * problem.Ts, Xs, Us);
      log.Xref.row(k + 1) = Xs.row(0);
    }
    if (progress) progress(k);
  }
  return log;
}

}  // namespace nmpc
