#include "nmpc/ocp/scaling.hpp"

#include <cmath>

namespace nmpc {

namespace {

// The unscaled point of a scaled one lives on the stack: models up to this many states and inputs.
constexpr int kMaxScaled = 64;
using SmallVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxScaled, 1>;

void check_scales(const Vector& s, int n, const char* name) {
  if (s.size() != n)
    throw SetupError(std::string("scaling.") + name + ": expected " + std::to_string(n) + " entries, got " +
                     std::to_string(s.size()));
  for (Index i = 0; i < n; ++i)
    if (!(std::isfinite(s[i]) && s[i] > 0.0))
      throw SetupError(std::string("scaling.") + name + "[" + std::to_string(i + 1) + "]: must be positive and finite");
}

double typical(double reference, double lo, double hi) {
  if (reference != 0.0) return std::abs(reference);
  if (std::isfinite(lo) && std::isfinite(hi) && hi > lo) return 0.5 * (hi - lo);
  double m = 0.0;
  if (std::isfinite(lo)) m = std::max(m, std::abs(lo));
  if (std::isfinite(hi)) m = std::max(m, std::abs(hi));
  return m > 0.0 ? m : 1.0;
}

// J <- diag(1 / rows) J diag(cols) (rows: empty for none).
void scale_jacobian(MatrixRef J, const Vector* rows, const Vector& sx, const Vector& su) {
  const Index nx = sx.size();
  for (Index c = 0; c < J.cols(); ++c) {
    const double s = c < nx ? sx[c] : su[c - nx];
    for (Index r = 0; r < J.rows(); ++r) J(r, c) *= rows != nullptr ? s / (*rows)[r] : s;
  }
}

// H <- diag(s) H diag(s), s = (sx, su).
void scale_hessian(MatrixRef H, const Vector& sx, const Vector& su) {
  const Index nx = sx.size();
  for (Index b = 0; b < H.cols(); ++b) {
    const double sb = b < nx ? sx[b] : su[b - nx];
    for (Index a = 0; a < H.rows(); ++a) H(a, b) *= sb * (a < nx ? sx[a] : su[a - nx]);
  }
}

}  // namespace

ScalingMode parse_scaling_mode(const std::string& word) {
  if (word == "none") return ScalingMode::None;
  if (word == "auto") return ScalingMode::Automatic;
  if (word == "given") return ScalingMode::Given;
  throw SetupError("scaling mode must be \"none\", \"auto\" or \"given\", got \"" + word + "\"");
}

const char* to_string(ScalingMode mode) {
  switch (mode) {
    case ScalingMode::None: return "none";
    case ScalingMode::Automatic: return "auto";
    case ScalingMode::Given: return "given";
  }
  return "none";
}

void scaling_factors(const OcpProblem& problem, const ScalingOptions& options, Vector& sx, Vector& su) {
  const int nx = problem.nx(), nu = problem.nu();
  if (options.mode == ScalingMode::Given) {
    check_scales(options.x, nx, "x");
    check_scales(options.u, nu, "u");
    sx = options.x;
    su = options.u;
    return;
  }
  sx = Vector::Ones(nx);
  su = Vector::Ones(nu);
  if (options.mode == ScalingMode::None) return;
  for (int i = 0; i < nx; ++i) sx[i] = typical(problem.xs[i], problem.x_min[i], problem.x_max[i]);
  for (int i = 0; i < nu; ++i) su[i] = typical(problem.us[i], problem.u_min[i], problem.u_max[i]);
}

OcpProblem scale_problem(const OcpProblem& problem, const Vector& sx, const Vector& su) {
  OcpProblem p = problem;
  p.fill_defaults();
  check_scales(sx, p.nx(), "x");
  check_scales(su, p.nu(), "u");
  // The soft bounds' penalties are per unit of the state: in scaled units they would weigh each
  // state's slack by its scale, another problem. Refused rather than changed silently.
  if (p.soft_state_bounds && (sx.array() != 1.0).any())
    throw SetupError("scaling: not available with soft_state_bounds (their penalties are per unit of each state)");
  p.model = std::make_shared<ScaledModel>(problem.model, sx, su);
  p.Q = sx.asDiagonal() * p.Q * sx.asDiagonal();
  p.QN = sx.asDiagonal() * p.QN * sx.asDiagonal();
  p.R = su.asDiagonal() * p.R * su.asDiagonal();
  p.xs = p.xs.cwiseQuotient(sx);
  p.us = p.us.cwiseQuotient(su);
  p.x_min = p.x_min.cwiseQuotient(sx);
  p.x_max = p.x_max.cwiseQuotient(sx);
  p.u_min = p.u_min.cwiseQuotient(su);
  p.u_max = p.u_max.cwiseQuotient(su);
  p.du_min = p.du_min.cwiseQuotient(su);
  p.du_max = p.du_max.cwiseQuotient(su);
  if (p.path.function) p.path.function = std::make_shared<ScaledStageFunction>(problem.path.function, sx, su);
  if (p.terminal.function)
    p.terminal.function = std::make_shared<ScaledStageFunction>(problem.terminal.function, sx, su);
  p.reference = ReferenceSchedule();
  p.validate();
  return p;
}

ScaledModel::ScaledModel(std::shared_ptr<const Model> base, Vector sx, Vector su)
    : Model(base ? base->info() : ModelInfo{}), base_(std::move(base)), sx_(std::move(sx)), su_(std::move(su)) {
  if (!base_) throw SetupError("ScaledModel: no model");
  if (base_->nx() + base_->nu() > kMaxScaled)
    throw SetupError("scaling: models of at most " + std::to_string(kMaxScaled) + " states and inputs");
  check_scales(sx_, base_->nx(), "x");
  check_scales(su_, base_->nu(), "u");
  info_.name += " (scaled)";
}

bool ScaledModel::eval(ConstVectorRef x, ConstVectorRef u, VectorRef xdot) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  const bool ok = base_->eval(xb, ub, xdot);
  xdot.array() /= sx_.array();
  return ok;
}

