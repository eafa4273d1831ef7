// Closed loops of the shipped scenarios for the regression tests, and their comparison.
#pragma once

#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <algorithm>
#include <string>

namespace nmpc::test {

/// examples/NAME from the source tree.
inline Scenario load_example(const std::string& name) {
  return load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/" + name);
}

/// The scenario's closed loop with its own options but this method, solver and initial guess.
inline ClosedLoopLog run_closed_loop(const Scenario& s, Method method, SolverKind solver, InitialGuess guess) {
  ControllerOptions options = s.controller;
  options.method = method;
  options.solver = solver;
  options.initial_guess = guess;
  auto controller = make_controller(s.problem, options);
  CvodesIntegrator plant(s.plant_or_model(), s.plant);
  return simulate_closed_loop(s.problem, *controller, plant, s.x0, s.steps, s.disturbance);
}

/// Largest |reference - other| per column, divided by the column's largest |reference|.
inline double scaled_difference(const Matrix& reference, const Matrix& other) {
  double worst = 0.0;
  for (Index i = 0; i < reference.cols(); ++i)
    worst = std::max(worst, (reference.col(i) - other.col(i)).cwiseAbs().maxCoeff() /
                                reference.col(i).cwiseAbs().maxCoeff());
  return worst;
}

}  // namespace nmpc::test
