#include "nmpc/ocp/ocp_problem.hpp"

#include <Eigen/Eigenvalues>

#include <cmath>
#include <string>

namespace nmpc {
namespace {

void default_bounds(Vector& lo, Vector& hi, int n) {
  if (lo.size() == 0) lo = Vector::Constant(n, -kInf);
  if (hi.size() == 0) hi = Vector::Constant(n, kInf);
}

void check_size(const Vector& v, int n, const char* name) {
  if (v.size() != n)
    throw SetupError(std::string(name) + ": expected " + std::to_string(n) + " entries, got " +
                     std::to_string(v.size()));
}

void check_no_nan(const Vector& v, const char* name) {
  for (Index i = 0; i < v.size(); ++i)
    if (std::isnan(v[i])) throw SetupError(std::string(name) + ": entry " + std::to_string(i + 1) + " is NaN");
}

void check_bounds(const Vector& lo, const Vector& hi, int n, const char* lo_name, const char* hi_name) {
  check_size(lo, n, lo_name);
  check_size(hi, n, hi_name);
  check_no_nan(lo, lo_name);
  check_no_nan(hi, hi_name);
  for (int i = 0; i < n; ++i)
    if (lo[i] > hi[i])
      throw SetupError(std::string(lo_name) + "[" + std::to_string(i + 1) + "] = " + std::to_string(lo[i]) +
                       " exceeds " + hi_name + "[" + std::to_string(i + 1) + "] = " + std::to_string(hi[i]));
}

void check_weight(const Matrix& W, int n, const char* name, bool definite) {
  if (W.rows() != n || W.cols() != n)
    throw SetupError(std::string(name) + ": expected a " + std::to_string(n) + "x" + std::to_string(n) +
                     " matrix, got " + std::to_string(W.rows()) + "x" + std::to_string(W.cols()));
  if (!W.allFinite()) throw SetupError(std::string(name) + ": entries must be finite");
  if ((W - W.transpose()).cwiseAbs().maxCoeff() > 1e-12 * (1.0 + W.cwiseAbs().maxCoeff()))
    throw SetupError(std::string(name) + ": must be symmetric");
  const double min_eig = Eigen::SelfAdjointEigenSolver<Matrix>(W).eigenvalues().minCoeff();
  const double scale = W.cwiseAbs().maxCoeff();
  if (definite ? !(min_eig > 1e-14 * scale) || scale == 0.0 : min_eig < -1e-12 * scale)
    throw SetupError(std::string(name) + (definite ? ": must be positive definite" : ": must be positive semidefinite"));
}

void check_constraints(const NonlinearConstraints& c, int nx, int nu, const char* kind) {
  if (!c.function) return;
  const std::string k = kind;
  const int n = c.function->ny();
  if (c.function->nx() != nx || c.function->nu() != nu)
    throw SetupError(k + " constraints: the function is of " + std::to_string(c.function->nx()) + " states and " +
                     std::to_string(c.function->nu()) + " inputs, the model of " + std::to_string(nx) + " and " +
                     std::to_string(nu));
  if (n <= 0) throw SetupError(k + " constraints: the function has no outputs");
  check_bounds(c.lower, c.upper, n, (k + " constraints: lower").c_str(), (k + " constraints: upper").c_str());
  if (!c.soft.empty() && static_cast<int>(c.soft.size()) != n)
    throw SetupError(k + " constraints: soft: expected " + std::to_string(n) + " entries, got " +
                     std::to_string(c.soft.size()));
  if (!c.names.empty() && static_cast<int>(c.names.size()) != n)
    throw SetupError(k + " constraints: names: expected " + std::to_string(n) + " entries, got " +
                     std::to_string(c.names.size()));
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(c.lower[i]) && !std::isfinite(c.upper[i]))
      throw SetupError(k + " constraint " + c.name(i) + ": needs a finite lower or upper bound");
}

}  // namespace

int NonlinearConstraints::soft_count() const {
  int n = 0;
  for (int i = 0; i < size(); ++i) n += is_soft(i) ? 1 : 0;
  return n;
}

std::vector<NonlinearRow> NonlinearConstraints::rows(int first_slack) const {
  std::vector<NonlinearRow> out;
  int slack = first_slack;
  for (int i = 0; i < size(); ++i) {
    if (!is_soft(i)) {
      out.push_back({i, -1, 0.0});
      continue;
    }
    if (std::isfinite(lower[i])) out.push_back({i, slack, +1.0});
    if (std::isfinite(upper[i])) out.push_back({i, slack, -1.0});
    ++slack;
  }
  return out;
}

