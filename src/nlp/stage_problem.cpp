#include "nmpc/nlp/stage_problem.hpp"

#include "qp/detail/avx2_kernels.hpp"

#include <cmath>
#include <string>

namespace nmpc {

const char* to_string(RowKind kind) {
  switch (kind) {
    case RowKind::Dynamics: return "dynamics";
    case RowKind::Rate: return "rate";
    case RowKind::SoftBound: return "soft-bound";
    case RowKind::Path: return "path";
    case RowKind::Terminal: return "terminal";
  }
  return "dynamics";
}

bool StageStructuredNlp::is_bounded(Index v) const {
  return std::isfinite(variable_lower()[v]) || std::isfinite(variable_upper()[v]);
}

void StageStructuredNlp::set_layout(const StageLayout& layout) {
  layout_ = layout;
  const StageLayout& l = layout_;
  if (l.nx < 1 || l.nu < 0 || l.N < 1 || l.inner < 0 || l.slacks < 0 || l.dynamics_rows < 0 || l.terminal_rows < 0)
    throw SetupError("StageStructuredNlp: negative or empty sizes in the layout");
  for (const StageRow& row : l.rows) {
    if (row.kind == RowKind::Dynamics || row.kind == RowKind::Terminal)
      throw SetupError(std::string("StageStructuredNlp: a ") + to_string(row.kind) +
                       " row among an interval's other rows (dynamics rows come first, terminal rows last)");
    if ((row.kind == RowKind::Rate) != (row.input >= 0) || row.input >= l.nu)
      throw SetupError("StageStructuredNlp: a rate row must name its input (and only a rate row one)");
  }
  stage_size_ = l.nx + l.inner + l.nu + l.slacks;
  block_rows_ = l.dynamics_rows + static_cast<Index>(l.rows.size());
  nw_ = static_cast<Index>(l.N) * stage_size_ + l.nx;
  ng_ = static_cast<Index>(l.N) * block_rows_ + l.terminal_rows;
  const Index cols = stage_size_ + l.nx;
  dyn_block_ = static_cast<Index>(l.dynamics_rows) * cols;
  rows_block_ = static_cast<Index>(l.rows.size()) * cols;
  rows_start_ = static_cast<Index>(l.N) * dyn_block_;
  terminal_start_ = rows_start_ + static_cast<Index>(l.N) * rows_block_;
  jac_.setZero(terminal_start_ + static_cast<Index>(l.terminal_rows) * cols + 1);
  jac_[jac_.size() - 1] = -1.0;  // the rate rows' implied entry on u_{k-1}
  hess_.setZero(static_cast<Index>(l.N) * stage_size_ * stage_size_ + static_cast<Index>(l.nx) * l.nx);
  jac_pattern_ = {};
  hess_pattern_ = {};
  jac_source_.clear();
  hess_source_.clear();
  hess_entry_.clear();
}

void StageStructuredNlp::declare_jacobian_entry(int k, int row, Index col) {
  const Index cols = stage_size_ + layout_.nx;
  if (k < 0 || k >= layout_.N || row < 0 || row >= block_rows_ || col < 0 || col >= cols)
    throw SetupError("StageStructuredNlp: a Jacobian entry outside interval " + std::to_string(k) + "'s block");
  const Index global_col = col < stage_size_ ? state_offset(k) + col : state_offset(k + 1) + (col - stage_size_);
  jac_pattern_.push(static_cast<int>(constraint_offset(k) + row), static_cast<int>(global_col));
  if (row < layout_.dynamics_rows) {
    jac_source_.push_back(k * dyn_block_ + col * layout_.dynamics_rows + row);
    return;
  }
  const int r = row - layout_.dynamics_rows;
  const Index nrows = static_cast<Index>(layout_.rows.size());
  jac_source_.push_back(rows_start_ + k * rows_block_ + col * nrows + r);
  const StageRow& stage_row = layout_.rows[static_cast<std::size_t>(r)];
  if (stage_row.kind != RowKind::Rate) return;
  if (col != control_offset(0) + stage_row.input)
    throw SetupError("StageStructuredNlp: a rate row's entry must be its input's");
  if (k > 0) {
    jac_pattern_.push(static_cast<int>(constraint_offset(k) + row), static_cast<int>(control_offset(k - 1) + stage_row.input));
    jac_source_.push_back(jac_.size() - 1);
  }
}

void StageStructuredNlp::declare_terminal_entry(int row, Index col) {
  const Index cols = stage_size_ + layout_.nx;
  if (row < 0 || row >= layout_.terminal_rows || col < 0 || col >= cols)
    throw SetupError("StageStructuredNlp: a terminal Jacobian entry outside the terminal block");
  const int k = layout_.N - 1;
  const Index global_col = col < stage_size_ ? state_offset(k) + col : state_offset(k + 1) + (col - stage_size_);
  jac_pattern_.push(static_cast<int>(terminal_row_offset() + row), static_cast<int>(global_col));
  jac_source_.push_back(terminal_start_ + col * layout_.terminal_rows + row);
}

void StageStructuredNlp::declare_hessian_block(int k, const std::vector<Index>& vars) {
  const Index n = k < layout_.N ? stage_size_ : layout_.nx;
  for (std::size_t a = 0; a < vars.size(); ++a) {
    if (vars[a] < 0 || vars[a] >= n || (a > 0 && vars[a] <= vars[a - 1]))
      throw SetupError("StageStructuredNlp: a Hessian block's variables must increase within stage " + std::to_string(k));
    for (std::size_t b = 0; b <= a; ++b) {
      const Index row = state_offset(k) + vars[a], col = state_offset(k) + vars[b];
      if (hess_entry_.emplace(std::make_pair(row, col), hess_pattern_.nnz()).second) {
        hess_pattern_.push(static_cast<int>(row), static_cast<int>(col));
        hess_source_.push_back(k * stage_size_ * stage_size_ + vars[b] * n + vars[a]);  // lower triangle
      }
    }
  }
}

void StageStructuredNlp::finish_stage_setup() {
  hess_entry_.clear();  // setup only
}

bool StageStructuredNlp::jacobian_blocks_finite() const { return detail::all_finite(jac_.data(), jac_.size()); }
bool StageStructuredNlp::hessian_blocks_finite() const { return detail::all_finite(hess_.data(), hess_.size()); }

void StageStructuredNlp::mirror_hessian_blocks() {
  for (int k = 0; k <= layout_.N; ++k) {
    MatrixMap H = hessian_block_mut(k);
    for (Index c = 0; c < H.cols(); ++c)
      for (Index r = c + 1; r < H.rows(); ++r) H(c, r) = H(r, c);
  }
}

bool StageStructuredNlp::eval_jacobian(ConstVectorRef w, VectorRef values) {
  const bool ok = eval_blocks(w, {.jacobian = true});
  for (std::size_t i = 0; i < jac_source_.size(); ++i) values[static_cast<Index>(i)] = jac_[jac_source_[i]];
  return ok;
}

bool StageStructuredNlp::eval_hessian(ConstVectorRef w, double obj_factor, ConstVectorRef lambda, VectorRef values) {
  const bool ok = eval_blocks(w, {.hessian = true, .obj_factor = obj_factor, .lambda = lambda.data()});
  for (std::size_t i = 0; i < hess_source_.size(); ++i) values[static_cast<Index>(i)] = hess_[hess_source_[i]];
  return ok && detail::all_finite(values.data(), values.size());
}

}  // namespace nmpc
