#include "nmpc/transcribe/transcription.hpp"

#include "qp/detail/avx2_kernels.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc {

namespace {

// The cost's stage terms in plain loops over raw storage: at these sizes (nx 2..6) each of
// Eigen's run-time-size vector expressions costs several times its arithmetic.
// d = x - r; y = M d; returns d' y. M is n x n (the cost's weights); diag its diagonal where M is
// diagonal (then only those products), else empty.
double weighted_difference(const Matrix& M, const Vector& diag, const double* x, const double* r, double* d,
                           double* y) {
  const Index n = M.rows();
  double s = 0.0;
  if (diag.size() == n) {
    for (Index i = 0; i < n; ++i) {
      d[i] = x[i] - r[i];
      y[i] = diag[i] * d[i];
      s += d[i] * y[i];
    }
    return s;
  }
  const double* m = M.data();
  for (Index i = 0; i < n; ++i) {
    d[i] = x[i] - r[i];
    y[i] = 0.0;
  }
  for (Index j = 0; j < n; ++j) {
    const double a = d[j];
    const double* col = m + j * n;
    for (Index i = 0; i < n; ++i) y[i] += col[i] * a;
  }
  for (Index i = 0; i < n; ++i) s += d[i] * y[i];
  return s;
}

// W's diagonal if every other entry of W is exactly zero, else an empty vector.
Vector diagonal_or_empty(const Matrix& W) {
  for (Index j = 0; j < W.cols(); ++j)
    for (Index i = 0; i < W.rows(); ++i)
      if (i != j && W(i, j) != 0.0) return Vector();
  return W.diagonal();
}

}  // namespace

InitialGuess parse_initial_guess(const std::string& word) {
  if (word == "shift") return InitialGuess::Shift;
  if (word == "zeros") return InitialGuess::Zeros;
  if (word == "reference") return InitialGuess::Reference;
  if (word == "rollout") return InitialGuess::Rollout;
  throw SetupError("initial guess must be \"shift\", \"zeros\", \"reference\" or \"rollout\", got \"" + word + "\"");
}

const char* to_string(InitialGuess guess) {
  switch (guess) {
    case InitialGuess::Shift: return "shift";
    case InitialGuess::Zeros: return "zeros";
    case InitialGuess::Reference: return "reference";
    case InitialGuess::Rollout: return "rollout";
  }
  return "shift";
}

