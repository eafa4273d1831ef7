#include "nmpc/core/types.hpp"

namespace nmpc {

const char* to_string(SolveStatus status) {
  switch (status) {
    case SolveStatus::Solved: return "ok";
    case SolveStatus::MaxIterations: return "max_iterations";
    case SolveStatus::Infeasible: return "infeasible";
    case SolveStatus::Unbounded: return "unbounded";
    case SolveStatus::EvaluationFailed: return "evaluation_failed";
    case SolveStatus::NumericalFailure: return "numerical_failure";
    case SolveStatus::TimeLimit: return "time_limit";
    case SolveStatus::Failed: return "failed";
    case SolveStatus::Acceptable: return "acceptable";
  }
  return "failed";
}

}  // namespace nmpc
