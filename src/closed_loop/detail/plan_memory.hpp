// PlanMemory: the last successful plan of a controller, for the fallback after a failed solve
// (private to src/closed_loop; shared by every MpcController implementation).
//
// After each successful solve the controller stores the plan's inputs (remember_row for
// k = 0..N-1, then mark_valid); after a failure, fallback() writes the plan's next input (one
// sample further along it per consecutive failure, the last input once the plan runs out), or the
// reference us when there is no plan, clipped to the input bounds and to the rate bounds around
// u_prev (fallback_input in mpc_controller.hpp); `us` is the current input reference us_0.
//
//     detail::PlanMemory plan;
//     plan.resize(N, nu);                          // once, in the controller's constructor
//     ... solved:  for k: plan.remember_row(k, u_k);  plan.mark_valid();
//     ... failed:  plan.fallback(problem, us_0, u_prev, u);
//
// Common mistakes: call mark_valid() only after every row of a solved plan is stored; a failed
// step must not overwrite rows (the fallback walks along the old plan).
#pragma once

#include "nmpc/closed_loop/mpc_controller.hpp"

#include <algorithm>

namespace nmpc::detail {

class PlanMemory {
 public:
  void remember_row(int k, ConstVectorRef u) { plan_.row(k) = u.transpose(); }
  void resize(Index N, Index nu) {
    plan_.resize(N, nu);
    age_ = 0;
    valid_ = false;
  }
  void mark_valid() {
    age_ = 0;
    valid_ = true;
  }
  /// Fallback input after a failure (`us` when there is no plan), clipped to the input and rate bounds.
  void fallback(const OcpProblem& problem, ConstVectorRef us, ConstVectorRef u_prev, VectorRef u) {
    ++age_;
    if (valid_ && plan_.rows() > 0)
      next_ = plan_.row(std::min<Index>(age_, plan_.rows() - 1)).transpose();
    else
      next_.resize(0);
    fallback_input(problem, us, next_, u_prev, u);
  }

 private:
  Matrix plan_;
  Vector next_;
  Index age_ = 0;
  bool valid_ = false;
};

}  // namespace nmpc::detail
