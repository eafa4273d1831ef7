// Transcription: turns an OcpProblem into a sparse NLP with stage structure (paper, section 3).
//
// The decision vector is laid out stage by stage,
//     w = [x_0, c_0, u_0,  x_1, c_1, u_1,  ...,  x_{N-1}, c_{N-1}, u_{N-1},  x_N]
// where c_k holds the method's extra states of interval k (none for multiple shooting, the d
// collocation states for collocation). With soft state bounds each interval's block ends with its
// slacks s_k (one per bounded state), which soften the bounds of every state point of the
// interval after x_k: c_k and x_{k+1}. The constraints are stage by stage too: interval k's
// dynamics block (defects); then, when the problem has rate bounds, its rate block u_k - u_{k-1};
// then, with soft bounds, its soft-bound rows x_p[i] + s_k[j] >= x_min[i], x_p[i] - s_k[j] <= x_max[i].
// This base class owns everything the methods share (bounds, cost and its derivatives, rate,
// soft-bound, path and terminal rows, the initial guess); a method adds its dynamics. It states
// the NLP as a StageStructuredNlp (nlp/stage_problem.hpp): every evaluation writes the stage
// blocks (one dense block per interval, rows with their kinds), and IPOPT's sparse Jacobian and
// Hessian are gathered from them, so the structured solver and the sparse one see the same numbers.
//
//     MultipleShooting ms(problem, {});
//     ms.set_initial_state(x0, u_prev);
//     ms.initial_guess(InitialGuess::Zeros, nullptr, w0);
//     NlpResult r = ipopt.solve(ms, w0);
//     ms.control(r.w, 0);   // the input to apply
//
// Common mistakes: call set_initial_state before every solve: it fixes x_0 and the rate bound of
// u_0. The objective has no factor 1/2 (as in the paper).
#pragma once

#include "nmpc/nlp/stage_problem.hpp"
#include "nmpc/ocp/ocp_problem.hpp"

#include <string>
#include <utility>
#include <vector>

namespace nmpc {

/// How the NLP's initial point is chosen at each step (SPEC.md).
enum class InitialGuess {
  Shift,      ///< the previous solution shifted by one stage (the reference guess at the first step)
  Zeros,      ///< zero except x_0 (the authors' VdP scripts)
  Reference,  ///< the stage references (xs_k, us_k) everywhere except x_0
  /// The reference inputs, clipped to the input and rate bounds, simulated from x_0 with the
  /// method's integrator (states clipped to their bounds): a guess whose dynamics hold
  Rollout,
};
InitialGuess parse_initial_guess(const std::string& word);
const char* to_string(InitialGuess guess);

class Transcription : public StageStructuredNlp {
 public:
  ~Transcription() override = default;

  const OcpProblem& problem() const { return problem_; }
  /// The method's name as on the command line ("multiple-shooting", "collocation").
  virtual const char* method_name() const = 0;

  /// Fixes x_0 to the measured state and the rate bound of u_0 to the previous input.
  void set_initial_state(ConstVectorRef x0, ConstVectorRef u_prev);

  /// Sets the reference of every stage: stage k's cost measures x_k (and, for collocation, the
  /// points of interval k) from Xs.row(k) and u_k from Us.row(k); x_N from Xs.row(N). Xs is
  /// (N+1) x nx, Us N x nu (a wrong size throws SetupError). Allocates nothing. Until it is
  /// called the reference is the problem's: xs, us at every stage, or its `reference` at k Ts.
  void set_reference(const Matrix& Xs, const Matrix& Us);
  /// Stage k's reference (k = 0..N for the state, 0..N-1 for the input).
  const Vector& reference_state(int k) const { return xs_ref_[static_cast<std::size_t>(k)]; }
  const Vector& reference_control(int k) const { return us_ref_[static_cast<std::size_t>(k)]; }

  /// Writes the initial point for the next solve into w0 (resized on first use).
  /// `previous` is the last step's solution, or nullptr when there is none. Allocates nothing
  /// once w0 has its size.
  void initial_guess(InitialGuess guess, const Vector* previous, Vector& w0) const;

