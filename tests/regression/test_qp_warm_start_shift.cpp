// Successive linearization with our QP warm-started from the previous plan shifted one stage
// (ControllerOptions::qp_warm_start_shift, the default since session 12) against the unshifted
// warm start: the same closed loops on both paper scenarios, and the QP iterations of each,
// printed for the record (docs/qp_kernels.md has them for 13 plants).
#include "support/closed_loop_runs.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <numeric>

namespace nmpc {
namespace {

ClosedLoopLog run_sl(Scenario s, bool shift) {
  s.controller.qp_warm_start = true;
  s.controller.qp_warm_start_shift = shift;
  return test::run_closed_loop(s, Method::SuccessiveLinearization, SolverKind::Qp, s.controller.initial_guess);
}

TEST(QpWarmStartShift, SameClosedLoopsAndIterationsReported) {
  for (const char* file : {"vdp.toml", "cstr.toml"}) {
    for (LinearizationUpdate update : {LinearizationUpdate::Full, LinearizationUpdate::Shift}) {
      Scenario s = test::load_example(file);
      s.controller.successive_linearization.update = update;
      const ClosedLoopLog plain = run_sl(s, false), shifted = run_sl(s, true);
      for (const std::string& st : shifted.status) EXPECT_EQ(st, "ok") << file;
      EXPECT_LT(test::scaled_difference(plain.U, shifted.U), 1e-6) << file;
      EXPECT_LT(test::scaled_difference(plain.X, shifted.X), 1e-6) << file;
      const auto mean = [](const std::vector<int>& v) {
        return static_cast<double>(std::accumulate(v.begin(), v.end(), 0L)) / static_cast<double>(v.size());
      };
      std::printf("[ shift   ] %s update %s: mean QP iterations per step, warm %.2f, shifted warm %.2f\n",
                  file, to_string(update), mean(plain.iterations), mean(shifted.iterations));
    }
  }
}

}  // namespace
}  // namespace nmpc