std::vector<bool> NonlinearConstraints::depends_on_input() const {
  std::vector<bool> out;
  for (int i = 0; i < size(); ++i) out.push_back(function->depends_on_input(i));
  return out;
}

std::string NonlinearConstraints::name(int row) const {
  return names.empty() ? "h" + std::to_string(row + 1) : names[static_cast<std::size_t>(row)];
}

void OcpProblem::fill_defaults() {
  const int n = nx(), m = nu();
  default_bounds(x_min, x_max, n);
  default_bounds(u_min, u_max, m);
  default_bounds(du_min, du_max, m);
  if (xs.size() == 0) xs = Vector::Zero(n);
  if (us.size() == 0) us = Vector::Zero(m);
  if (QN.size() == 0) QN = Q;
}

void OcpProblem::validate() const {
  if (!model) throw SetupError("model: not set");
  if (N <= 0) throw SetupError("N: must be a positive integer, got " + std::to_string(N));
  if (!(Ts > 0.0) || !std::isfinite(Ts)) throw SetupError("Ts: must be a positive finite number");
  const int n = nx(), m = nu();
  check_weight(Q, n, "Q", false);
  check_weight(R, m, "R", true);
  check_weight(QN, n, "QN", false);
  check_size(xs, n, "xs");
  check_size(us, m, "us");
  if (!xs.allFinite()) throw SetupError("xs: entries must be finite");
  if (!us.allFinite()) throw SetupError("us: entries must be finite");
  if (!reference.empty() && (reference.nx() != n || reference.nu() != m))
    throw SetupError("reference: rows of " + std::to_string(reference.nx()) + " states and " +
                     std::to_string(reference.nu()) + " inputs, expected " + std::to_string(n) + " and " +
                     std::to_string(m));
  check_bounds(x_min, x_max, n, "x_min", "x_max");
  check_bounds(u_min, u_max, m, "u_min", "u_max");
  check_bounds(du_min, du_max, m, "du_min", "du_max");
  check_constraints(path, n, m, "path");
  check_constraints(terminal, n, m, "terminal");
  if (has_soft_rows()) {
    if (!(soft_l1 >= 0.0) || !std::isfinite(soft_l1)) throw SetupError("soft_l1: must be a finite number >= 0");
    if (!(soft_l2 >= 0.0) || !std::isfinite(soft_l2)) throw SetupError("soft_l2: must be a finite number >= 0");
    if (soft_l1 + soft_l2 == 0.0) throw SetupError("soft_l1, soft_l2: at least one penalty must be positive");
  }
}

std::vector<int> OcpProblem::bounded_states() const {
  std::vector<int> out;
  for (Index i = 0; i < x_min.size(); ++i)
    if (std::isfinite(x_min[i]) || std::isfinite(x_max[i])) out.push_back(static_cast<int>(i));
  return out;
}

bool OcpProblem::has_rate_bounds() const {
  for (Index i = 0; i < du_min.size(); ++i)
    if (std::isfinite(du_min[i]) || std::isfinite(du_max[i])) return true;
  return false;
}

double OcpProblem::stage_cost(ConstVectorRef x, ConstVectorRef u) const {
  const Vector dx = x - xs, du = u - us;
  return dx.dot(Q * dx) + du.dot(R * du);
}

double OcpProblem::stage_cost(ConstVectorRef x, ConstVectorRef u, ConstVectorRef x_ref, ConstVectorRef u_ref) const {
  const Vector dx = x - x_ref, du = u - u_ref;
  return dx.dot(Q * dx) + du.dot(R * du);
}

void OcpProblem::reference_preview(double t, Matrix& Xs, Matrix& Us) const {
  if (!reference.empty()) {
    reference.preview(t, Ts, N, Xs, Us);
    return;
  }
  if (Xs.rows() != N + 1 || Xs.cols() != nx()) Xs.resize(N + 1, nx());
  if (Us.rows() != N || Us.cols() != nu()) Us.resize(N, nu());
  Xs.rowwise() = xs.transpose();
  Us.rowwise() = us.transpose();
}

double OcpProblem::terminal_cost(ConstVectorRef x) const {
  const Vector dx = x - xs;
  return dx.dot(QN * dx);
}

}  // namespace nmpc
