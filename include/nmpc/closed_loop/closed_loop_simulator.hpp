// Closed-loop simulation: the controller acts on the plant (CVODES) for a number of samples and
// every step is logged. This is the fifth link of the chain: controller -> closed loop -> report.
//
//     CvodesIntegrator plant(*problem.model);
//     ClosedLoopLog log = simulate_closed_loop(problem, *controller, plant, x0, 40);
//     log.X.row(k)   // plant state at the start of step k (row `steps` is the final state)
//
// Common mistakes: the plant may use a different model from the controller's (mismatch); the log
// always uses the controller's problem for names and for the cost that the report computes.
#pragma once

#include <cstdint>

#include "nmpc/closed_loop/mpc_controller.hpp"
#include "nmpc/integrate/cvodes_integrator.hpp"

#include <functional>
#include <string>
#include <vector>

namespace nmpc {

struct ClosedLoopLog {
  double Ts = 0.0;
  Matrix X;                         ///< (steps + 1) x nx, the plant state at the start of each step
  Matrix U;                         ///< steps x nu, the input applied during each step
  Matrix Xref;                      ///< (steps + 1) x nx, the state reference at each step's time k Ts
  Matrix Uref;                      ///< steps x nu, the input reference at each step's time
  std::vector<double> solve_time_s; ///< wall time of each controller step (real-time iteration: both phases)
  /// The feedback phase's part of it (MpcController::feedback: from the measured state to the
  /// input); the whole step for controllers without a preparation phase.
  std::vector<double> feedback_time_s;
  std::vector<int> iterations;
  std::vector<std::string> status;  ///< "ok" or the failure's word
  int retried_steps = 0;            ///< steps whose solve ran again from the rollout guess (ControlStep::retried)
  std::string termination;          ///< empty when every step ran, else why the run ended early
  int steps() const { return static_cast<int>(U.rows()); }
};

/// What separates the real plant from the controller's model besides its parameters: measurement
/// noise on the state the controller sees and an additive disturbance on the plant's input, both
/// Gaussian, zero-mean, drawn from one generator seeded with `seed` (the same seed: the same run).
struct PlantDisturbance {
  Vector noise_std;        ///< nx standard deviations (empty: no noise)
  Vector disturbance_std;  ///< nu standard deviations (empty: none)
  std::uint64_t seed = 1;
  bool any() const {
    return (noise_std.size() > 0 && noise_std.maxCoeff() > 0.0) ||
           (disturbance_std.size() > 0 && disturbance_std.maxCoeff() > 0.0);
  }
};

/// Runs `steps` closed-loop steps from x0 with u_{-1} = the input reference at t = 0 (problem.us
/// unless the reference moves). Each step is controller.prepare(u_prev) (from the second step on;
/// the real-time iteration's preparation) and controller.feedback(x, u_prev, u). Before step k (t = k Ts) a moving reference (problem.reference)
/// is evaluated at t + j Ts for every stage j and given to controller.set_reference. `progress(k)` is called after
/// step k when given. A plant integration failure ends the run early: the log then holds the steps
/// completed (X one row more than U) and `termination` says why.
ClosedLoopLog simulate_closed_loop(const OcpProblem& problem, MpcController& controller,
                                   CvodesIntegrator& plant, ConstVectorRef x0, int steps,
                                   const std::function<void(int)>& progress = {});
/// The same with noise and disturbance: the controller is given x_k + v_k, the plant integrates
/// with u_k + w_k; the log holds the true states and the controller's inputs.
ClosedLoopLog simulate_closed_loop(const OcpProblem& problem, MpcController& controller,
                                   CvodesIntegrator& plant, ConstVectorRef x0, int steps,
                                   const PlantDisturbance& disturbance,
                                   const std::function<void(int)>& progress = {});

}  // namespace nmpc