Transcription::Transcription(const OcpProblem& problem, int extra_states, int dynamics_rows)
    : problem_(problem) {
  problem_.fill_defaults();
  problem_.validate();
  nx_ = problem_.nx();
  nu_ = problem_.nu();
  N_ = problem_.N;
  extra_ = extra_states * nx_;
  const std::vector<int> soft_states = problem_.soft_state_bounds ? problem_.bounded_states() : std::vector<int>{};
  const int soft_state_count = static_cast<int>(soft_states.size());
  // Every state point after x_k gets a row per finite side of each soft state (x_0 is fixed).
  for (int point = 0; point <= extra_states; ++point) {
    for (int j = 0; j < soft_state_count; ++j) {
      const int i = soft_states[static_cast<std::size_t>(j)];
      if (std::isfinite(problem_.x_min[i])) soft_rows_.push_back({point, i, j, +1.0});
      if (std::isfinite(problem_.x_max[i])) soft_rows_.push_back({point, i, j, -1.0});
    }
  }
  // Nonlinear rows: a hard row holds both sides; a soft one has a row per finite side, sharing
  // the constraint's slack. The slacks of an interval: the soft states', the soft path rows', the
  // soft terminal rows' (those appear in the last interval's terminal rows only; elsewhere they
  // are in no row and their penalty keeps them at 0).
  path_rows_ = problem_.path.rows(soft_state_count);
  terminal_rows_ = problem_.terminal.rows(soft_state_count + problem_.path.soft_count());
  nsl_ = soft_state_count + problem_.path.soft_count() + problem_.terminal.soft_count();
  stage_size_ = nx_ + extra_ + nu_ + nsl_;
  nw_ = static_cast<Index>(N_) * stage_size_ + nx_;
  dyn_rows_ = dynamics_rows;
  rate_rows_ = problem_.has_rate_bounds() ? nu_ : 0;
  path_points_ = 1 + extra_states;
  path_entries_ = 0;
  for (const NonlinearRow& row : path_rows_) path_entries_ += nx_ + nu_ + (row.slack >= 0 ? 1 : 0);
  block_rows_ = dyn_rows_ + rate_rows_ +
                static_cast<Index>(soft_rows_.size() + static_cast<std::size_t>(path_points_) * path_rows_.size());
  ng_ = static_cast<Index>(N_) * block_rows_ + static_cast<Index>(terminal_rows_.size());
  set_layout(stage_layout());  // the offsets below are the layout's
  const int nz = nx_ + nu_;
  const int ny = std::max(problem_.path.size(), problem_.terminal.size());
  h_.setZero(ny);
  h_lambda_.setZero(ny);
  u_zero_.setZero(nu_);
  h_J_.setZero(ny, nz);
  h_H_.setZero(nz, nz);
  dx_.resize(nx_);
  qx_.resize(nx_);
  du_.resize(nu_);
  ru_.resize(nu_);
  q_diag_ = diagonal_or_empty(problem_.Q);
  r_diag_ = diagonal_or_empty(problem_.R);
  qn_diag_ = diagonal_or_empty(problem_.QN);

  // Variable bounds: every state (mesh and extra) has the state bounds, every input the input
  // bounds; with soft bounds the soft states' bounds move to the soft rows and slacks are >= 0.
  Vector x_lb = problem_.x_min, x_ub = problem_.x_max;
  for (const int i : soft_states) {
    x_lb[i] = -kInf;
    x_ub[i] = kInf;
  }
  w_lb_.resize(nw_);
  w_ub_.resize(nw_);
  for (int k = 0; k <= N_; ++k) {
    const int points = k < N_ ? 1 + extra_states : 1;
    for (int j = 0; j < points; ++j) {
      w_lb_.segment(state_offset(k) + static_cast<Index>(j) * nx_, nx_) = x_lb;
      w_ub_.segment(state_offset(k) + static_cast<Index>(j) * nx_, nx_) = x_ub;
    }
    if (k < N_) {
      w_lb_.segment(control_offset(k), nu_) = problem_.u_min;
      w_ub_.segment(control_offset(k), nu_) = problem_.u_max;
      w_lb_.segment(slack_offset(k), nsl_).setZero();
      w_ub_.segment(slack_offset(k), nsl_).setConstant(kInf);
    }
  }
  // Constraint bounds: dynamics are equalities; rate rows of k >= 1 hold u_k - u_{k-1}; a soft
  // row has one finite side.
  g_lb_.setZero(ng_);
  g_ub_.setZero(ng_);
  for (int k = 0; k < N_; ++k) {
    const Index row0 = k * block_rows_;
    if (k > 0 && rate_rows_ > 0) {
      g_lb_.segment(row0 + dyn_rows_, nu_) = problem_.du_min;
      g_ub_.segment(row0 + dyn_rows_, nu_) = problem_.du_max;
    }
    for (std::size_t r = 0; r < soft_rows_.size(); ++r) {
      const SoftRow& row = soft_rows_[r];
      const Index g = row0 + soft_row_offset() + static_cast<Index>(r);
      g_lb_[g] = row.sign > 0.0 ? problem_.x_min[row.state] : -kInf;
      g_ub_[g] = row.sign > 0.0 ? kInf : problem_.x_max[row.state];
    }
  }
  // Nonlinear rows: [lower, upper] (hard), [lower, inf) (soft, lower side), (-inf, upper] (soft,
  // upper side). At k = 0 a path row that does not depend on u is free.
  const auto set_bounds = [&](const NonlinearConstraints& c, const NonlinearRow& row, Index g, bool imposed) {
    g_lb_[g] = c.row_lower(row, imposed);
    g_ub_[g] = c.row_upper(row, imposed);
  };
  const std::vector<bool> on_input = problem_.path.depends_on_input();
  for (int k = 0; k < N_; ++k)
    for (int j = 0; j < path_points_; ++j)
      for (std::size_t r = 0; r < path_rows_.size(); ++r)
        set_bounds(problem_.path, path_rows_[r], k * block_rows_ + path_row_offset(j) + static_cast<Index>(r),
                   k > 0 || j > 0 || on_input[static_cast<std::size_t>(path_rows_[r].output)]);
  for (std::size_t r = 0; r < terminal_rows_.size(); ++r)
    set_bounds(problem_.terminal, terminal_rows_[r], terminal_row_offset() + static_cast<Index>(r), true);
  set_initial_state(Vector::Zero(nx_), problem_.us);
  xs_ref_.assign(static_cast<std::size_t>(N_) + 1, problem_.xs);
  us_ref_.assign(static_cast<std::size_t>(N_), problem_.us);
  if (!problem_.reference.empty()) {
    Matrix Xs, Us;
    problem_.reference_preview(0.0, Xs, Us);
    set_reference(Xs, Us);
  }
}

