// IpoptSolver: solves an NlpProblem with IPOPT (Debian's coinor-libipopt, MUMPS), using the exact
// sparse Jacobian and the exact Hessian of the Lagrangian that the problem provides.
//
// One IpoptSolver keeps its IpoptApplication between solves, so an MPC loop pays the set-up once.
// This header does not include IPOPT: the adapter lives in src/nlp/ipopt_adapter.cpp.
//
//     IpoptSolver ipopt({.tolerance = 1e-8, .max_iterations = 100});
//     NlpResult r = ipopt.solve(problem, w0);   // r.status, r.w, r.lambda, r.iterations
//
// Common mistakes: w0 must have num_variables() entries; IPOPT moves an initial point that lies
// outside the bounds inside them (bound_push), so a guess on a bound is legal. No ipopt.opt file is
// read: every option comes from IpoptOptions, so a stray file in the working directory changes
// nothing.
#pragma once

#include "nmpc/core/types.hpp"
#include "nmpc/nlp/nlp_problem.hpp"

#include <memory>
#include <string>

namespace nmpc {

struct IpoptOptions {
  double tolerance = 1e-8;      ///< IPOPT `tol`: the scaled KKT error at which it stops
  int max_iterations = 100;     ///< IPOPT `max_iter` (the authors' scripts use 100)
  int print_level = 0;          ///< IPOPT `print_level`, 0 (silent) .. 12
  double max_cpu_time = 60.0;   ///< IPOPT `max_cpu_time`, seconds per solve
  std::string linear_solver = "mumps";  ///< IPOPT `linear_solver`
  /// IPOPT `bound_relax_factor`: bounds are relaxed by this (relative) amount; IPOPT's default
  /// 1e-8 moves an optimum with an active bound by up to its sensitivity times 1e-8. 0 = exact.
  double bound_relax_factor = 1e-8;
  /// IPOPT `acceptable_iter`: after this many consecutive iterates at its "acceptable" level
  /// (acceptable_tol 1e-6) IPOPT stops with SolveStatus::Acceptable; 0 turns that off.
  int acceptable_iterations = 15;

  /// Empty when the options are usable, otherwise a message naming the bad field.
  std::string validate() const;
};

struct NlpResult {
  SolveStatus status = SolveStatus::Failed;
  std::string message;      ///< the solver's own word for how it ended (IPOPT's return status)
  Vector w;                 ///< the last iterate (the optimum when status == Solved)
  Vector lambda;            ///< constraint multipliers at w
  double objective = 0.0;
  int iterations = 0;
  /// status Infeasible at a point of local infeasibility (IPOPT's LOCAL_INFEASIBILITY: a
  /// stationary point of the constraint violation), not a failed restoration phase.
  bool local_infeasibility = false;
};

class IpoptSolver {
 public:
  explicit IpoptSolver(const IpoptOptions& options = {});
  ~IpoptSolver();
  IpoptSolver(const IpoptSolver&) = delete;
  IpoptSolver& operator=(const IpoptSolver&) = delete;

  /// Solves `problem` from the initial point w0. Never throws for a solver failure: the status says.
  NlpResult solve(NlpProblem& problem, const Vector& w0);
  /// Same, writing into `result` (whose vectors keep their storage between calls).
  void solve(NlpProblem& problem, const Vector& w0, NlpResult& result);

  const IpoptOptions& options() const { return options_; }

 private:
  struct Impl;
  IpoptOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace nmpc
