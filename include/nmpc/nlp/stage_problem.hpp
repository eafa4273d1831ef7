// StageStructuredNlp: an NlpProblem that states its stage structure in dense blocks, so that a
// structured solver (our SQP) reads interval k's derivatives directly and a sparse solver (IPOPT)
// gets the same numbers gathered into coordinate lists.
//
// Layout. The variables are interval by interval, y_k = (x_k, c_k, u_k, s_k) for k < N (c_k the
// method's inner variables, s_k the slacks), then x_N:
//     w = [y_0, y_1, ..., y_{N-1}, x_N],   y_k at state_offset(k), stage_size() entries each.
// The rows are interval by interval too: interval k's block_rows() rows at constraint_offset(k),
// its dynamics rows first, then its other rows; the terminal rows follow the last block.
//
// Blocks, over the interval's columns (y_k, x_{k+1}) (stage_size() + nx() columns):
//  - dynamics_jacobian(k): the dynamics rows' Jacobian, dynamics_rows() x (stage_size() + nx());
//  - row_jacobian(k): interval k's other rows (rate, soft-bound, path), one dense row each;
//  - terminal_jacobian(): the terminal rows, in the last interval's columns (y_{N-1}, x_N);
//  - hessian_block(k): the Lagrangian Hessian over y_k (stage_size() square; k = N: nx x nx over
//    x_N), symmetric (both triangles).
// The residuals and the cost gradient are stagewise already: interval k's dynamics residual is
// g.segment(constraint_offset(k), dynamics_rows()), its gradient grad.segment(state_offset(k), ...).
// Every row has its kind stated (row_kinds(), terminal rows: Terminal). A Rate row of interval k on
// input i is u_k[i] - u_{k-1}[i] (u_0[i] alone for k = 0): its block row holds the +1 on u_k[i]
// (the one column outside the interval, -1 on u_{k-1}[i], is implied by the kind).
//
// A derived class declares its structural nonzeros once (setup: declare_*), in the order the
// sparse patterns list them, and writes the blocks in eval_blocks(); eval_jacobian and
// eval_hessian gather from the blocks through tables built by finish_stage_setup().
//
//     problem.eval_blocks(w, {.jacobian = true});
//     auto J = problem.dynamics_jacobian(k);   // read-only view into the problem's storage
//
// Common mistakes: the blocks are the problem's storage, overwritten by the next eval_blocks(),
// eval_jacobian() or eval_hessian(); copy what must survive. Structural zeros stay exactly zero.
#pragma once

#include "nmpc/nlp/nlp_problem.hpp"

#include <cstdint>
#include <map>
#include <utility>
#include <vector>

namespace nmpc {

/// What a constraint row is, as stated by the problem (a solver never infers it from offsets).
enum class RowKind {
  Dynamics,   ///< an equality of interval k's dynamics (defect, collocation, continuity)
  Rate,       ///< u_k[i] - u_{k-1}[i] (u_0[i] for k = 0) within rate bounds; linear
  SoftBound,  ///< a state point plus or minus a slack, >= x_min or <= x_max; linear
  Path,       ///< a nonlinear path row h(x, u) (+ sign x slack) of interval k
  Terminal,   ///< a nonlinear terminal row on x_N (+ sign x slack of the last interval)
};
const char* to_string(RowKind kind);

/// A constraint row of an interval: its kind and, for a Rate row, its input.
struct StageRow {
  RowKind kind;
  int input = -1;  ///< Rate: the input i of u_k[i] - u_{k-1}[i]; else -1
};

/// Which blocks eval_blocks() writes: the Jacobian blocks, and/or the Hessian blocks of
/// obj_factor f + lambda' g (lambda null: the cost's Hessian alone, as with zero multipliers).
struct BlockRequest {
  bool jacobian = false;
  bool hessian = false;
  double obj_factor = 1.0;
  const double* lambda = nullptr;  ///< num_constraints() multipliers, or null
  /// With `jacobian`: also the constraint values g(w) here (num_constraints() entries), the
  /// numbers eval_constraints() writes, from the same model pass where the method can.
  double* constraints = nullptr;
};

/// Sizes of the stage structure (see the file comment).
struct StageLayout {
  int nx = 0, nu = 0, N = 0;
  int inner = 0;         ///< method variables c_k per interval (0 for multiple shooting)
  int slacks = 0;        ///< slack variables s_k per interval
  int dynamics_rows = 0; ///< rows of one interval's dynamics block
  std::vector<StageRow> rows;  ///< one interval's rows after its dynamics rows, in row order
  int terminal_rows = 0;       ///< rows after the last interval's block (kind Terminal)
};

class StageStructuredNlp : public NlpProblem {
 public:
  ~StageStructuredNlp() override = default;

