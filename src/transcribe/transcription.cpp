#include "nmpc/transcribe/transcription.hpp"

#include <cmath>

namespace nmpc {

InitialGuess parse_initial_guess(const std::string& word) {
  if (word == "shift") return InitialGuess::Shift;
  if (word == "zeros") return InitialGuess::Zeros;
  if (word == "reference") return InitialGuess::Reference;
  throw SetupError("initial guess must be \"shift\", \"zeros\" or \"reference\", got \"" + word + "\"");
}

const char* to_string(InitialGuess guess) {
  switch (guess) {
    case InitialGuess::Shift: return "shift";
    case InitialGuess::Zeros: return "zeros";
    case InitialGuess::Reference: return "reference";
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
    g_lb_[g] = imposed && row.has_lower() ? c.lower[row.output] : -kInf;
    g_ub_[g] = imposed && row.has_upper() ? c.upper[row.output] : kInf;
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

void Transcription::finish_setup() {
  // Jacobian: interval by interval, the method's dynamics entries, then the rate entries.
  std::vector<std::pair<int, Index>> entries;
  jac_stage_start_.resize(N_);
  jac_linear_start_.resize(N_);
  for (int k = 0; k < N_; ++k) {
    const int row0 = k * static_cast<int>(block_rows_);
    jac_stage_start_[k] = jac_.nnz();
    entries.clear();
    dynamics_jacobian_structure(k, entries);
    for (const auto& [r, c] : entries) jac_.push(row0 + r, static_cast<int>(c));
    jac_linear_start_[k] = jac_.nnz();
    for (int i = 0; i < rate_rows_; ++i) {
      jac_.push(row0 + dyn_rows_ + i, static_cast<int>(control_offset(k) + i));
      if (k > 0) jac_.push(row0 + dyn_rows_ + i, static_cast<int>(control_offset(k - 1) + i));
    }
    for (std::size_t r = 0; r < soft_rows_.size(); ++r) {
      const int row = row0 + static_cast<int>(soft_row_offset() + static_cast<Index>(r));
      jac_.push(row, static_cast<int>(soft_row_state(k, soft_rows_[r])));
      jac_.push(row, static_cast<int>(slack_offset(k) + soft_rows_[r].slack));
    }
    // A path row of point j: dense in (point state, u_k), and its slack.
    for (int j = 0; j < path_points_; ++j) {
      for (std::size_t r = 0; r < path_rows_.size(); ++r) {
        const int row = row0 + static_cast<int>(path_row_offset(j) + static_cast<Index>(r));
        for (int i = 0; i < nx_; ++i) jac_.push(row, static_cast<int>(point_offset(k, j) + i));
        for (int i = 0; i < nu_; ++i) jac_.push(row, static_cast<int>(control_offset(k) + i));
        if (path_rows_[r].slack >= 0) jac_.push(row, static_cast<int>(slack_offset(k) + path_rows_[r].slack));
      }
    }
  }
  jac_terminal_start_ = jac_.nnz();
  for (std::size_t r = 0; r < terminal_rows_.size(); ++r) {
    const int row = static_cast<int>(terminal_row_offset() + static_cast<Index>(r));
    for (int i = 0; i < nx_; ++i) jac_.push(row, static_cast<int>(state_offset(N_) + i));
    if (terminal_rows_[r].slack >= 0) jac_.push(row, static_cast<int>(slack_offset(N_ - 1) + terminal_rows_[r].slack));
  }
  // Hessian: the cost's blocks, then the method's.
  cost_tables_.assign(N_, {});
  const int points = 1 + extra_ / nx_;
  for (int k = 0; k < N_; ++k) {
    cost_tables_[k].resize(points);
    for (int j = 0; j < points; ++j) {
      if (cost_weight(j) == 0.0) continue;
      std::vector<Index> vars;
      const Index xo = j == 0 ? state_offset(k) : extra_state_offset(k, j - 1);
      for (int i = 0; i < nx_; ++i) vars.push_back(xo + i);
      for (int i = 0; i < nu_; ++i) vars.push_back(control_offset(k) + i);
      cost_tables_[k][j] = hessian_block(vars);
    }
  }
  std::vector<Index> terminal;
  for (int i = 0; i < nx_; ++i) terminal.push_back(state_offset(N_) + i);
  terminal_table_ = hessian_block(terminal);
  path_tables_.assign(path_rows_.empty() ? 0 : N_, {});
  for (int k = 0; k < N_ && !path_rows_.empty(); ++k) {
    for (int j = 0; j < path_points_; ++j) {
      std::vector<Index> vars;
      for (int i = 0; i < nx_; ++i) vars.push_back(point_offset(k, j) + i);
      for (int i = 0; i < nu_; ++i) vars.push_back(control_offset(k) + i);
      path_tables_[k].push_back(hessian_block(vars));
    }
  }
  for (int k = 0; k < N_; ++k) dynamics_hessian_structure(k);
  slack_hess_.clear();
  for (int k = 0; k < N_; ++k)
    for (int j = 0; j < nsl_; ++j) slack_hess_.push_back(hessian_block({slack_offset(k) + j})(0, 0));

  const int nz = nx_ + nu_;
  cost_H_.setZero(nz, nz);
}

Eigen::MatrixXi Transcription::hessian_block(const std::vector<Index>& vars) {
  const int n = static_cast<int>(vars.size());
  Eigen::MatrixXi table = Eigen::MatrixXi::Constant(n, n, -1);
  for (int a = 0; a < n; ++a) {
    for (int b = 0; b <= a; ++b) {
      const auto key = std::make_pair(vars[a], vars[b]);  // vars increase, so row >= col
      auto it = hess_index_.find(key);
      if (it == hess_index_.end()) {
        it = hess_index_.emplace(key, static_cast<int>(hess_.nnz())).first;
        hess_.push(static_cast<int>(vars[a]), static_cast<int>(vars[b]));
      }
      table(a, b) = it->second;
    }
  }
  return table;
}

void Transcription::add_block(const Eigen::MatrixXi& table, const Matrix& H, double scale,
                              VectorRef values) {
  for (Index a = 0; a < table.rows(); ++a)
    for (Index b = 0; b <= a; ++b) values[table(a, b)] += scale * H(a, b);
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

void Transcription::trajectory(const Vector& w, Matrix& X, Matrix& U) const {
  X.resize(N_ + 1, nx_);
  U.resize(N_, nu_);
  for (int k = 0; k <= N_; ++k) X.row(k) = state(w, k).transpose();
  for (int k = 0; k < N_; ++k) U.row(k) = control(w, k).transpose();
}

bool Transcription::eval_objective(ConstVectorRef w, double& f) {
  const int points = 1 + extra_ / nx_;
  f = 0.0;
  for (int k = 0; k < N_; ++k) {
    du_ = w.segment(control_offset(k), nu_) - reference_control(k);
    ru_.noalias() = problem_.R * du_;
    const double input_cost = du_.dot(ru_);
    for (int j = 0; j < points; ++j) {
      const double weight = cost_weight(j);
      if (weight == 0.0) continue;
      const Index xo = j == 0 ? state_offset(k) : extra_state_offset(k, j - 1);
      dx_ = w.segment(xo, nx_) - reference_state(k);
      qx_.noalias() = problem_.Q * dx_;
      f += weight * (dx_.dot(qx_) + input_cost);
    }
  }
  dx_ = w.segment(state_offset(N_), nx_) - reference_state(N_);
  qx_.noalias() = problem_.QN * dx_;
  f += dx_.dot(qx_);
  for (int k = 0; k < N_ && nsl_ > 0; ++k) {
    const auto s = w.segment(slack_offset(k), nsl_);
    f += problem_.soft_l1 * s.sum() + problem_.soft_l2 * s.squaredNorm();
  }
  return std::isfinite(f);
}

bool Transcription::eval_gradient(ConstVectorRef w, VectorRef grad) {
  const int points = 1 + extra_ / nx_;
  grad.setZero();
  for (int k = 0; k < N_; ++k) {
    du_ = w.segment(control_offset(k), nu_) - reference_control(k);
    for (int j = 0; j < points; ++j) {
      const double weight = cost_weight(j);
      if (weight == 0.0) continue;
      const Index xo = j == 0 ? state_offset(k) : extra_state_offset(k, j - 1);
      dx_ = w.segment(xo, nx_) - reference_state(k);
      grad.segment(xo, nx_).noalias() += (2.0 * weight) * (problem_.Q * dx_);
      grad.segment(control_offset(k), nu_).noalias() += (2.0 * weight) * (problem_.R * du_);
    }
  }
  dx_ = w.segment(state_offset(N_), nx_) - reference_state(N_);
  grad.segment(state_offset(N_), nx_).noalias() += 2.0 * (problem_.QN * dx_);
  for (int k = 0; k < N_ && nsl_ > 0; ++k)
    grad.segment(slack_offset(k), nsl_).array() =
        problem_.soft_l1 + 2.0 * problem_.soft_l2 * w.segment(slack_offset(k), nsl_).array();
  return grad.allFinite();
}

bool Transcription::eval_constraints(ConstVectorRef w, VectorRef g) {
  bool ok = true;
  for (int k = 0; k < N_; ++k) {
    const Index row0 = k * block_rows_;
    ok = eval_dynamics(k, w, g.segment(row0, dyn_rows_)) && ok;
    if (rate_rows_ > 0) {
      g.segment(row0 + dyn_rows_, nu_) = w.segment(control_offset(k), nu_);
      if (k > 0) g.segment(row0 + dyn_rows_, nu_) -= w.segment(control_offset(k - 1), nu_);
    }
    for (std::size_t r = 0; r < soft_rows_.size(); ++r) {
      const SoftRow& row = soft_rows_[r];
      g[row0 + soft_row_offset() + static_cast<Index>(r)] =
          w[soft_row_state(k, row)] + row.sign * w[slack_offset(k) + row.slack];
    }
    for (int j = 0; j < path_points_ && !path_rows_.empty(); ++j)
      ok = eval_nonlinear_rows(problem_.path, path_rows_, w.segment(point_offset(k, j), nx_),
                               w.segment(control_offset(k), nu_), w.data() + slack_offset(k),
                               g.data() + row0 + path_row_offset(j)) && ok;
  }
  if (!terminal_rows_.empty())
    ok = eval_nonlinear_rows(problem_.terminal, terminal_rows_, w.segment(state_offset(N_), nx_), u_zero_,
                             w.data() + slack_offset(N_ - 1), g.data() + terminal_row_offset()) && ok;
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
                                            ConstVectorRef x, ConstVectorRef u, bool with_u, double* values) {
  auto y = h_.head(c.size());
  auto J = h_J_.topRows(c.size());
  const bool ok = c.function->jacobian(x, u, y, J);
  Index pos = 0;
  for (const NonlinearRow& row : rows) {
    for (int i = 0; i < nx_; ++i) values[pos++] = J(row.output, i);
    for (int i = 0; i < nu_ && with_u; ++i) values[pos++] = J(row.output, nx_ + i);
    if (row.slack >= 0) values[pos++] = row.sign;
  }
  return ok;
}

bool Transcription::add_nonlinear_hessian(const NonlinearConstraints& c, const std::vector<NonlinearRow>& rows,
                                          ConstVectorRef x, ConstVectorRef u, const double* lambda,
                                          const Eigen::MatrixXi& table, VectorRef values) {
  // The rows of one output (a soft row's two sides) share its second derivatives.
  auto weights = h_lambda_.head(c.size());
  weights.setZero();
  for (std::size_t r = 0; r < rows.size(); ++r) weights[rows[r].output] += lambda[r];
  if (weights.cwiseAbs().maxCoeff() == 0.0) return true;
  const bool ok = c.function->hessian(x, u, weights, h_H_);
  const Index n = table.rows();  // nx + nu, or nx for the terminal block
  for (Index a = 0; a < n; ++a)
    for (Index b = 0; b <= a; ++b) values[table(a, b)] += h_H_(a, b);
  return ok;
}

bool Transcription::eval_jacobian(ConstVectorRef w, VectorRef values) {
  bool ok = true;
  for (int k = 0; k < N_; ++k) {
    ok = eval_dynamics_jacobian(k, w, values.data() + jac_stage_start_[k]) && ok;
    Index pos = jac_linear_start_[k];
    for (int i = 0; i < rate_rows_; ++i) {
      values[pos++] = 1.0;
      if (k > 0) values[pos++] = -1.0;
    }
    for (const SoftRow& row : soft_rows_) {
      values[pos++] = 1.0;
      values[pos++] = row.sign;
    }
    for (int j = 0; j < path_points_ && !path_rows_.empty(); ++j) {
      ok = eval_nonlinear_jacobian(problem_.path, path_rows_, w.segment(point_offset(k, j), nx_),
                                   w.segment(control_offset(k), nu_), true, values.data() + pos) && ok;
      pos += path_entries_;
    }
  }
  if (!terminal_rows_.empty())
    ok = eval_nonlinear_jacobian(problem_.terminal, terminal_rows_, w.segment(state_offset(N_), nx_), u_zero_, false,
                                 values.data() + jac_terminal_start_) && ok;
  return ok;
}

bool Transcription::eval_hessian(ConstVectorRef w, double obj_factor, ConstVectorRef lambda,
                                 VectorRef values) {
  values.setZero();
  const int points = 1 + extra_ / nx_;
  for (int k = 0; k < N_; ++k) {
    for (int j = 0; j < points; ++j) {
      const double weight = cost_weight(j);
      if (weight == 0.0) continue;
      cost_H_.topLeftCorner(nx_, nx_) = problem_.Q;
      cost_H_.bottomRightCorner(nu_, nu_) = problem_.R;
      add_block(cost_tables_[k][j], cost_H_, 2.0 * weight * obj_factor, values);
    }
  }
  add_block(terminal_table_, problem_.QN, 2.0 * obj_factor, values);
  for (const int v : slack_hess_) values[v] += 2.0 * problem_.soft_l2 * obj_factor;
  bool ok = true;
  for (int k = 0; k < N_; ++k)
    ok = eval_dynamics_hessian(k, w, lambda.segment(k * block_rows_, dyn_rows_), values) && ok;
  for (int k = 0; k < N_ && !path_rows_.empty(); ++k)
    for (int j = 0; j < path_points_; ++j)
      ok = add_nonlinear_hessian(problem_.path, path_rows_, w.segment(point_offset(k, j), nx_),
                                 w.segment(control_offset(k), nu_),
                                 lambda.data() + k * block_rows_ + path_row_offset(j), path_tables_[k][j], values) &&
           ok;
  if (!terminal_rows_.empty())
    ok = add_nonlinear_hessian(problem_.terminal, terminal_rows_, w.segment(state_offset(N_), nx_), u_zero_,
                               lambda.data() + terminal_row_offset(), terminal_table_, values) && ok;
  return ok && values.allFinite();
}

}  // namespace nmpc