  // Stage structure beyond StageStructuredNlp's layout (offsets, sizes, row kinds).
  /// Offset of extra state j (0-based) of interval k; collocation only.
  Index extra_state_offset(int k, int j) const { return state_offset(k) + nx_ + static_cast<Index>(j) * nx_; }
  /// Extra state vectors per interval: 0 for multiple shooting, d for collocation.
  int extra_states() const { return static_cast<int>(extra_ / nx_); }
  // The rows of one interval (block_rows(), stage_rows() their kinds): its dynamics rows first
  // (nx for multiple shooting, (d + 1) nx for collocation), then its rate rows, then its soft rows,
  // then its path rows. The terminal rows follow the last interval's block.
  /// Rate rows per interval: nu when the problem has rate bounds, else 0. Row i of interval k is
  /// u_k[i] - u_{k-1}[i] (u_0[i] alone for k = 0, bounded around the previous input).
  int rate_rows() const { return rate_rows_; }
  /// One soft-bound row of an interval: point_state[state] + sign * s_k[slack], where point is
  /// j < extra_states() for the extra state j, extra_states() for x_{k+1}. sign = +1 is a lower
  /// bound row (>= x_min), -1 an upper bound row (<= x_max). Only finite sides have a row.
  struct SoftRow {
    int point, state, slack;
    double sign;
  };
  /// The soft-bound rows of every interval, in row order (after the rate rows); empty without soft bounds.
  const std::vector<SoftRow>& soft_rows() const { return soft_rows_; }
  /// First soft row of an interval, relative to the interval's first row.
  Index soft_row_offset() const { return dyn_rows_ + rate_rows_; }
  /// The path rows of one state point, in row order after the soft rows: every point of the
  /// interval (x_k, then the extra states, as the state bounds) has them, on (point state, u_k)
  /// and the interval's slacks. x_0's rows on x alone have infinite bounds.
  const std::vector<NonlinearRow>& path_rows() const { return path_rows_; }
  /// State points of an interval with path rows: 1 + extra_states().
  int path_points() const { return path_points_; }
  /// First path row of point j of an interval, relative to the interval's first row.
  Index path_row_offset(int j = 0) const {
    return dyn_rows_ + rate_rows_ + static_cast<Index>(soft_rows_.size()) +
           static_cast<Index>(j) * static_cast<Index>(path_rows_.size());
  }
  /// Offset of state point j of interval k: x_k for j = 0, extra state j - 1 after.
  Index point_offset(int k, int j) const { return j == 0 ? state_offset(k) : extra_state_offset(k, j - 1); }
  /// The terminal rows, after every interval's block (rows terminal_row_offset() on); they act on
  /// x_N and the last interval's slacks.
  const std::vector<NonlinearRow>& terminal_rows() const { return terminal_rows_; }
  /// Offset of a soft row's state variable in interval k.
  Index soft_row_state(int k, const SoftRow& row) const {
    return (row.point < extra_states() ? extra_state_offset(k, row.point) : state_offset(k + 1)) + row.state;
  }
  Eigen::VectorBlock<const Vector> state(const Vector& w, int k) const { return w.segment(state_offset(k), nx_); }
  Eigen::VectorBlock<const Vector> control(const Vector& w, int k) const { return w.segment(control_offset(k), nu_); }
  /// The mesh states (X: (N+1) x nx) and inputs (U: N x nu) held in w.
  void trajectory(const Vector& w, Matrix& X, Matrix& U) const;

  // NlpProblem (the Jacobian and the Hessian: StageStructuredNlp's gathers from the blocks).
  const Vector& variable_lower() const override { return w_lb_; }
  const Vector& variable_upper() const override { return w_ub_; }
  const Vector& constraint_lower() const override { return g_lb_; }
  const Vector& constraint_upper() const override { return g_ub_; }
  bool eval_objective(ConstVectorRef w, double& f) override;
  bool eval_gradient(ConstVectorRef w, VectorRef grad) override;
  bool eval_constraints(ConstVectorRef w, VectorRef g) override;

  // StageStructuredNlp.
  double slack_l1_weight() const override { return nsl_ > 0 ? problem_.soft_l1 : 0.0; }
  bool eval_blocks(ConstVectorRef w, const BlockRequest& request) override;

 protected:
  /// `extra_states`: extra state vectors per interval; `dynamics_rows`: rows of one dynamics block.
  Transcription(const OcpProblem& problem, int extra_states, int dynamics_rows);

  /// To be called at the end of the derived constructor: declares the blocks' structural
  /// nonzeros (the sparsity patterns, in their order).
  void finish_setup();

  // What a method provides. Columns are relative to the interval's (y_k, x_{k+1}): local_point(j),
  // local_control(), local_next_state().
  /// Appends the structural nonzeros of interval k's dynamics block (row, column), in the order
  /// of the sparse Jacobian.
  virtual void dynamics_jacobian_structure(int k, std::vector<std::pair<int, Index>>& entries) const = 0;
  virtual bool eval_dynamics(int k, ConstVectorRef w, VectorRef g_block) = 0;
  /// Writes the structural nonzeros of interval k's dynamics block J (dynamics_rows() x (stage_size() + nx)).
  virtual bool eval_dynamics_jacobian(int k, ConstVectorRef w, MatrixMap J) = 0;
  /// eval_dynamics and eval_dynamics_jacobian in one call, with eval_dynamics' numbers: a method
  /// whose derivative pass computes the values too overrides it (one model pass instead of two).
  virtual bool eval_dynamics_and_jacobian(int k, ConstVectorRef w, VectorRef g_block, MatrixMap J) {
    const bool values = eval_dynamics(k, w, g_block);
    return eval_dynamics_jacobian(k, w, J) && values;
  }
  /// Declares the Hessian blocks the dynamics of interval k touches (declare_hessian_block).
  virtual void dynamics_hessian_structure(int k) = 0;
  /// Adds the lambda-weighted dynamics Hessians of interval k into the lower triangle of H (stage_size() square).
  virtual bool eval_dynamics_hessian(int k, ConstVectorRef w, ConstVectorRef lambda_block, MatrixMap H) = 0;
  /// The objective's stage weights on interval k: weight of each of its point states (j = 0 is
  /// x_k, j >= 1 the extra states). Multiple shooting and mesh-point costs return {1}.
  virtual double cost_weight(int j) const { return j == 0 ? 1.0 : 0.0; }
  /// Where extra state j (0-based) of an interval sits, as a fraction of Ts (collocation: tau_{j+1}).
  virtual double extra_state_time(int j) const {
    (void)j;
    return 0.0;
  }
  /// The rollout guess's integrator: x_end = the state reached from x after fraction x Ts with u
  /// held (default: RK4, 4 steps per interval). False when it is not finite.
  virtual bool rollout(ConstVectorRef x, ConstVectorRef u, double fraction, VectorRef x_end) const;