void Transcription::set_reference(const Matrix& Xs, const Matrix& Us) {
  store_stage_reference(Xs, Us, xs_ref_, us_ref_);
}

StageLayout Transcription::stage_layout() const {
  StageLayout layout;
  layout.nx = nx_;
  layout.nu = nu_;
  layout.N = N_;
  layout.inner = extra_;
  layout.slacks = nsl_;
  layout.dynamics_rows = dyn_rows_;
  for (int i = 0; i < rate_rows_; ++i) layout.rows.push_back({RowKind::Rate, i});
  for (std::size_t r = 0; r < soft_rows_.size(); ++r) layout.rows.push_back({RowKind::SoftBound});
  for (std::size_t r = 0; r < static_cast<std::size_t>(path_points_) * path_rows_.size(); ++r)
    layout.rows.push_back({RowKind::Path});
  layout.terminal_rows = static_cast<int>(terminal_rows_.size());
  return layout;
}

std::vector<Index> Transcription::point_and_control(Index x0) const {
  std::vector<Index> vars;
  for (int i = 0; i < nx_; ++i) vars.push_back(x0 + i);
  for (int i = 0; i < nu_; ++i) vars.push_back(local_control() + i);
  return vars;
}

void Transcription::finish_setup() {
  // Jacobian, in the order of the sparse pattern: interval by interval, the method's dynamics
  // entries, then the rate, soft-bound and path rows'; the terminal rows last. The linear rows'
  // entries and the slack columns are constants, written here once.
  std::vector<std::pair<int, Index>> entries;
  for (int k = 0; k < N_; ++k) {
    entries.clear();
    dynamics_jacobian_structure(k, entries);
    for (const auto& [r, c] : entries) declare_jacobian_entry(k, r, c);
    MatrixMap J = row_jacobian_mut(k);
    for (int i = 0; i < rate_rows_; ++i) {
      declare_jacobian_entry(k, dyn_rows_ + i, local_control() + i);
      J(i, local_control() + i) = 1.0;
    }
    for (std::size_t r = 0; r < soft_rows_.size(); ++r) {
      const SoftRow& row = soft_rows_[r];
      const Index state = row.point < extra_states() ? local_point(row.point + 1) + row.state : local_next_state() + row.state;
      const int block_row = rate_rows_ + static_cast<int>(r);
      declare_jacobian_entry(k, dyn_rows_ + block_row, state);
      declare_jacobian_entry(k, dyn_rows_ + block_row, local_slack() + row.slack);
      J(block_row, state) = 1.0;
      J(block_row, local_slack() + row.slack) = row.sign;
    }
    // A path row of point j: dense in (point state, u_k), and its slack.
    for (int j = 0; j < path_points_; ++j) {
      for (std::size_t r = 0; r < path_rows_.size(); ++r) {
        const int row = static_cast<int>(path_row_offset(j) + static_cast<Index>(r));
        for (int i = 0; i < nx_; ++i) declare_jacobian_entry(k, row, local_point(j) + i);
        for (int i = 0; i < nu_; ++i) declare_jacobian_entry(k, row, local_control() + i);
        if (path_rows_[r].slack >= 0) {
          declare_jacobian_entry(k, row, local_slack() + path_rows_[r].slack);
          J(row - dyn_rows_, local_slack() + path_rows_[r].slack) = path_rows_[r].sign;
        }
      }
    }
  }
  MatrixMap T = terminal_jacobian_mut();
  for (std::size_t r = 0; r < terminal_rows_.size(); ++r) {
    const int row = static_cast<int>(r);
    for (int i = 0; i < nx_; ++i) declare_terminal_entry(row, local_next_state() + i);
    if (terminal_rows_[r].slack >= 0) {
      declare_terminal_entry(row, local_slack() + terminal_rows_[r].slack);
      T(row, local_slack() + terminal_rows_[r].slack) = terminal_rows_[r].sign;
    }
  }
  // Hessian: the cost's blocks, then the method's (the order of today's pattern: the cost's
  // point blocks, x_N's, the path rows', the dynamics', the slacks' diagonals).
  const int points = 1 + extra_ / nx_;
  point_vars_.clear();
  for (int j = 0; j < points; ++j) point_vars_.push_back(point_and_control(local_point(j)));
  terminal_vars_.clear();
  for (int i = 0; i < nx_; ++i) terminal_vars_.push_back(i);
  for (int k = 0; k < N_; ++k)
    for (int j = 0; j < points; ++j)
      if (cost_weight(j) != 0.0) declare_hessian_block(k, point_vars_[static_cast<std::size_t>(j)]);
  declare_hessian_block(N_, terminal_vars_);
  for (int k = 0; k < N_ && !path_rows_.empty(); ++k)
    for (int j = 0; j < path_points_; ++j) declare_hessian_block(k, point_vars_[static_cast<std::size_t>(j)]);
  for (int k = 0; k < N_; ++k) dynamics_hessian_structure(k);
  for (int k = 0; k < N_; ++k)
    for (int j = 0; j < nsl_; ++j) declare_hessian_block(k, {local_slack() + j});
  finish_stage_setup();

  const int nz = nx_ + nu_;
  cost_H_.setZero(nz, nz);
}