bool ScaledModel::jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef xdot, MatrixRef J) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  const bool ok = base_->jacobian(xb, ub, xdot, J);
  xdot.array() /= sx_.array();
  scale_jacobian(J, &sx_, sx_, su_);
  return ok;
}

bool ScaledModel::hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_), lb = lambda.cwiseQuotient(sx_);
  const bool ok = base_->hessian(xb, ub, lb, H);
  scale_hessian(H, sx_, su_);
  return ok;
}

// RK4 commutes with the diagonal change of variables: Phi~ = Phi(sx x~, su u~) / sx exactly.
bool ScaledModel::rk4(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  const bool ok = base_->rk4(xb, ub, h, M, x_next);
  x_next.array() /= sx_.array();
  return ok;
}

bool ScaledModel::rk4_jacobian(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next,
                               MatrixRef J) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  const bool ok = base_->rk4_jacobian(xb, ub, h, M, x_next, J);
  x_next.array() /= sx_.array();
  scale_jacobian(J, &sx_, sx_, su_);
  return ok;
}

bool ScaledModel::rk4_hessian(ConstVectorRef x, ConstVectorRef u, double h, int M, ConstVectorRef lambda,
                              MatrixRef H) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_), lb = lambda.cwiseQuotient(sx_);
  const bool ok = base_->rk4_hessian(xb, ub, h, M, lb, H);
  scale_hessian(H, sx_, su_);
  return ok;
}

ScaledStageFunction::ScaledStageFunction(std::shared_ptr<const StageFunction> base, Vector sx, Vector su)
    : base_(std::move(base)), sx_(std::move(sx)), su_(std::move(su)) {
  if (!base_) throw SetupError("ScaledStageFunction: no function");
  if (base_->nx() + base_->nu() > kMaxScaled)
    throw SetupError("scaling: functions of at most " + std::to_string(kMaxScaled) + " states and inputs");
  check_scales(sx_, base_->nx(), "x");
  check_scales(su_, base_->nu(), "u");
}

bool ScaledStageFunction::eval(ConstVectorRef x, ConstVectorRef u, VectorRef y) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  return base_->eval(xb, ub, y);
}

bool ScaledStageFunction::jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef y, MatrixRef J) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  const bool ok = base_->jacobian(xb, ub, y, J);
  scale_jacobian(J, nullptr, sx_, su_);
  return ok;
}

bool ScaledStageFunction::hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const {
  const SmallVector xb = x.cwiseProduct(sx_), ub = u.cwiseProduct(su_);
  const bool ok = base_->hessian(xb, ub, lambda, H);
  scale_hessian(H, sx_, su_);
  return ok;
}

}  // namespace nmpc