  /// Point j's state in the interval's columns (0: x_k, j >= 1: extra state j - 1).
  Index local_point(int j) const { return j == 0 ? 0 : nx_ + static_cast<Index>(j - 1) * nx_; }
  Index local_control() const { return nx_ + extra_; }
  Index local_slack() const { return nx_ + extra_ + nu_; }
  /// x_{k+1}'s first column in the interval's columns (y_k, x_{k+1}).
  Index local_next_state() const { return stage_size_; }
  /// The variables (x at local offset `x0`, then u_k) of a block over a point's state and the input.
  std::vector<Index> point_and_control(Index x0) const;
  /// Adds scale x the lower triangle of H (over `vars`, local, increasing) into the lower triangle of `block`.
  static void add_lower(MatrixMap block, const std::vector<Index>& vars, const Matrix& H, double scale);

  OcpProblem problem_;
  int nx_, nu_, N_, extra_;
  Index stage_size_, nw_, ng_;
  int dyn_rows_, rate_rows_;
  int nsl_ = 0;                     ///< slacks per interval
  std::vector<SoftRow> soft_rows_;  ///< soft-bound rows per interval
  std::vector<NonlinearRow> path_rows_, terminal_rows_;
  int path_points_ = 1;
  Index path_entries_ = 0;  ///< Jacobian entries of one point's path rows
  Index block_rows_;  ///< dynamics + rate + soft + path rows of one interval

 private:
  Vector w_lb_, w_ub_, g_lb_, g_ub_;
  std::vector<std::vector<Index>> point_vars_;  ///< [j]: (point j's state, u_k), local
  std::vector<Index> terminal_vars_;             ///< x_N in stage N's block: 0..nx-1
  std::vector<Vector> xs_ref_, us_ref_;  ///< the reference per stage (N+1 states, N inputs)
  Matrix cost_H_;  ///< workspace
  Vector dx_, qx_, du_, ru_;  ///< workspaces
  /// The cost weights' diagonals where Q, R, QN are diagonal, else empty: the stage terms then
  /// skip the zero products (the same numbers: x + 0 = x).
  Vector q_diag_, r_diag_, qn_diag_;
  /// Whether the Hessian blocks hold the cost's Hessian alone (the last Hessian request had no
  /// multipliers), and its obj_factor: the cost is quadratic, so those blocks do not depend on w
  /// and the next such request with the same factor keeps them.
  bool cost_hessian_kept_ = false;
  double kept_obj_factor_ = 0.0;
  mutable Vector roll_x_, roll_u_, roll_next_;  ///< the rollout guess's workspaces
  void rollout_guess(Vector& w0) const;
  Vector h_, h_lambda_, u_zero_;  ///< path / terminal function workspaces
  Matrix h_J_, h_H_;
  /// The constraint rows after each interval's dynamics rows (rate, soft-bound, path) and the
  /// terminal rows, into g (num_constraints() entries; the dynamics rows are left alone).
  bool eval_other_rows(ConstVectorRef w, double* g);
  /// Evaluates the rows `rows` of `c` at (x, u) (+ slacks s) into g.
  bool eval_nonlinear_rows(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows, ConstVectorRef x,
                           ConstVectorRef u, const double* s, double* g);
  /// Writes the rows' Jacobian in x (columns x_col..), and in u when with_u (local_control()..),
  /// into the block rows J.middleRows(row0, rows.size()); the slack entries are constants, set at setup.
  bool eval_nonlinear_jacobian(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows, ConstVectorRef x,
                               ConstVectorRef u, bool with_u, MatrixMap J, Index row0, Index x_col);
  /// Adds the rows' lambda-weighted Hessian into the lower triangle of H over `vars` (x, then u if
  /// it has nx + nu entries).
  bool add_nonlinear_hessian(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows, ConstVectorRef x,
                             ConstVectorRef u, const double* lambda, const std::vector<Index>& vars, MatrixMap H);
  /// The stage rows' kinds, for the layout.
  StageLayout stage_layout() const;
};

}  // namespace nmpc