void Transcription::add_lower(MatrixMap block, const std::vector<Index>& vars, const Matrix& H, double scale) {
  const Index n = static_cast<Index>(vars.size()), ldb = block.outerStride(), ldh = H.outerStride();
  const Index* v = vars.data();
  double* out = block.data();
  const double* h = H.data();
  for (Index b = 0; b < n; ++b) {  // column b of H's lower triangle into column v[b] of the block
    double* column = out + v[b] * ldb;
    const double* hb = h + b * ldh;
    for (Index a = b; a < n; ++a) column[v[a]] += scale * hb[a];
  }
}

void Transcription::set_initial_state(ConstVectorRef x0, ConstVectorRef u_prev) {
  w_lb_.head(nx_) = x0;
  w_ub_.head(nx_) = x0;
  if (rate_rows_ > 0) {
    g_lb_.segment(dyn_rows_, nu_) = u_prev + problem_.du_min;
    g_ub_.segment(dyn_rows_, nu_) = u_prev + problem_.du_max;
  }
}

void Transcription::initial_guess(InitialGuess guess, const Vector* previous, Vector& w0) const {
  w0.resize(nw_);
  const bool can_shift = guess == InitialGuess::Shift && previous != nullptr && previous->size() == nw_;
  if (can_shift) {
    // Stage k takes stage k+1's block; the last interval and x_N keep their values.
    for (int k = 0; k + 1 < N_; ++k)
      w0.segment(state_offset(k), stage_size_) = previous->segment(state_offset(k + 1), stage_size_);
    w0.segment(state_offset(N_ - 1), stage_size_ + nx_) =
        previous->segment(state_offset(N_ - 1), stage_size_ + nx_);
  } else if (guess == InitialGuess::Zeros) {
    w0.setZero();
  } else if (guess == InitialGuess::Rollout) {
    rollout_guess(w0);
  } else {
    const int points = 1 + extra_ / nx_;
    for (int k = 0; k <= N_; ++k) {
      for (int j = 0; j < (k < N_ ? points : 1); ++j)
        w0.segment(state_offset(k) + static_cast<Index>(j) * nx_, nx_) = reference_state(k);
      if (k < N_) {
        w0.segment(control_offset(k), nu_) = reference_control(k);
        w0.segment(slack_offset(k), nsl_).setZero();
      }
    }
  }
  w0.head(nx_) = w_lb_.head(nx_);
}

bool Transcription::rollout(ConstVectorRef x, ConstVectorRef u, double fraction, VectorRef x_end) const {
  const int steps = std::max(1, static_cast<int>(std::ceil(4.0 * fraction)));
  return problem_.model->rk4(x, u, fraction * problem_.Ts, steps, x_end) && x_end.allFinite();
}

