#include "nmpc/closed_loop/mpc_controller.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace nmpc {

Method parse_method(const std::string& word) {
  if (word == "multiple-shooting" || word == "ms") return Method::MultipleShooting;
  if (word == "collocation" || word == "dc") return Method::Collocation;
  if (word == "successive-linearization" || word == "sl") return Method::SuccessiveLinearization;
  throw SetupError("unknown method '" + word +
                   "' (methods: multiple-shooting (ms), collocation (dc), successive-linearization (sl))");
}

const char* to_string(Method method) {
  switch (method) {
    case Method::MultipleShooting: return "multiple-shooting";
    case Method::Collocation: return "collocation";
    case Method::SuccessiveLinearization: return "successive-linearization";
  }
  return "multiple-shooting";
}

SolverKind parse_solver(const std::string& word) {
  if (word == "ipopt") return SolverKind::Ipopt;
  if (word == "sqp") return SolverKind::Sqp;
  if (word == "qp") return SolverKind::Qp;
  throw SetupError("unknown solver '" + word + "' (solvers: ipopt, sqp, qp)");
}

const char* to_string(SolverKind solver) {
  switch (solver) {
    case SolverKind::Ipopt: return "ipopt";
    case SolverKind::Sqp: return "sqp";
    case SolverKind::Qp: return "qp";
  }
  return "ipopt";
}

void fallback_input(const OcpProblem& problem, const Vector& plan_next, ConstVectorRef u_prev, VectorRef u) {
  const bool usable = plan_next.size() == u.size() && plan_next.allFinite();
  for (Index i = 0; i < u.size(); ++i) {
    double v = usable ? plan_next[i] : problem.us[i];
    double lo = problem.u_min[i], hi = problem.u_max[i];
    if (std::isfinite(u_prev[i])) {
      // Honour the rate bounds where they are compatible with the input bounds.
      const double rlo = std::max(lo, u_prev[i] + problem.du_min[i]);
      const double rhi = std::min(hi, u_prev[i] + problem.du_max[i]);
      if (rlo <= rhi) {
        lo = rlo;
        hi = rhi;
      }
    }
    v = std::clamp(v, lo, hi);
    if (!std::isfinite(v)) v = std::isfinite(lo) ? lo : (std::isfinite(hi) ? hi : 0.0);
    u[i] = v;
  }
}

namespace {

// A transcription (multiple shooting or collocation) solved by IPOPT.
class NlpIpoptController final : public MpcController {
 public:
  NlpIpoptController(std::unique_ptr<Transcription> transcription, const ControllerOptions& options)
      : nlp_(std::move(transcription)), options_(options), ipopt_(options.ipopt) {}

  ControlStep step(ConstVectorRef x, ConstVectorRef u_prev, VectorRef u) override {
    const auto start = std::chrono::steady_clock::now();
    ControlStep out;
    nlp_->set_initial_state(x, u_prev);
    nlp_->initial_guess(options_.initial_guess, have_solution_ ? &result_.w : nullptr, w0_);
    ipopt_.solve(*nlp_, w0_, result_);
    out.status = result_.status;
    out.iterations = result_.iterations;
    const bool usable = result_.status == SolveStatus::Solved && result_.w.size() == nlp_->num_variables() &&
                        result_.w.allFinite();
    if (usable) {
      u = nlp_->control(result_.w, 0);
      // Guard against a solution that sits a hair outside the bounds (IPOPT's interior tolerance).
      const OcpProblem& p = nlp_->problem();
      u = u.cwiseMax(p.u_min).cwiseMin(p.u_max);
      have_solution_ = true;
      prediction(last_X_, last_plan_);
      plan_age_ = 0;
      out.status_word = "ok";
    } else {
      // The last good plan, moved on by one sample per step since it was computed.
      ++plan_age_;
      if (last_plan_.rows() > 0)
        plan_next_ = last_plan_.row(std::min<Index>(plan_age_, last_plan_.rows() - 1)).transpose();
      else
        plan_next_.resize(0);
      fallback_input(nlp_->problem(), plan_next_, u_prev, u);
      have_solution_ = false;  // an invalid iterate is not a warm start
      out.fallback = true;
      out.status_word = to_string(result_.status == SolveStatus::Solved ? SolveStatus::EvaluationFailed
                                                                        : result_.status);
    }
    out.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return out;
  }

  const char* method_name() const override { return nlp_->method_name(); }
  const char* solver_name() const override { return "ipopt"; }

  void prediction(Matrix& X, Matrix& U) const override {
    if (!have_solution_) {
      X.resize(0, 0);
      U.resize(0, 0);
      return;
    }
    const int N = nlp_->horizon();
    X.resize(N + 1, nlp_->nx());
    U.resize(N, nlp_->nu());
    for (int k = 0; k <= N; ++k) X.row(k) = nlp_->state(result_.w, k).transpose();
    for (int k = 0; k < N; ++k) U.row(k) = nlp_->control(result_.w, k).transpose();
  }

 private:
  std::unique_ptr<Transcription> nlp_;
  ControllerOptions options_;
  IpoptSolver ipopt_;
  NlpResult result_;
  Vector w0_, plan_next_;
  Matrix last_X_, last_plan_;  ///< the last successful prediction
  Index plan_age_ = 0;
  bool have_solution_ = false;
};

}  // namespace

std::unique_ptr<MpcController> make_controller(const OcpProblem& problem, const ControllerOptions& options) {
  if (options.method == Method::SuccessiveLinearization)
    throw SetupError("method successive-linearization is not available in this build yet");
  if (options.solver != SolverKind::Ipopt)
    throw SetupError(std::string("solver ") + to_string(options.solver) + " is not available for method " +
                     to_string(options.method) + " (use ipopt)");
  std::unique_ptr<Transcription> nlp;
  if (options.method == Method::MultipleShooting)
    nlp = std::make_unique<MultipleShooting>(problem, options.multiple_shooting);
  else
    nlp = std::make_unique<DirectCollocation>(problem, options.collocation);
  return std::make_unique<NlpIpoptController>(std::move(nlp), options);
}

}  // namespace nmpc
