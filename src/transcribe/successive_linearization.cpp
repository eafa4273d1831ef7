#include "nmpc/transcribe/successive_linearization.hpp"

namespace nmpc {

LinearizationUpdate parse_linearization_update(const std::string& word) {
  if (word == "full") return LinearizationUpdate::Full;
  if (word == "shift") return LinearizationUpdate::Shift;
  throw SetupError("must be \"full\" or \"shift\", got \"" + word + "\"");
}

LinearizationPoint parse_linearization_point(const std::string& word) {
  if (word == "same-index") return LinearizationPoint::SameIndex;
  if (word == "time-shifted") return LinearizationPoint::TimeShifted;
  throw SetupError("must be \"same-index\" or \"time-shifted\", got \"" + word + "\"");
}

const char* to_string(LinearizationUpdate update) { return update == LinearizationUpdate::Full ? "full" : "shift"; }
const char* to_string(LinearizationPoint point) {
  return point == LinearizationPoint::SameIndex ? "same-index" : "time-shifted";
}

namespace {

OcpProblem completed(OcpProblem p) {
  p.fill_defaults();
  p.validate();
  return p;
}

}  // namespace

SuccessiveLinearization::SuccessiveLinearization(const OcpProblem& problem,
                                                 const SuccessiveLinearizationOptions& options)
    : problem_(completed(problem)),
      options_(options),
      nx_(problem_.nx()),
      nu_(problem_.nu()),
      N_(problem_.N),
      augmented_(problem_.has_rate_bounds()),
      zoh_(problem_.nx(), problem_.nu()) {
  const Index nxa = nx_ + (augmented_ ? nu_ : 0);
  if (problem_.soft_state_bounds) soft_states_ = problem_.bounded_states();
  else boxed_states_ = problem_.bounded_states();
  ns_ = static_cast<int>(soft_states_.size());
  path_rows_ = problem_.path.rows(0);
  terminal_rows_ = problem_.terminal.rows(0);
  path_on_input_ = problem_.path.size() > 0 ? problem_.path.depends_on_input() : std::vector<bool>{};
  dims_ = OcpQpDims::uniform(N_, nxa, nu_, true);
  for (int k = 0; k <= N_; ++k) {
    // Stage k's inputs: u_k (k < N), the slacks of x_k's soft bounds (k >= 1), then the slacks
    // of the soft path rows (k < N) or of the soft terminal rows (k = N).
    const int slacks = k >= 1 ? ns_ : 0;
    dims_.nu[k] = (k < N_ ? nu_ : 0) + slacks + nonlinear_slacks(k);
    // x_0 is data; of the others only the states with a finite bound are boxes (an infinite one
    // would still be a row of the condensed QP and of the elastic QP); the augmented part never is.
    dims_.nbx[k] = k == 0 ? 0 : static_cast<Index>(boxed_states_.size());
    dims_.nbu[k] = dims_.nu[k];
    dims_.ng[k] = (augmented_ && k < N_ ? nu_ : 0) + 2 * slacks + nonlinear_rows(k);
  }
  dims_.validate();
  Ad_.assign(N_, Matrix::Zero(nx_, nx_));
  Bd_.assign(N_, Matrix::Zero(nx_, nu_));
  fd_.assign(N_, Vector::Zero(nx_));
  X_star_.setZero(N_ + 1, nx_);
  U_star_.setZero(N_, nu_);
  xdot_.setZero(nx_);
  xb_.setZero(nx_);
  ub_.setZero(nu_);
  J_.setZero(nx_, nx_ + nu_);
  X_lin_.setZero(N_ + 1, nx_);
  U_lin_.setZero(N_, nu_);
  const int ny = std::max(problem_.path.size(), problem_.terminal.size());
  h_.setZero(ny);
  h_J_.setZero(ny, nx_ + nu_);
  u_zero_.setZero(nu_);
  xs_ref_.assign(static_cast<std::size_t>(N_) + 1, problem_.xs);
  us_ref_.assign(static_cast<std::size_t>(N_), problem_.us);
  if (!problem_.reference.empty()) {
    Matrix Xs, Us;
    problem_.reference_preview(0.0, Xs, Us);
    set_reference(Xs, Us);
  }
}

int SuccessiveLinearization::nonlinear_slacks(int k) const {
  return k < N_ ? problem_.path.soft_count() : problem_.terminal.soft_count();
}

int SuccessiveLinearization::nonlinear_rows(int k) const {
  return static_cast<int>(k < N_ ? path_rows_.size() : terminal_rows_.size());
}

void SuccessiveLinearization::set_reference(const Matrix& Xs, const Matrix& Us) {
  store_stage_reference(Xs, Us, xs_ref_, us_ref_);
}

bool SuccessiveLinearization::linearize(int k, ConstVectorRef xb, ConstVectorRef ub) {
  X_lin_.row(k) = xb.transpose();
  U_lin_.row(k) = ub.transpose();
  if (!problem_.model->jacobian(xb, ub, xdot_, J_)) return false;
  // Affine term e = f(xb, ub) - A xb - B ub, kept in xdot_.
  xdot_.noalias() -= J_.leftCols(nx_) * xb;
  xdot_.noalias() -= J_.rightCols(nu_) * ub;
  return zoh_.discretize(J_.leftCols(nx_), J_.rightCols(nu_), xdot_, problem_.Ts, Ad_[k], Bd_[k], fd_[k]);
}

bool SuccessiveLinearization::prepare(ConstVectorRef x0, ConstVectorRef u_prev, OcpQp& qp) {
  bool ok = true;
  if (!have_solution_) {
    for (int k = 0; k < N_; ++k) ok = linearize(k, x0, reference_control(0)) && ok;
  } else if (options_.update == LinearizationUpdate::Full || solves_since_reset_ == 1) {
    for (int k = 0; k < N_; ++k) {
      if (options_.point == LinearizationPoint::SameIndex) {
        xb_ = X_star_.row(k).transpose();
        ub_ = U_star_.row(k).transpose();
      } else {
        xb_ = X_star_.row(k + 1).transpose();
        ub_ = U_star_.row(std::min(k + 1, N_ - 1)).transpose();
      }
      ok = linearize(k, xb_, ub_) && ok;
    }
  } else {
    // Shift: stage k takes stage k+1's model, the last stage is linearized anew.
    for (int k = 0; k + 1 < N_; ++k) {
      Ad_[k].swap(Ad_[k + 1]);
      Bd_[k].swap(Bd_[k + 1]);
      fd_[k].swap(fd_[k + 1]);
      X_lin_.row(k) = X_lin_.row(k + 1);
      U_lin_.row(k) = U_lin_.row(k + 1);
    }
    const int row = options_.point == LinearizationPoint::SameIndex ? N_ - 1 : N_;
    xb_ = X_star_.row(row).transpose();
    ub_ = U_star_.row(N_ - 1).transpose();
    ok = linearize(N_ - 1, xb_, ub_);
  }

  // The terminal rows are linearized at the last solution's x_N, or at x0.
  if (have_solution_) X_lin_.row(N_) = X_star_.row(N_);
  else X_lin_.row(N_) = x0.transpose();

  // The QP: cost 1/2 z'Hz + h'z equal to the problem's quadratic cost up to a constant.
  const Matrix& Q = problem_.Q;
  const Matrix& R = problem_.R;
  for (int k = 0; k <= N_; ++k) {
    const Matrix& W = k < N_ ? Q : problem_.QN;
    const int nuk = k < N_ ? nu_ : 0;              // real inputs of stage k
    const int slacks = k >= 1 ? ns_ : 0;
    qp.Q[k].setZero();
    qp.Q[k].topLeftCorner(nx_, nx_) = 2.0 * W;
    qp.q[k].setZero();
    qp.q[k].head(nx_).noalias() = -2.0 * (W * reference_state(k));
    qp.S[k].setZero();
    qp.R[k].setZero();
    qp.r[k].setZero();
    if (k < N_) {
      qp.R[k].topLeftCorner(nu_, nu_) = 2.0 * R;
      qp.r[k].head(nu_).noalias() = -2.0 * (R * reference_control(k));
      for (int i = 0; i < nu_; ++i) qp.idxbu[k][i] = i;
      qp.lbu[k].head(nu_) = problem_.u_min;
      qp.ubu[k].head(nu_) = problem_.u_max;
      fill_stage_dynamics(k, qp);
    }
    if (k > 0) {
      for (std::size_t j = 0; j < boxed_states_.size(); ++j) {
        const int i = boxed_states_[j];
        qp.idxbx[k][j] = i;
        qp.lbx[k][static_cast<Index>(j)] = problem_.x_min[i];
        qp.ubx[k][static_cast<Index>(j)] = problem_.x_max[i];
      }
    }
    qp.C[k].setZero();
    qp.D[k].setZero();
    int row = 0;
    if (augmented_ && k < N_) {
      // u_k - u_{k-1}: D = I on u_k, C = -I on the state's copy of u_{k-1}.
      qp.C[k].block(0, nx_, nu_, nu_).setIdentity();
      qp.C[k].block(0, nx_, nu_, nu_) *= -1.0;
      qp.D[k].block(0, 0, nu_, nu_).setIdentity();
      qp.lg[k].head(nu_) = problem_.du_min;
      qp.ug[k].head(nu_) = problem_.du_max;
      row = nu_;
    }
    // Soft bounds: x_i + s_i >= x_min_i and x_i - s_i <= x_max_i, s_i >= 0 at l1 s + l2 s^2.
    for (int j = 0; j < slacks; ++j) {
      const int i = soft_states_[j], col = nuk + j;
      qp.R[k](col, col) = 2.0 * problem_.soft_l2;
      qp.r[k][col] = problem_.soft_l1;
      qp.idxbu[k][col] = col;
      qp.lbu[k][col] = 0.0;
      qp.ubu[k][col] = kInf;
      qp.C[k](row + j, i) = 1.0;
      qp.D[k](row + j, col) = 1.0;
      qp.lg[k][row + j] = problem_.x_min[i];
      qp.ug[k][row + j] = kInf;
      qp.C[k](row + slacks + j, i) = 1.0;
      qp.D[k](row + slacks + j, col) = -1.0;
      qp.lg[k][row + slacks + j] = -kInf;
      qp.ug[k][row + slacks + j] = problem_.x_max[i];
    }
    ok = fill_nonlinear_rows(k, row + 2 * slacks, nuk + slacks, qp) && ok;
  }
  qp.x0.head(nx_) = x0;
  if (augmented_) qp.x0.tail(nu_) = u_prev;
  return ok;
}

bool SuccessiveLinearization::fill_nonlinear_rows(int k, int row0, int slack0, OcpQp& qp) {
  // h(x, u) ~ h(xb, ub) + J_x (x - xb) + J_u (u - ub) at the dynamics' linearization point: rows
  // C = J_x, D = J_u (+ sign on the slack column), the constants moved into the bounds.
  const bool terminal = k == N_;
  const NonlinearConstraints& c = terminal ? problem_.terminal : problem_.path;
  const std::vector<NonlinearRow>& rows = terminal ? terminal_rows_ : path_rows_;
  if (rows.empty()) return true;
  xb_ = X_lin_.row(k).transpose();
  if (terminal) ub_ = u_zero_;
  else ub_ = U_lin_.row(k).transpose();
  auto y = h_.head(c.size());
  auto J = h_J_.topRows(c.size());
  const bool ok = c.function->jacobian(xb_, ub_, y, J);
  if (!ok) {
    // Not finite at this point (a square root at zero, say): the rows carry no numbers into the
    // QP, which prepare() reports as unusable.
    y.setZero();
    J.setZero();
  }
  for (int j = 0; j < nonlinear_slacks(k); ++j) {
    const int col = slack0 + j;
    qp.R[k](col, col) = 2.0 * problem_.soft_l2;
    qp.r[k][col] = problem_.soft_l1;
    qp.idxbu[k][col] = col;
    qp.lbu[k][col] = 0.0;
    qp.ubu[k][col] = kInf;
  }
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const NonlinearRow& nr = rows[r];
    const int row = row0 + static_cast<int>(r);
    qp.C[k].row(row).head(nx_) = J.row(nr.output).head(nx_);
    double constant = y[nr.output] - J.row(nr.output).head(nx_).dot(xb_);
    if (!terminal) {
      qp.D[k].row(row).head(nu_) = J.row(nr.output).tail(nu_);
      constant -= J.row(nr.output).tail(nu_).dot(ub_);
    }
    if (nr.slack >= 0) qp.D[k](row, slack0 + nr.slack) = nr.sign;
    // At stage 0 a row on x alone acts on data (the measured state): not imposed.
    const bool imposed = k > 0 || path_on_input_[static_cast<std::size_t>(nr.output)];
    qp.lg[k][row] = ok ? c.row_lower(nr, imposed) - constant : -kInf;
    qp.ug[k][row] = ok ? c.row_upper(nr, imposed) - constant : kInf;
  }
  return ok;
}

void SuccessiveLinearization::fill_stage_dynamics(int k, OcpQp& qp) const {
  qp.A[k].setZero();
  qp.A[k].topLeftCorner(nx_, nx_) = Ad_[k];
  qp.B[k].setZero();  // slack columns stay zero: slacks do not act on the dynamics
  qp.B[k].topLeftCorner(nx_, nu_) = Bd_[k];
  qp.b[k].setZero();
  qp.b[k].head(nx_) = fd_[k];
  if (augmented_) qp.B[k].block(nx_, 0, nu_, nu_).setIdentity();  // the state carries u_k to stage k+1
}

void SuccessiveLinearization::accept(const OcpQpSolution& solution) {
  for (int k = 0; k <= N_; ++k) X_star_.row(k) = solution.x[k].head(nx_).transpose();
  for (int k = 0; k < N_; ++k) U_star_.row(k) = solution.u[k].head(nu_).transpose();
  have_solution_ = true;
  ++solves_since_reset_;
}

void SuccessiveLinearization::reject() {
  have_solution_ = false;
  solves_since_reset_ = 0;
}

}  // namespace nmpc
