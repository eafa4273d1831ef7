// SqpOptions::trial_derivatives: the filter line search's full step evaluates the derivatives with
// the values. The closed loops must be the same bits with it on and off (the Jacobian pass's values
// are the value pass's, and a refused full step gets the current point's Jacobians back before the
// corrections and the shorter steps), with fewer model passes where full steps are accepted.
#include "nmpc/closed_loop/closed_loop_simulator.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cstdio>
#include <memory>
#include <string>

namespace nmpc {
namespace {

// Counts the model's value passes (rk4 for multiple shooting, eval for collocation) and its
// derivative passes (rk4_jacobian, jacobian); everything goes to the wrapped model.
class CountingModel final : public Model {
 public:
  struct Counts {
    std::atomic<long> values{0}, derivatives{0};
  };
  CountingModel(std::shared_ptr<const Model> inner, std::shared_ptr<Counts> count)
      : Model(inner->info()), inner_(std::move(inner)), count_(std::move(count)) {}
  int nx() const override { return inner_->nx(); }
  int nu() const override { return inner_->nu(); }
  bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef y) const override {
    ++count_->values;
    return inner_->eval(x, u, y);
  }
  bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef y, MatrixRef J) const override {
    ++count_->derivatives;
    return inner_->jacobian(x, u, y, J);
  }
  bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef l, MatrixRef H) const override {
    return inner_->hessian(x, u, l, H);
  }
  bool rk4(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef y) const override {
    ++count_->values;
    return inner_->rk4(x, u, h, M, y);
  }
  bool rk4_jacobian(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef y, MatrixRef J) const override {
    ++count_->derivatives;
    return inner_->rk4_jacobian(x, u, h, M, y, J);
  }
  bool rk4_hessian(ConstVectorRef x, ConstVectorRef u, double h, int M, ConstVectorRef l, MatrixRef H) const override {
    return inner_->rk4_hessian(x, u, h, M, l, H);
  }
  std::unique_ptr<Model> clone() const override { return std::make_unique<CountingModel>(inner_, count_); }

 private:
  std::shared_ptr<const Model> inner_;
  std::shared_ptr<Counts> count_;
};

struct CountedLoop {
  ClosedLoopLog log;
  long value_passes = 0, derivative_passes = 0;
};

CountedLoop run(const Scenario& s, Method method, bool trial_derivatives) {
  auto count = std::make_shared<CountingModel::Counts>();
  OcpProblem problem = s.problem;
  problem.model = std::make_shared<CountingModel>(s.problem.model, count);
  ControllerOptions options = s.controller;
  options.method = method;
  options.solver = SolverKind::Sqp;
  options.sqp.trial_derivatives = trial_derivatives;
  auto controller = make_controller(problem, options);
  CvodesIntegrator plant(s.plant_or_model(), s.plant);
  CountedLoop out;
  out.log = simulate_closed_loop(problem, *controller, plant, s.x0, s.steps, s.disturbance);
  out.value_passes = count->values.load();
  out.derivative_passes = count->derivatives.load();
  return out;
}

bool same_bits(const Matrix& a, const Matrix& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() && (a.array() == b.array()).all();
}

TEST(TrialDerivatives, TheClosedLoopsAreTheSameBitsWithFewerModelPasses) {
  const std::string root = NMPC_SOURCE_DIR;
  struct Case {
    const char* file;
    int steps;
    bool fewer;  // full steps accepted nearly throughout: fewer passes in all must show
  };
  // The cart-pole's swing-up and VdP take full steps; the inclined rail's swing-up refuses some
  // (backtracking, corrections, the watchdog) and the ball rolling off the beam fails its steps.
  const Case cases[] = {{"/examples/cartpole.toml", 40, true},
                        {"/examples/vdp.toml", 40, true},
                        {"/tests/data/hard_closed_loops/incline_pendulum_swing_up.toml", 40, false},
                        {"/tests/data/hard_closed_loops/ball_beam_rolling_off.toml", 15, false}};
  long passes_on = 0, passes_off = 0;  // value and derivative passes, every loop
  for (const Case& c : cases) {
    Scenario s = load_scenario(root + c.file);
    s.steps = c.steps;
    for (Method method : {Method::MultipleShooting, Method::Collocation}) {
      const CountedLoop on = run(s, method, true);
      const CountedLoop off = run(s, method, false);
      const std::string what = std::string(c.file) + " " + to_string(method);
      ASSERT_EQ(on.log.steps(), off.log.steps()) << what;
      EXPECT_TRUE(same_bits(on.log.X, off.log.X)) << what;
      EXPECT_TRUE(same_bits(on.log.U, off.log.U)) << what;
      EXPECT_EQ(on.log.iterations, off.log.iterations) << what;
      EXPECT_EQ(on.log.status, off.log.status) << what;
      // Every full step tried after a full one is valued by its derivative pass; a refused one
      // costs a derivative pass more (the current point's again).
      EXPECT_LT(on.value_passes, off.value_passes) << what;
      const long all_on = on.value_passes + on.derivative_passes, all_off = off.value_passes + off.derivative_passes;
      if (c.fewer) {
        EXPECT_LT(all_on, all_off) << what;
      }
      passes_on += all_on;
      passes_off += all_off;
      std::printf("%s: value / derivative passes %ld / %ld with trial derivatives, %ld / %ld without\n",
                  what.c_str(), on.value_passes, on.derivative_passes, off.value_passes, off.derivative_passes);
    }
  }
  EXPECT_LT(passes_on, passes_off);
}

}  // namespace
}  // namespace nmpc
