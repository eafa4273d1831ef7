// The SQP controller: multiple shooting or collocation solved by our SqpSolver (solver `sqp`).
//
// It behaves like the IPOPT controller of the same method: each step fixes x_0 and the rate bound
// of u_0, builds the initial guess per ControllerOptions::initial_guess (with `shift`, the
// previous solution's primal AND dual variables shifted by one interval, once a step has been
// solved), solves with ControllerOptions::sqp, applies u_0 clipped to the input bounds, and after a
// failure falls back to the previous plan exactly like the other controllers. ControlStep::time_s
// covers the whole step (guess, every SQP iteration, fallback).
//
//     ControllerOptions opt;
//     opt.method = Method::Collocation;
//     opt.solver = SolverKind::Sqp;
//     auto mpc = make_controller(problem, opt);   // routes here
//     ControlStep s = mpc->step(x, u_prev, u);    // s.iterations: SQP iterations
//
// Common mistakes: use make_controller, not this factory, unless the transcription is built by
// hand; the factory takes ownership of the transcription (the solver keeps a reference to it).
#pragma once

#include "nmpc/closed_loop/mpc_controller.hpp"

#include <memory>

namespace nmpc {

/// The SQP controller of `transcription` (MultipleShooting or DirectCollocation). Throws
/// SetupError if options.sqp is invalid.
std::unique_ptr<MpcController> make_sqp_controller(std::unique_ptr<Transcription> transcription,
                                                   const ControllerOptions& options);

}  // namespace nmpc