void Transcription::rollout_guess(Vector& w0) const {
  roll_x_.resize(nx_);
  roll_u_.resize(nu_);
  roll_next_.resize(nx_);
  roll_x_ = w_lb_.head(nx_);
  const auto clip_state = [&](Vector& x) { x = x.cwiseMax(problem_.x_min).cwiseMin(problem_.x_max); };
  for (int k = 0; k < N_; ++k) {
    // u_k: the reference, within the rate window around u_{k-1} (u_0's: around the previous
    // input, as set_initial_state bounds it), then within the input bounds, which win.
    for (int i = 0; i < nu_; ++i) {
      double v = reference_control(k)[i];
      if (rate_rows_ > 0) {
        const double lo = k == 0 ? g_lb_[dyn_rows_ + i] : roll_u_[i] + problem_.du_min[i];
        const double hi = k == 0 ? g_ub_[dyn_rows_ + i] : roll_u_[i] + problem_.du_max[i];
        if (lo <= hi) v = std::clamp(v, lo, hi);
      }
      roll_u_[i] = std::clamp(v, problem_.u_min[i], problem_.u_max[i]);
    }
    w0.segment(state_offset(k), nx_) = roll_x_;
    w0.segment(control_offset(k), nu_) = roll_u_;
    w0.segment(slack_offset(k), nsl_).setZero();
    for (int j = 0; j < extra_states(); ++j) {
      auto point = w0.segment(extra_state_offset(k, j), nx_);
      if (rollout(roll_x_, roll_u_, extra_state_time(j), roll_next_)) {
        clip_state(roll_next_);
        point = roll_next_;
      } else {
        point = roll_x_;
      }
    }
    // A rollout that leaves the finite numbers holds its last state.
    if (rollout(roll_x_, roll_u_, 1.0, roll_next_)) {
      roll_x_ = roll_next_;
      clip_state(roll_x_);
    }
  }
  w0.segment(state_offset(N_), nx_) = roll_x_;
}

void Transcription::trajectory(const Vector& w, Matrix& X, Matrix& U) const {
  X.resize(N_ + 1, nx_);
  U.resize(N_, nu_);
  for (int k = 0; k <= N_; ++k) X.row(k) = state(w, k).transpose();
  for (int k = 0; k < N_; ++k) U.row(k) = control(w, k).transpose();
}

bool Transcription::eval_objective(ConstVectorRef w, double& f) {
  const int points = 1 + extra_ / nx_;
  const double* wd = w.data();
  f = 0.0;
  for (int k = 0; k < N_; ++k) {
    const double input_cost = weighted_difference(problem_.R, r_diag_, wd + control_offset(k),
                                                  reference_control(k).data(), du_.data(), ru_.data());
    for (int j = 0; j < points; ++j) {
      const double weight = cost_weight(j);
      if (weight == 0.0) continue;
      const Index xo = j == 0 ? state_offset(k) : extra_state_offset(k, j - 1);
      const double state_cost =
          weighted_difference(problem_.Q, q_diag_, wd + xo, reference_state(k).data(), dx_.data(), qx_.data());
      f += weight * (state_cost + input_cost);
    }
  }
  f += weighted_difference(problem_.QN, qn_diag_, wd + state_offset(N_), reference_state(N_).data(), dx_.data(),
                           qx_.data());
  for (int k = 0; k < N_ && nsl_ > 0; ++k) {
    const auto s = w.segment(slack_offset(k), nsl_);
    f += problem_.soft_l1 * s.sum() + problem_.soft_l2 * s.squaredNorm();
  }
  return std::isfinite(f);
}

