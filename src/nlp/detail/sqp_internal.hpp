// Small helpers shared by the SQP's translation units (src/nlp/sqp_*.cpp).
#pragma once

#include "nmpc/core/types.hpp"

#include <algorithm>

namespace nmpc::detail {

inline double inf_norm(const Vector& v) { return v.size() > 0 ? v.cwiseAbs().maxCoeff() : 0.0; }

/// Distance of v outside [lb, ub] (0 inside).
inline double outside(double v, double lb, double ub) { return std::max({lb - v, v - ub, 0.0}); }

/// The SQP's message for a QP subproblem that ended with `status` (a static string).
inline const char* qp_failure_message(SolveStatus status) {
  switch (status) {
    case SolveStatus::Infeasible: return "the QP subproblem is infeasible";
    case SolveStatus::Unbounded: return "the QP subproblem is unbounded";
    case SolveStatus::MaxIterations: return "the QP subproblem reached its iteration limit";
    case SolveStatus::TimeLimit: return "the time budget ran out in a QP subproblem";
    case SolveStatus::NumericalFailure: return "the QP subproblem broke down numerically";
    default: return "the QP subproblem was not solved";
  }
}

}  // namespace nmpc::detail