  // Layout.
  int nx() const { return layout_.nx; }
  int nu() const { return layout_.nu; }
  int horizon() const { return layout_.N; }
  /// Inner variables c_k of an interval (the method's: collocation states), nx x their count.
  int inner_variables() const { return layout_.inner; }
  /// Slack variables per interval.
  int slacks() const { return layout_.slacks; }
  /// Variables of one interval's block y_k = [x_k, c_k, u_k, s_k].
  Index stage_size() const { return stage_size_; }
  Index state_offset(int k) const { return static_cast<Index>(k) * stage_size_; }
  Index control_offset(int k) const { return state_offset(k) + layout_.nx + layout_.inner; }
  /// Slacks of interval k: slacks() entries after u_k.
  Index slack_offset(int k) const { return control_offset(k) + layout_.nu; }
  /// Rows of one interval's dynamics block. They involve only y_k and x_{k+1}.
  int dynamics_rows() const { return layout_.dynamics_rows; }
  /// Rows of one interval: dynamics_rows() + stage_rows().size().
  Index block_rows() const { return block_rows_; }
  /// First constraint row of interval k.
  Index constraint_offset(int k) const { return static_cast<Index>(k) * block_rows_; }
  /// Interval k's rows after its dynamics rows (the same for every interval), kinds stated.
  const std::vector<StageRow>& stage_rows() const { return layout_.rows; }
  /// The terminal rows: after every interval's block, on (y_{N-1}, x_N).
  int terminal_row_count() const { return layout_.terminal_rows; }
  Index terminal_row_offset() const { return static_cast<Index>(layout_.N) * block_rows_; }
  /// Whether variable v has a finite bound on some side.
  bool is_bounded(Index v) const;
  /// The L1 weight of the slacks' penalty (0 without slacks).
  virtual double slack_l1_weight() const = 0;

  /// Writes the blocks `request` asks for at w. Returns false if the model is not finite at w
  /// (the blocks then hold whatever was computed). Allocates nothing.
  virtual bool eval_blocks(ConstVectorRef w, const BlockRequest& request) = 0;

  // The blocks of the last eval_blocks() (column-major views into this object).
  using ConstMatrixMap = Eigen::Map<const Matrix>;
  /// dynamics_rows() x (stage_size() + nx()) over (y_k, x_{k+1}).
  ConstMatrixMap dynamics_jacobian(int k) const {
    return {jac_.data() + k * dyn_block_, layout_.dynamics_rows, stage_size_ + layout_.nx};
  }
  /// stage_rows().size() x (stage_size() + nx()) over (y_k, x_{k+1}).
  ConstMatrixMap row_jacobian(int k) const {
    return {jac_.data() + rows_start_ + k * rows_block_, static_cast<Index>(layout_.rows.size()),
            stage_size_ + layout_.nx};
  }
  /// terminal_row_count() x (stage_size() + nx()) over (y_{N-1}, x_N).
  ConstMatrixMap terminal_jacobian() const {
    return {jac_.data() + terminal_start_, layout_.terminal_rows, stage_size_ + layout_.nx};
  }
  /// stage_size() square over y_k for k < N; nx x nx over x_N for k = N.
  ConstMatrixMap hessian_block(int k) const {
    const Index n = k < layout_.N ? stage_size_ : layout_.nx;
    return {hess_.data() + k * stage_size_ * stage_size_, n, n};
  }