bool Transcription::eval_gradient(ConstVectorRef w, VectorRef grad) {
  const int points = 1 + extra_ / nx_;
  const double* wd = w.data();
  double* gd = grad.data();
  grad.setZero();
  for (int k = 0; k < N_; ++k) {
    const Index uo = control_offset(k);
    (void)weighted_difference(problem_.R, r_diag_, wd + uo, reference_control(k).data(), du_.data(), ru_.data());
    for (int j = 0; j < points; ++j) {
      const double weight = cost_weight(j);
      if (weight == 0.0) continue;
      const Index xo = j == 0 ? state_offset(k) : extra_state_offset(k, j - 1);
      (void)weighted_difference(problem_.Q, q_diag_, wd + xo, reference_state(k).data(), dx_.data(), qx_.data());
      const double two_w = 2.0 * weight;
      for (Index i = 0; i < nx_; ++i) gd[xo + i] += two_w * qx_[i];
      for (Index i = 0; i < nu_; ++i) gd[uo + i] += two_w * ru_[i];
    }
  }
  const Index xN = state_offset(N_);
  (void)weighted_difference(problem_.QN, qn_diag_, wd + xN, reference_state(N_).data(), dx_.data(), qx_.data());
  for (Index i = 0; i < nx_; ++i) gd[xN + i] += 2.0 * qx_[i];
  for (int k = 0; k < N_ && nsl_ > 0; ++k)
    grad.segment(slack_offset(k), nsl_).array() =
        problem_.soft_l1 + 2.0 * problem_.soft_l2 * w.segment(slack_offset(k), nsl_).array();
  return detail::all_finite(grad.data(), grad.size());
}

bool Transcription::eval_constraints(ConstVectorRef w, VectorRef g) {
  bool ok = true;
  for (int k = 0; k < N_; ++k) ok = eval_dynamics(k, w, g.segment(k * block_rows_, dyn_rows_)) && ok;
  return eval_other_rows(w, g.data()) && ok;
}

bool Transcription::eval_other_rows(ConstVectorRef w, double* g) {
  bool ok = true;
  for (int k = 0; k < N_; ++k) {
    const Index row0 = k * block_rows_;
    for (Index i = 0; i < rate_rows_; ++i)
      g[row0 + dyn_rows_ + i] = w[control_offset(k) + i] - (k > 0 ? w[control_offset(k - 1) + i] : 0.0);
    for (std::size_t r = 0; r < soft_rows_.size(); ++r) {
      const SoftRow& row = soft_rows_[r];
      g[row0 + soft_row_offset() + static_cast<Index>(r)] =
          w[soft_row_state(k, row)] + row.sign * w[slack_offset(k) + row.slack];
    }
    for (int j = 0; j < path_points_ && !path_rows_.empty(); ++j)
      ok = eval_nonlinear_rows(problem_.path, path_rows_, w.segment(point_offset(k, j), nx_),
                               w.segment(control_offset(k), nu_), w.data() + slack_offset(k),
                               g + row0 + path_row_offset(j)) && ok;
  }
  if (!terminal_rows_.empty())
    ok = eval_nonlinear_rows(problem_.terminal, terminal_rows_, w.segment(state_offset(N_), nx_), u_zero_,
                             w.data() + slack_offset(N_ - 1), g + terminal_row_offset()) && ok;
  return ok;
}

bool Transcription::eval_nonlinear_rows(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows,
                                        ConstVectorRef x, ConstVectorRef u, const double* s, double* g) {
  auto y = h_.head(c.size());
  const bool ok = c.function->eval(x, u, y);
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const NonlinearRow& row = rows[r];
    g[r] = y[row.output] + (row.slack >= 0 ? row.sign * s[row.slack] : 0.0);
  }
  return ok;
}

bool Transcription::eval_nonlinear_jacobian(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows,
                                            ConstVectorRef x, ConstVectorRef u, bool with_u, MatrixMap J, Index row0,
                                            Index x_col) {
  auto y = h_.head(c.size());
  auto Jh = h_J_.topRows(c.size());
  const bool ok = c.function->jacobian(x, u, y, Jh);
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const Index row = row0 + static_cast<Index>(r);
    const int output = rows[r].output;
    for (int i = 0; i < nx_; ++i) J(row, x_col + i) = Jh(output, i);
    for (int i = 0; i < nu_ && with_u; ++i) J(row, local_control() + i) = Jh(output, nx_ + i);
  }
  return ok;
}

bool Transcription::add_nonlinear_hessian(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows,
                                          ConstVectorRef x, ConstVectorRef u, const double* lambda,
                                          const std::vector<Index>& vars, MatrixMap H) {
  // The rows of one output (a soft row's two sides) share its second derivatives.
  auto weights = h_lambda_.head(c.size());
  weights.setZero();
  for (std::size_t r = 0; r < rows.size(); ++r) weights[rows[r].output] += lambda[r];
  if (weights.cwiseAbs().maxCoeff() == 0.0) return true;
  const bool ok = c.function->hessian(x, u, weights, h_H_);
  add_lower(H, vars, h_H_, 1.0);  // over x, then u (the terminal block: x only)
  return ok;
}

