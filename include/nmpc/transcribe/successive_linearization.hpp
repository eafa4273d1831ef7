// SuccessiveLinearization: the paper's third method (section 3.3). At every MPC step the model is
// linearized along a trajectory, each stage is discretized exactly (zero-order hold, see
// zoh_discretization.hpp) into an affine LTV model  x_{k+1} = Ad_k x_k + Bd_k u_k + fd_k,  and the
// MPC problem becomes one OCP-structured QP (qp/ocp_qp.hpp).
//
// Linearization points, as the authors' code chooses them (SPEC.md):
//   - the first QP: every stage at (x0, us_0) (us_0: stage 0's input reference, us when it is constant);
//   - afterwards stage k at the last solution's (x*_k, u*_k) (same index), or, as an option,
//     at the time-shifted (x*_{k+1}, u*_{k+1}) (the last stage at (x*_N, u*_{N-1}));
//   - update Full relinearizes every stage after every solve; update Shift does so after the
//     first solve only, then moves the stages' matrices up by one and relinearizes the last one.
// Rate bounds make the QP's state [x_k; u_{k-1}] (so that u_k - u_{k-1} is a stagewise constraint);
// without rate bounds the QP's state is x_k. Soft state bounds (OcpProblem::soft_state_bounds) add
// one slack input per bounded state at stages 1..N, with two general rows each. Path and
// terminal constraints are linearized at the dynamics' points (the terminal ones at the last
// solution's x_N) into general rows of stages 0..N-1 and N; each soft one adds a slack input.
//
//     SuccessiveLinearization sl(problem, {.update = LinearizationUpdate::Shift});
//     OcpQp qp(sl.dims());
//     sl.prepare(x, u_prev, qp);      // linearize, discretize, fill the QP
//     ... solve qp into sol ...
//     sl.accept(sol);                  // remember the trajectory for the next linearization
//
// Common mistakes: call accept() only with a solution the solver reported as solved; after a
// failure call reject(), and the next step starts again from (x, us_0) at every stage.
#pragma once

#include "nmpc/integrate/zoh_discretization.hpp"
#include "nmpc/ocp/ocp_problem.hpp"
#include "nmpc/qp/ocp_qp.hpp"

#include <string>
#include <vector>

namespace nmpc {

enum class LinearizationUpdate { Full, Shift };
enum class LinearizationPoint { SameIndex, TimeShifted };
LinearizationUpdate parse_linearization_update(const std::string& word);
LinearizationPoint parse_linearization_point(const std::string& word);
const char* to_string(LinearizationUpdate update);
const char* to_string(LinearizationPoint point);

struct SuccessiveLinearizationOptions {
  LinearizationUpdate update = LinearizationUpdate::Full;
  LinearizationPoint point = LinearizationPoint::SameIndex;
};

class SuccessiveLinearization {
 public:
  SuccessiveLinearization(const OcpProblem& problem, const SuccessiveLinearizationOptions& options);

  const OcpProblem& problem() const { return problem_; }
  const OcpQpDims& dims() const { return dims_; }
  const SuccessiveLinearizationOptions& options() const { return options_; }
  bool augmented() const { return augmented_; }

  /// Sets the reference of every stage (Xs (N+1) x nx, Us N x nu; a wrong size throws
  /// SetupError): the QP's q_k, r_k follow it, and the first linearization (and the one after a
  /// reject()) is at (x0, us_0). Allocates nothing. Default: the problem's reference at k Ts.
  void set_reference(const Matrix& Xs, const Matrix& Us);
  const Vector& reference_state(int k) const { return xs_ref_[static_cast<std::size_t>(k)]; }
  const Vector& reference_control(int k) const { return us_ref_[static_cast<std::size_t>(k)]; }

  /// Linearizes per the update rule, discretizes, and writes the step's QP into qp (sized by
  /// dims()). Returns false, leaving the QP unusable, if the model is not finite at a point.
  bool prepare(ConstVectorRef x0, ConstVectorRef u_prev, OcpQp& qp);
  /// Records a solved QP's trajectory as the next linearization's reference.
  void accept(const OcpQpSolution& solution);
  /// Forgets the trajectory: the next prepare() linearizes every stage at (x0, us).
  void reject();

  /// The model's state x_k and input u_k inside a QP solution (dropping the augmented part).
  Eigen::VectorBlock<const Vector> state(const OcpQpSolution& s, int k) const { return s.x[k].head(nx_); }
  Eigen::VectorBlock<const Vector> control(const OcpQpSolution& s, int k) const { return s.u[k].head(nu_); }
  /// Slack of the soft state bounds of x_k (k >= 1), one per bounded state; empty without them.
  Eigen::VectorBlock<const Vector> slack(const OcpQpSolution& s, int k) const {
    return s.u[k].segment(k < N_ ? nu_ : 0, k >= 1 ? ns_ : 0);
  }

  /// The stage-k discretized model of the last prepare() (for tests and reports).
  const Matrix& Ad(int k) const { return Ad_[k]; }
  const Matrix& Bd(int k) const { return Bd_[k]; }
  const Vector& fd(int k) const { return fd_[k]; }

 private:
  bool linearize(int k, ConstVectorRef xb, ConstVectorRef ub);
  void fill_stage_dynamics(int k, OcpQp& qp) const;
  /// Path rows (k < N) or terminal rows (k = N) linearized at stage k's point, from general row
  /// row0 and slack input column slack0 on.
  bool fill_nonlinear_rows(int k, int row0, int slack0, OcpQp& qp);
  int nonlinear_slacks(int k) const;
  int nonlinear_rows(int k) const;

  OcpProblem problem_;
  SuccessiveLinearizationOptions options_;
  int nx_, nu_, N_;
  bool augmented_;
  std::vector<int> soft_states_;  ///< states whose bounds are soft
  std::vector<int> boxed_states_;  ///< states with a finite bound, hard: the QP's state boxes (none when soft)
  int ns_ = 0;
  OcpQpDims dims_;
  ZohDiscretization zoh_;
  std::vector<Matrix> Ad_, Bd_;
  std::vector<Vector> fd_;
  Matrix X_star_, U_star_;  ///< last accepted trajectory: (N+1) x nx, N x nu
  bool have_solution_ = false;
  int solves_since_reset_ = 0;
  Vector xdot_, xb_, ub_;
  Matrix J_;
  // Nonlinear rows, and the point each stage was linearized at ((N+1) x nx, N x nu).
  std::vector<NonlinearRow> path_rows_, terminal_rows_;
  std::vector<bool> path_on_input_;
  Matrix X_lin_, U_lin_;
  Vector h_, u_zero_;
  Matrix h_J_;
  std::vector<Vector> xs_ref_, us_ref_;  ///< the reference per stage (N+1 states, N inputs)
};

}  // namespace nmpc
