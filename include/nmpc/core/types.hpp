// Basic types shared by every part of nmpc.
//
// Index, Vector and Matrix are Eigen's dynamic double types: problems are chosen at run time (from a
// scenario file or the command line), so sizes are dynamic; they are fixed once in setup() and the
// hot path never resizes them.
//
// Errors are split the way OSQP splits them: a SetupError (an exception) reports a mistake in the
// problem or the options, found before anything runs; a SolveStatus (a value) reports how one solve
// ended, and solve() never throws.
#pragma once

#include <Eigen/Core>

#include <limits>
#include <stdexcept>
#include <string>

namespace nmpc {

using Index = Eigen::Index;
using Vector = Eigen::VectorXd;
using Matrix = Eigen::MatrixXd;

/// +infinity, the value of an absent bound.
inline constexpr double kInf = std::numeric_limits<double>::infinity();

/// Thrown from constructors, setup() and validate() when the problem or options are inconsistent.
/// The message names the field and what is wrong with it.
class SetupError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// How one solve ended.
enum class SolveStatus {
  Solved,             ///< converged to the requested tolerance
  MaxIterations,      ///< iteration cap reached
  Infeasible,         ///< the problem (or its restoration phase) was found infeasible
  Unbounded,          ///< the objective is unbounded below (dual infeasible)
  EvaluationFailed,   ///< the model returned a non-finite value
  NumericalFailure,   ///< factorization or line search broke down
  TimeLimit,          ///< the time budget of the step ran out
  Failed,             ///< any other solver failure
  /// IPOPT stopped at its "acceptable" level (Solved_To_Acceptable_Level): its acceptable_tol
  /// (1e-6) held for several iterations, the requested tolerance did not. Not applied: the
  /// controller falls back as for a failure, and the status word says which it was.
  Acceptable,
};

/// The status as a short word, as written in trajectory.csv (`ok` for Solved).
const char* to_string(SolveStatus status);

}  // namespace nmpc
