// The `rollout` initial guess (Transcription::initial_guess): the reference inputs clipped to the
// input and rate bounds, simulated from x_0 by the method's integrator, the states clipped to
// their bounds. Its point is that the dynamics hold, so the truth here is the method's own
// defects (zero for multiple shooting, the collocation error for collocation), the bounds, and an
// integrator run independently of the transcription.
#include "nmpc/scenario/scenario.hpp"
#include "nmpc/transcribe/direct_collocation.hpp"
#include "nmpc/transcribe/multiple_shooting.hpp"
#include "support/no_alloc_guard.hpp"
#include "support/vdp_problem.hpp"

#include <gtest/gtest.h>

#include <string>

namespace nmpc {
namespace {

OcpProblem vdp(int N) {
  OcpProblem p = test::vdp_problem(N);
  p.us = Vector::Constant(1, 2.0);  // above u_max: the rollout holds u_max
  p.xs = Vector::Constant(2, 3.0);
  return p;
}

// The largest |row| of every interval's dynamics rows at w.
double largest_defect(Transcription& t, const Vector& w, int dynamics_rows) {
  Vector g(t.num_constraints());
  EXPECT_TRUE(t.eval_constraints(w, g));
  const Index per_interval = (t.num_constraints() - static_cast<Index>(t.terminal_rows().size())) / t.problem().N;
  double worst = 0.0;
  for (int k = 0; k < t.problem().N; ++k)
    worst = std::max(worst, g.segment(k * per_interval, dynamics_rows).cwiseAbs().maxCoeff());
  return worst;
}

TEST(RolloutGuess, MultipleShootingDefectsAreZeroAndTheInputsAreClipped) {
  const OcpProblem p = vdp(8);
  MultipleShooting ms(p, {.rk4_steps = 2});
  const Vector x0 = (Vector(2) << 0.5, -0.2).finished();
  ms.set_initial_state(x0, Vector::Zero(1));
  Vector w;
  ms.initial_guess(InitialGuess::Rollout, nullptr, w);
  EXPECT_EQ(ms.state(w, 0), x0);
  for (int k = 0; k < p.N; ++k) EXPECT_EQ(ms.control(w, k)[0], 1.0) << k;
  EXPECT_LT(largest_defect(ms, w, 2), 1e-14);
  // The reference guess violates the dynamics by the distance to xs: what the rollout avoids.
  Vector reference;
  ms.initial_guess(InitialGuess::Reference, nullptr, reference);
  EXPECT_GT(largest_defect(ms, reference, 2), 1.0);
  // x_N against a finer RK4 run outside the transcription (400 steps over the horizon).
  Vector x = x0, next(2);
  ASSERT_TRUE(p.model->rk4(x, Vector::Constant(1, 1.0), p.Ts * p.N, 400, next));
  EXPECT_LT((ms.state(w, p.N) - next).cwiseAbs().maxCoeff(), 1e-4);
  // Once sized, the guess allocates nothing (it is built in every step of a `rollout` scenario).
  test::NoAllocGuard guard;
  ms.initial_guess(InitialGuess::Rollout, nullptr, w);
  const auto allocations = guard.allocations();
  EXPECT_EQ(allocations, 0);
}

TEST(RolloutGuess, CollocationPointsSitOnTheTrajectory) {
  const OcpProblem p = vdp(6);
  for (const CollocationPoints points : {CollocationPoints::Legendre, CollocationPoints::Radau}) {
    SCOPED_TRACE(to_string(points));
    DirectCollocation dc(p, {.degree = 3, .points = points});
    dc.set_initial_state(Vector::Constant(2, 0.4), Vector::Zero(1));
    Vector w, reference;
    dc.initial_guess(InitialGuess::Rollout, nullptr, w);
    dc.initial_guess(InitialGuess::Reference, nullptr, reference);
    // The collocation equations hold to the scheme's and RK4's error (h = 0.25; measured 1.2e-3
    // Legendre, 1.4e-3 Radau); the reference guess misses them by the distance to xs.
    const double rollout = largest_defect(dc, w, 4 * 2);
    EXPECT_LT(rollout, 5e-3);
    EXPECT_GT(largest_defect(dc, reference, 4 * 2), 100.0 * rollout);
  }
}

TEST(RolloutGuess, InputsFollowTheRateWindowAndStatesTheirBounds) {
  OcpProblem p = vdp(12);
  p.du_min = Vector::Constant(1, -0.1);
  p.du_max = Vector::Constant(1, 0.1);
  p.x_max = Vector::Constant(2, 0.6);
  MultipleShooting ms(p, {});
  ms.set_initial_state(Vector::Constant(2, 0.5), Vector::Constant(1, 0.25));
  Vector w;
  ms.initial_guess(InitialGuess::Rollout, nullptr, w);
  // From u_prev = 0.25 the input climbs 0.1 per stage to u_max = 1.
  for (int k = 0; k < p.N; ++k) EXPECT_NEAR(ms.control(w, k)[0], std::min(1.0, 0.25 + 0.1 * (k + 1)), 1e-15) << k;
  for (int k = 0; k <= p.N; ++k) EXPECT_LE(ms.state(w, k).maxCoeff(), 0.6) << k;
  EXPECT_EQ(ms.state(w, p.N).maxCoeff(), 0.6);  // the bound is reached: the clip acted
}

TEST(RolloutGuess, ADivergingRolloutHoldsItsLastFiniteState) {
  // x' = x^2 from x = 1 escapes at t = 1: RK4 over Ts = 1 overflows within a few intervals.
  const Scenario s = parse_scenario(R"(
name = "escape"
Ts = 1.0
N = 12
steps = 1
x0 = [1.0]
[model]
states = ["x"]
controls = ["u"]
[model.ode]
x = "x^2 + u"
[cost]
Q = [1.0]
R = [1.0]
)",
                                    "escape.toml");
  for (const bool collocation : {false, true}) {
    std::unique_ptr<Transcription> t;
    if (collocation) t = std::make_unique<DirectCollocation>(s.problem, DirectCollocationOptions{});
    else t = std::make_unique<MultipleShooting>(s.problem, MultipleShootingOptions{});
    t->set_initial_state(s.x0, Vector::Zero(1));
    Vector w;
    t->initial_guess(InitialGuess::Rollout, nullptr, w);
    EXPECT_TRUE(w.allFinite()) << t->method_name();
    // It grew (x_1 > x_0), then overflowed and held: the last intervals repeat their state.
    EXPECT_GT(t->state(w, 1)[0], 1.0) << t->method_name();
    EXPECT_EQ(t->state(w, s.problem.N), t->state(w, s.problem.N - 1)) << t->method_name();
  }
}

}  // namespace
}  // namespace nmpc
