// Small helpers shared by the SQP's translation units (src/nlp/sqp_*.cpp).
#pragma once

#include "nmpc/core/types.hpp"

#include <algorithm>

namespace nmpc::detail {

inline double inf_norm(const Vector& v) { return v.size() > 0 ? v.cwiseAbs().maxCoeff() : 0.0; }

/// Distance of v outside [lb, ub] (0 inside).
inline double outside(double v, double lb, double ub) { return std::max({lb - v, v - ub, 0.0}); }

}  // namespace nmpc::detail