bool Transcription::eval_blocks(ConstVectorRef w, const BlockRequest& request) {
  bool ok = true;
  if (request.jacobian) {
    for (int k = 0; k < N_; ++k) {
      if (request.constraints != nullptr) {
        ok = eval_dynamics_and_jacobian(k, w, Eigen::Map<Vector>(request.constraints + k * block_rows_, dyn_rows_),
                                        dynamics_jacobian_mut(k)) && ok;
      } else {
        ok = eval_dynamics_jacobian(k, w, dynamics_jacobian_mut(k)) && ok;
      }
      for (int j = 0; j < path_points_ && !path_rows_.empty(); ++j)
        ok = eval_nonlinear_jacobian(problem_.path, path_rows_, w.segment(point_offset(k, j), nx_),
                                     w.segment(control_offset(k), nu_), true, row_jacobian_mut(k),
                                     path_row_offset(j) - dyn_rows_, local_point(j)) && ok;
    }
    if (!terminal_rows_.empty())
      ok = eval_nonlinear_jacobian(problem_.terminal, terminal_rows_, w.segment(state_offset(N_), nx_), u_zero_, false,
                                   terminal_jacobian_mut(), 0, local_next_state()) && ok;
    if (request.constraints != nullptr) ok = eval_other_rows(w, request.constraints) && ok;
  }
  // Without multipliers (Gauss-Newton) the blocks are the quadratic cost's Hessian alone, the same
  // at every w: kept from the last such request with the same obj_factor.
  const bool cost_only = request.lambda == nullptr;
  if (request.hessian && !(cost_only && cost_hessian_kept_ && request.obj_factor == kept_obj_factor_)) {
    cost_hessian_kept_ = false;
    // The contributions in a fixed order (the cost, then the dynamics, then the path and terminal
    // rows), each into the lower triangles; mirrored at the end.
    clear_hessian_blocks();
    const double obj_factor = request.obj_factor;
    const int points = 1 + extra_ / nx_;
    cost_H_.topLeftCorner(nx_, nx_) = problem_.Q;
    cost_H_.bottomRightCorner(nu_, nu_) = problem_.R;
    for (int k = 0; k < N_; ++k) {
      MatrixMap H = hessian_block_mut(k);
      for (int j = 0; j < points; ++j) {
        const double weight = cost_weight(j);
        if (weight != 0.0) add_lower(H, point_vars_[static_cast<std::size_t>(j)], cost_H_, 2.0 * weight * obj_factor);
      }
      for (int j = 0; j < nsl_; ++j) H(local_slack() + j, local_slack() + j) += 2.0 * problem_.soft_l2 * obj_factor;
    }
    add_lower(hessian_block_mut(N_), terminal_vars_, problem_.QN, 2.0 * obj_factor);
    if (request.lambda != nullptr) {
      const Eigen::Map<const Vector> lambda(request.lambda, ng_);
      for (int k = 0; k < N_; ++k)
        ok = eval_dynamics_hessian(k, w, lambda.segment(constraint_offset(k), dyn_rows_), hessian_block_mut(k)) && ok;
      for (int k = 0; k < N_ && !path_rows_.empty(); ++k)
        for (int j = 0; j < path_points_; ++j)
          ok = add_nonlinear_hessian(problem_.path, path_rows_, w.segment(point_offset(k, j), nx_),
                                     w.segment(control_offset(k), nu_),
                                     request.lambda + constraint_offset(k) + path_row_offset(j),
                                     point_vars_[static_cast<std::size_t>(j)], hessian_block_mut(k)) && ok;
      if (!terminal_rows_.empty())
        ok = add_nonlinear_hessian(problem_.terminal, terminal_rows_, w.segment(state_offset(N_), nx_), u_zero_,
                                   request.lambda + terminal_row_offset(), terminal_vars_, hessian_block_mut(N_)) && ok;
    }
    mirror_hessian_blocks();
    cost_hessian_kept_ = cost_only;
    kept_obj_factor_ = request.obj_factor;
  }
  return ok;
}

}  // namespace nmpc