  /// Whether every Jacobian (Hessian) block entry is finite.
  bool jacobian_blocks_finite() const;
  bool hessian_blocks_finite() const;
  /// Changes whenever eval_blocks() rewrites the Hessian blocks (not when it keeps them): equal
  /// values mean the same blocks.
  std::uint64_t hessian_generation() const { return hessian_generation_; }

  // NlpProblem: the sparse Jacobian and Hessian, gathered from the blocks.
  Index num_variables() const override { return nw_; }
  Index num_constraints() const override { return ng_; }
  const SparsityPattern& jacobian_pattern() const override { return jac_pattern_; }
  bool eval_jacobian(ConstVectorRef w, VectorRef values) override;
  const SparsityPattern& hessian_pattern() const override { return hess_pattern_; }
  bool eval_hessian(ConstVectorRef w, double obj_factor, ConstVectorRef lambda, VectorRef values) override;

 protected:
  StageStructuredNlp() = default;

  /// Setup, in this order: set_layout(); the declarations, in the order the sparse patterns list
  /// them; finish_stage_setup() (allocates the blocks and the gather tables).
  void set_layout(const StageLayout& layout);
  /// A structural nonzero of interval k's row `row` (relative to the interval's first row; rows
  /// after dynamics_rows() are stage_rows()) at column `col` of (y_k, x_{k+1}). A Rate row's entry
  /// on u_k[i] also lists its implied -1 on u_{k-1}[i] (k > 0) right after it.
  void declare_jacobian_entry(int k, int row, Index col);
  /// A structural nonzero of terminal row `row` at column `col` of (y_{N-1}, x_N).
  void declare_terminal_entry(int row, Index col);
  /// A dense symmetric Hessian block of stage k over the stage's variables `vars` (increasing,
  /// relative to state_offset(k)): its lower triangle, row by row, joins the Hessian pattern
  /// (entries already there keep their place).
  void declare_hessian_block(int k, const std::vector<Index>& vars);
  void finish_stage_setup();

  // Writable blocks, for eval_blocks().
  using MatrixMap = Eigen::Map<Matrix>;
  MatrixMap dynamics_jacobian_mut(int k) {
    return {jac_.data() + k * dyn_block_, layout_.dynamics_rows, stage_size_ + layout_.nx};
  }
  MatrixMap row_jacobian_mut(int k) {
    return {jac_.data() + rows_start_ + k * rows_block_, static_cast<Index>(layout_.rows.size()),
            stage_size_ + layout_.nx};
  }
  MatrixMap terminal_jacobian_mut() {
    return {jac_.data() + terminal_start_, layout_.terminal_rows, stage_size_ + layout_.nx};
  }
  MatrixMap hessian_block_mut(int k) {
    const Index n = k < layout_.N ? stage_size_ : layout_.nx;
    return {hess_.data() + k * stage_size_ * stage_size_, n, n};
  }
  /// Zeroes every Hessian block (before a Hessian evaluation accumulates into lower triangles).
  void clear_hessian_blocks() {
    hess_.setZero();
    ++hessian_generation_;
  }
  /// Copies each Hessian block's lower triangle into its upper one.
  void mirror_hessian_blocks();

 private:
  StageLayout layout_;
  Index stage_size_ = 0, block_rows_ = 0, nw_ = 0, ng_ = 0;
  Index dyn_block_ = 0, rows_block_ = 0, rows_start_ = 0, terminal_start_ = 0;
  // Block storage: the dynamics blocks, the other rows' blocks, the terminal block, then one
  // constant -1 (the implied entry of the rate rows); the Hessian blocks, stage by stage.
  Vector jac_, hess_;
  std::uint64_t hessian_generation_ = 0;
  SparsityPattern jac_pattern_, hess_pattern_;
  std::vector<Index> jac_source_, hess_source_;  ///< per sparse entry: its place in jac_ / hess_
  std::map<std::pair<Index, Index>, Index> hess_entry_;  ///< setup only: (row, col) -> sparse entry
};

}  // namespace nmpc
