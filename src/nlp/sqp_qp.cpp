#include "nmpc/nlp/sqp_solver.hpp"

#include "detail/collocation_condensing.hpp"
#include "detail/sqp_internal.hpp"
#include "qp/detail/avx2_kernels.hpp"

#include <cstdio>
#include <limits>

// Notation of docs/formulation.md, "SQP". Interval k's NLP block is y_k = (x_k, c_k, u_k) (c_k the
// collocation states, empty for multiple shooting) with dynamics rows g_k(y_k, x_{k+1}) = 0 and
// Jacobian [J_x, J_c, J_u, J_next]. The unknowns (dc_k, dx_{k+1}) are as many as the rows, and
// K_k = [J_c, J_next] is invertible (-I for multiple shooting; block triangular for collocation),
// so the linearized rows give [dc_k; dx_{k+1}] = E_k (dx_k, du_k) + e_k with
// E_k = -K_k^{-1} [J_x, J_u], e_k = -K_k^{-1} g_k. The QP in (dx_k, du_k) is the full SQP QP with
// (dc_k, dx_{k+1}) substituted; its dynamics multiplier pi_k and the full QP's lambda_k satisfy
//     K_k' lambda_k = [ -(H_y dy_k + grad_y + z_c)_c ;  -pi_k ] - [J_c, J_next]' m
// (m the general rows' multipliers), the stationarity of the full QP with respect to the
// eliminated unknowns. Every number comes from the problem's stage blocks (nlp/stage_problem.hpp):
// J from dynamics_jacobian(k), H_y from hessian_block(k), the general rows (the soft-bound and
// path rows of row_jacobian(k), the terminal rows) linearized from their dense rows. The elastic
// QP is the same QP with every inequality row relaxed.

namespace nmpc {

namespace {

// From this stage size ns on, build_qp's elimination and general rows take the AVX2 kernels
// where the CPU has them (below, Eigen's coefficient-based products).
constexpr Index kWideStage = 32;

// m == s I (m square).
template <class M>
bool scaled_identity(const M& m, double s) {
  for (Index j = 0; j < m.cols(); ++j)
    for (Index i = 0; i < m.rows(); ++i)
      if (m(i, j) != (i == j ? s : 0.0)) return false;
  return true;
}

}  // namespace

const double* SqpSolver::hessian_source_of_stage(int k, const double* H, Index n, Matrix& Hc, Matrix& V, Matrix& work,
                                                 bool same_blocks) {
  char& passed = block_passed_[static_cast<std::size_t>(k)];
  if (same_blocks && passed && block_shift_ == 0.0) return H;  // tested, unchanged since
  const double* source = qp_hessian_source(H, n, Hc, V, work);
  passed = source == H;
  return source;
}

void SqpSolver::build_qp(const Vector& w) {
  const Vector& lb = nlp_.variable_lower();
  const Vector& ub = nlp_.variable_upper();
  const Vector& glb = nlp_.constraint_lower();
  const Vector& gub = nlp_.constraint_upper();
  blocks_indefinite_ = false;
  // The blocks the last build tested (the problem kept them: Gauss-Newton) need no new test.
  const bool same_blocks = nlp_.hessian_generation() == passed_generation_;
  passed_generation_ = nlp_.hessian_generation();
  qp_.x0.head(nx_) = lb.head(nx_) - w.head(nx_);  // x_0 is fixed at lb = ub = the measured state
  for (int k = 0; k < N_; ++k) {
    const Index so = nlp_.state_offset(k), co = nlp_.control_offset(k), row0 = nlp_.constraint_offset(k);
    const auto J = nlp_.dynamics_jacobian(k);
    // Elimination: [dc; dx_{k+1}] = -K^{-1} ([J_x, J_u] (dx, du) + g_k). Explicit dynamics
    // (multiple shooting's rows F(x_k, u_k) - x_{k+1}: no collocation states, K = -I) need no
    // factorization: E = [J_x, J_u, g_k]. Collocation's K = [J_cc, 0; J_kc, I] (its collocation
    // rows do not read x_{k+1}; its continuity rows are x_{k+1} - D (x_k, c_k)): dc from J_cc
    // alone, then dx_{k+1} = e - J_kc dc, a factorization of nc x nc instead of (nc + nx)^2.
    Elimination& how = elimination_[static_cast<std::size_t>(k)];
    if (nc_ == 0 && scaled_identity(J.rightCols(nx_), -1.0)) {
      how = Elimination::Explicit;
    } else if (nc_ > 0 && J.topRightCorner(nc_, nx_).isZero(0.0) && scaled_identity(J.bottomRightCorner(nx_, nx_), 1.0)) {
      how = Elimination::Collocation;
    } else {
      how = Elimination::General;
    }
    const int ngk = general_rows(k);
    if (how == Elimination::Explicit) {
      // Multiple shooting: A = J_x, B = J_u, b = g_k copied straight into the QP; E only where
      // general rows read x_{k+1} through it.
      const double* Jd = J.data();
      const Index ldj = J.outerStride();
      double* A = qp_.A[k].data();
      const Index lda = qp_.A[k].rows();
      for (Index j = 0; j < nx_; ++j)
        for (Index i = 0; i < nx_; ++i) A[i + j * lda] = Jd[i + j * ldj];
      double* B = qp_.B[k].data();
      const Index ldb = qp_.B[k].rows();
      for (Index j = 0; j < nv_; ++j)
        for (Index i = 0; i < nx_; ++i) B[i + j * ldb] = Jd[i + (nx_ + j) * ldj];
      for (Index i = 0; i < nx_; ++i) qp_.b[k][i] = g_[row0 + i];
      if (ngk > 0) {
        E_.leftCols(nz_) = J.leftCols(nz_);
        E_.col(nz_) = g_.segment(row0, nd_);
      }
    } else {
      E_.leftCols(nx_) = -J.leftCols(nx_);
      E_.middleCols(nx_, nv_) = -J.middleCols(nx_ + nc_, nv_);
      E_.col(nz_) = -g_.segment(row0, nd_);
      if (how == Elimination::Collocation) {
        lu_cc_[k].compute(J.block(0, nx_, nc_, nc_));
        auto dc = E_.topRows(nc_);
        lu_cc_[k].solve_in_place(dc);
        if (detail::avx2::available()) {  // dx_{k+1} rows -= J_kc dc
          detail::avx2::gemm(nx_, E_.cols(), nc_, -1.0, J.data() + nc_ + nx_ * J.outerStride(), J.outerStride(),
                             E_.data(), 1, E_.outerStride(), E_.data() + nc_, E_.outerStride(), false);
        } else {
          E_.bottomRows(nx_).noalias() -= J.block(nc_, nx_, nx_, nc_).lazyProduct(E_.topRows(nc_));
        }
      } else {
        K_.leftCols(nc_) = J.middleCols(nx_, nc_);
        K_.rightCols(nx_) = J.rightCols(nx_);
        lu_[k].compute(K_);
        lu_[k].solve_in_place(E_);
      }
    }
    if (how != Elimination::Explicit) {
      qp_.A[k].topLeftCorner(nx_, nx_) = E_.block(nc_, 0, nx_, nx_);
      qp_.B[k].topRows(nx_) = E_.block(nc_, nx_, nx_, nv_);
      qp_.b[k].head(nx_) = E_.col(nz_).tail(nx_);
      T_[k].middleRows(nx_, nc_) = E_.topLeftCorner(nc_, nz_);
      t_[k].segment(nx_, nc_) = E_.col(nz_).head(nc_);
    }

    // Condensed cost: H_z = T' H_y T, g_z = T' (grad_y + H_y t).
    const auto Hy = nlp_.hessian_block(k);
    const double* hz = nullptr;  // H_z, clipped, nz x nz
    if (nc_ == 0) {  // y = (x, u): T = I, t = 0: H_y itself unless clip() changes it
      hz = hessian_source_of_stage(k, Hy.data(), nz_, Hz_, V_z_, work_z_, same_blocks);
      const double* gy = grad_.data() + so;
      for (Index i = 0; i < nx_; ++i) qp_.q[k][i] = gy[i];
      for (Index i = 0; i < nv_; ++i) qp_.r[k][i] = gy[nx_ + i];
    } else {
      // H_z = T' H_y T, g_z = T' (grad_y + H_y t) from T's structure (identity rows on x_k, v_k).
      detail::condense_collocation_cost(nx_, nc_, nv_, Hy.data(), E_.data(), E_.outerStride(), grad_.data() + so,
                                        Hz_.data(), gz_.data(), Zc_.data());
      clip(Hz_, V_z_, work_z_);
      hz = Hz_.data();
      qp_.q[k].head(nx_) = gz_.head(nx_);
      qp_.r[k] = gz_.tail(nv_);
    }
    {
      double* Q = qp_.Q[k].data();
      const Index ldq = qp_.Q[k].rows();
      double* S = qp_.S[k].data();  // nv x nxa: S(i, j) = H_z(nx + i, j)
      const Index lds = qp_.S[k].rows();
      double* R = qp_.R[k].data();
      for (Index j = 0; j < nx_; ++j) {
        for (Index i = 0; i < nx_; ++i) Q[i + j * ldq] = hz[i + j * nz_];
        for (Index i = 0; i < nv_; ++i) S[i + j * lds] = hz[nx_ + i + j * nz_];
      }
      for (Index j = 0; j < nv_; ++j)
        for (Index i = 0; i < nv_; ++i) R[i + j * nv_] = hz[nx_ + i + (nx_ + j) * nz_];
    }

    // Bounds as bounds on the step.
    for (std::size_t i = 0; i < bx_[k].size(); ++i) {
      const Index v = so + bx_[k][i];
      qp_.lbx[k][static_cast<Index>(i)] = lb[v] - w[v];
      qp_.ubx[k][static_cast<Index>(i)] = ub[v] - w[v];
    }
    for (std::size_t i = 0; i < bu_[k].size(); ++i) {
      const Index v = co + bu_[k][i];
      qp_.lbu[k][static_cast<Index>(i)] = lb[v] - w[v];
      qp_.ubu[k][static_cast<Index>(i)] = ub[v] - w[v];
    }
    for (int i = 0; i < nr_; ++i) {
      const Index row = row0 + nd_ + i;
      qp_.lg[k][i] = glb[row] - g_[row];
      qp_.ug[k][i] = gub[row] - g_[row];
    }
    // Collocation-state bounds: general rows on dc = E_c (dx, du) + e_c.
    for (std::size_t j = 0; j < bc_[k].size(); ++j) {
      const Index c = bc_[k][j], row = nr_ + static_cast<Index>(j), v = so + nx_ + c;
      qp_.C[k].row(row).head(nx_) = E_.row(c).head(nx_);
      qp_.D[k].row(row) = E_.row(c).segment(nx_, nv_);
      qp_.lg[k][row] = lb[v] - w[v] - E_(c, nz_);
      qp_.ug[k][row] = ub[v] - w[v] - E_(c, nz_);
    }
    // General rows (soft-bound, path, terminal): linearized, J_y dy + J_next dx_{k+1}, with
    // dy = T (dx, dv) + t and dx_{k+1} from the elimination, as rows in (dx_k, dv_k).
    if (ngk > 0) {
      for_each_general_block(k, [&](const auto& Jg, int first) {
        auto G = G_.middleRows(first, Jg.rows());
        auto c = gconst_.segment(first, Jg.rows());
        const Index rows = Jg.rows(), ldj = Jg.outerStride();
        const double* Jr = Jg.data();
        if (nc_ == 0) {  // y = (x, u): T = I, t = 0
          // Raw loops: Eigen's run-time-size block copies cost about 15 K instructions per
          // interval at the chain of masses' size (4 rows x 28 columns).
          double* Gd = G.data();
          const Index ldg = G.outerStride();
          for (Index j = 0; j < ns_; ++j)
            for (Index i = 0; i < rows; ++i) Gd[i + j * ldg] = Jr[i + j * ldj];
          c.setZero();
        } else if (ns_ >= kWideStage && detail::avx2::available()) {
          detail::avx2::gemm_set(Jg.rows(), nz_, ns_, Jg.data(), Jg.outerStride(), T_[k].data(), 1, ns_,
                                 G.data(), G.outerStride());
          c.noalias() = Jg.leftCols(ns_) * t_[k];
        } else {
          G.noalias() = Jg.leftCols(ns_).lazyProduct(T_[k]);
          c.noalias() = Jg.leftCols(ns_) * t_[k];
        }
        // Rows on y_k alone (soft bounds on x_k, path rows) have no x_{k+1} part.
        bool on_next = false;
        for (Index j = Jg.cols() - nx_; j < Jg.cols() && !on_next; ++j)
          for (Index i = 0; i < rows; ++i) on_next = on_next || Jr[i + j * ldj] != 0.0;
        if (on_next) {
          if (nx_ >= 8 && detail::avx2::available()) {  // the chain's soft wall on x_{k+1}
            detail::avx2::gemm(rows, nz_, nx_, 1.0, Jr + (Jg.cols() - nx_) * ldj, ldj, E_.data() + nc_, 1, E_.rows(),
                               G.data(), G.outerStride(), false);
          } else {
            G.noalias() += Jg.rightCols(nx_).lazyProduct(E_.block(nc_, 0, nx_, nz_));
          }
          c.noalias() += Jg.rightCols(nx_) * E_.col(nz_).segment(nc_, nx_);
        }
      });
      const auto c = gconst_.head(ngk);
      const Index gen0 = nr_ + static_cast<Index>(bc_[k].size());
      double* C = qp_.C[k].data();
      double* D = qp_.D[k].data();
      const Index ldc = qp_.C[k].rows(), ldd = qp_.D[k].rows(), ldg = G_.rows();
      const double* Gd = G_.data();
      for (int i = 0; i < ngk; ++i) {
        const Index row = gen0 + i, g = general_row(k, i);
        for (Index j = 0; j < nx_; ++j) C[row + j * ldc] = Gd[i + j * ldg];
        for (Index j = 0; j < nv_; ++j) D[row + j * ldd] = Gd[i + (nx_ + j) * ldg];
        qp_.lg[k][row] = glb[g] - g_[g] - c[i];
        qp_.ug[k][row] = gub[g] - g_[g] - c[i];
      }
    }
  }
  const Index soN = nlp_.state_offset(N_);
  {
    const double* hn =
        hessian_source_of_stage(N_, nlp_.hessian_block(N_).data(), nx_, Hn_, V_n_, work_n_, same_blocks);
    double* Q = qp_.Q[N_].data();
    const Index ldq = qp_.Q[N_].rows();
    for (Index j = 0; j < nx_; ++j)
      for (Index i = 0; i < nx_; ++i) Q[i + j * ldq] = hn[i + j * nx_];
  }
  qp_.q[N_].head(nx_) = grad_.segment(soN, nx_);
  for (std::size_t i = 0; i < bx_[N_].size(); ++i) {
    const Index v = soN + bx_[N_][i];
    qp_.lbx[N_][static_cast<Index>(i)] = lb[v] - w[v];
    qp_.ubx[N_][static_cast<Index>(i)] = ub[v] - w[v];
  }
}

RiccatiIpmResult SqpSolver::solve_qp(bool warm, SqpResult& r, bool prepared) {
  // A warm start far from the QP's central path can stall the interior point (multipliers of
  // 1e3 on soft rows that the new linearization makes inactive, say): it is retried cold.
  const RiccatiIpmResult qr = warm ? ipm_.solve_warm_then_cold(qp_, sol_, prepared)
                                   : (prepared ? ipm_.solve_prepared(qp_, sol_, false) : ipm_.solve(qp_, sol_));
  r.qp_iterations += qr.iterations;
  return qr;
}

bool SqpSolver::elastic_fallback(RiccatiIpmResult& qr, const Vector& lambda, const Vector& z, SqpResult& r) {
  if (!options_.elastic_mode || (qr.status != SolveStatus::Infeasible && qr.status != SolveStatus::MaxIterations &&
                                 qr.status != SolveStatus::NumericalFailure)) {
    return false;
  }
  // The penalty must exceed the multipliers of the consistent problem (exact penalty): at a
  // solve's first elastic QP, 10 x the iterate's largest. After an elastic step the multipliers
  // are about that penalty (the relaxed rows'), and the same rule raised it 10x per elastic
  // iteration; on QPs at the edge of feasibility (multipliers unbounded) it ran 1e4 -> 1e19 in 15
  // iterations, and at 2e9 the stationarity's rounding floor (1e-6) was above the tolerance. So
  // a later elastic QP keeps the last penalty while it does its work, raising it 10x only when
  // the last elastic QP left more than a tenth of its iterate's violation (its slacks' sum) and
  // the iterate is not yet feasible to tol_inequality (a steering rule, after Byrd, Nocedal and
  // Waltz).
  double rho = std::max({options_.elastic_penalty, 10.0 * detail::inf_norm(lambda), 10.0 * detail::inf_norm(z)});
  if (last_elastic_rho_ > 0.0) {
    const bool raise = !last_elastic_progress_ && r.violation > options_.tol_inequality;
    rho = raise ? std::max(rho, 10.0 * last_elastic_rho_) : last_elastic_rho_;
  }
  last_elastic_rho_ = rho;
  // Held to the plain QP's tolerances (and what is left of the time budget) of this iteration.
  const RiccatiIpmResult er = elastic_.solve(qp_, rho, ipm_.options(), sol_);
  r.qp_iterations += er.iterations;
  last_elastic_progress_ = er.status == SolveStatus::Solved && elastic_.violation_sum() <= 0.1 * r.violation;
  if (options_.print_level > 0 && er.status != SolveStatus::Solved)
    std::fprintf(stderr, "sqp      the elastic QP (penalty %.3g) failed after %d iterations: %s\n", rho, er.iterations,
                 to_string(er.status));
  if (er.status != SolveStatus::Solved) return false;  // the QP's own status names the failure
  qr = er;
  ++r.elastic_qps;
  return true;
}

void SqpSolver::expand_step() {
  z_qp_.setZero();
  for (int k = 0; k <= N_; ++k) {
    const Index so = nlp_.state_offset(k);
    p_.segment(so, nx_) = sol_.x[k].head(nx_);
    for (std::size_t i = 0; i < bx_[k].size(); ++i)
      z_qp_[so + bx_[k][i]] = sol_.lam_ubx[k][static_cast<Index>(i)] - sol_.lam_lbx[k][static_cast<Index>(i)];
  }
  for (int k = 0; k < N_; ++k) {
    const Index so = nlp_.state_offset(k), co = nlp_.control_offset(k), row0 = nlp_.constraint_offset(k);
    if (nc_ > 0) {  // collocation states: dy = T (dx, dv) + t
      zz_.head(nx_) = sol_.x[k].head(nx_);
      zz_.tail(nv_) = sol_.u[k];
      // dy = T (dx, dv) + t = (dx_k, dc_k, du_k, ds_k), and the gradient's c rows at dy.
      detail::expand_collocation_step(nx_, nc_, nv_, T_[k].data(), t_[k].data(), zz_.data(),
                                      nlp_.hessian_block(k).data(), grad_.data() + so, dy_.data(), gc_.data());
      p_.segment(so + nx_, nc_) = dy_.segment(nx_, nc_);
    }
    p_.segment(co, nv_) = sol_.u[k];
    for (std::size_t i = 0; i < bu_[k].size(); ++i)
      z_qp_[co + bu_[k][i]] = sol_.lam_ubu[k][static_cast<Index>(i)] - sol_.lam_lbu[k][static_cast<Index>(i)];
    for (int i = 0; i < nr_; ++i) lambda_qp_[row0 + nd_ + i] = sol_.lam_ug[k][i] - sol_.lam_lg[k][i];
    for (std::size_t j = 0; j < bc_[k].size(); ++j) {
      const Index row = nr_ + static_cast<Index>(j);
      z_qp_[so + nx_ + bc_[k][j]] = sol_.lam_ug[k][row] - sol_.lam_lg[k][row];
    }
    // Multipliers of the eliminated rows: K' lambda_k = [-(H_y dy + grad_y + z)_c; -pi_k].
    if (nc_ > 0) rc_.head(nc_) = -(gc_ + z_qp_.segment(so + nx_, nc_));
    rc_.tail(nx_) = -sol_.pi[k].head(nx_);
    // General rows act on the eliminated unknowns too: rc -= [J_c, J_next]' m.
    const int ngk = general_rows(k);
    if (ngk > 0) {
      const Index gen0 = nr_ + static_cast<Index>(bc_[k].size());
      auto m = gm_.head(ngk);
      for (int i = 0; i < ngk; ++i) {
        m[i] = sol_.lam_ug[k][gen0 + i] - sol_.lam_lg[k][gen0 + i];
        lambda_qp_[general_row(k, i)] = m[i];
      }
      for_each_general_block(k, [&](const auto& Jg, int first) {
        const auto mg = gm_.segment(first, Jg.rows());
        rc_.head(nc_).noalias() -= Jg.middleCols(nx_, nc_).transpose() * mg;
        rc_.tail(nx_).noalias() -= Jg.rightCols(nx_).transpose() * mg;
      });
    }
    switch (elimination_[static_cast<std::size_t>(k)]) {
      case Elimination::Explicit:  // K = -I
        lambda_qp_.segment(row0, nd_) = -rc_;
        continue;
      case Elimination::Collocation: {  // K' = [J_cc', J_kc'; 0, I]
        const auto J = nlp_.dynamics_jacobian(k);
        rc_.head(nc_).noalias() -= J.block(nc_, nx_, nx_, nc_).transpose() * rc_.tail(nx_);
        auto head = rc_.head(nc_);
        lu_cc_[k].solve_transposed_in_place(head);
        break;
      }
      case Elimination::General:
        lu_[k].solve_transposed_in_place(rc_);  // K' lambda_k = rc
        break;
    }
    lambda_qp_.segment(row0, nd_) = rc_;
  }
}

void SqpSolver::qp_guess_from(const Vector& lambda, const Vector& z) {
  // Inverse of expand_step's multiplier map: pi_k = -J_next' lambda_k (lambda_k itself for
  // multiple shooting), bound and rate multipliers split by sign; zero step.
  for (int k = 0; k <= N_; ++k) {
    const Index so = nlp_.state_offset(k);
    sol_.x[k].setZero();
    sol_.u[k].setZero();
    for (std::size_t i = 0; i < bx_[k].size(); ++i) {
      const double m = z[so + bx_[k][i]];
      sol_.lam_ubx[k][static_cast<Index>(i)] = std::max(m, 0.0);
      sol_.lam_lbx[k][static_cast<Index>(i)] = std::max(-m, 0.0);
    }
    if (k == N_) break;
    const Index co = nlp_.control_offset(k), row0 = nlp_.constraint_offset(k);
    const auto J = nlp_.dynamics_jacobian(k);
    sol_.pi[k].setZero();
    // J_next is -I (multiple shooting) or [0; I] (collocation's continuity rows) where build_qp
    // found it so: pi_k is then lambda_k's rows themselves, without a product.
    const Elimination how = elimination_[static_cast<std::size_t>(k)];
    if (how == Elimination::Explicit) {
      for (Index i = 0; i < nx_; ++i) sol_.pi[k][i] = lambda[row0 + i];
    } else if (how == Elimination::Collocation) {
      for (Index i = 0; i < nx_; ++i) sol_.pi[k][i] = -lambda[row0 + nc_ + i];
    } else {
      sol_.pi[k].head(nx_).noalias() = J.rightCols(nx_).transpose() * lambda.segment(row0, nd_);
      sol_.pi[k].head(nx_) *= -1.0;  // negating the product expression would evaluate a temporary
    }
    for (std::size_t i = 0; i < bu_[k].size(); ++i) {
      const double m = z[co + bu_[k][i]];
      sol_.lam_ubu[k][static_cast<Index>(i)] = std::max(m, 0.0);
      sol_.lam_lbu[k][static_cast<Index>(i)] = std::max(-m, 0.0);
    }
    for (int i = 0; i < nr_; ++i) {
      const double m = lambda[row0 + nd_ + i];
      sol_.lam_ug[k][i] = std::max(m, 0.0);
      sol_.lam_lg[k][i] = std::max(-m, 0.0);
    }
    for (std::size_t j = 0; j < bc_[k].size(); ++j) {
      const Index row = nr_ + static_cast<Index>(j);
      const double m = z[so + nx_ + bc_[k][j]];
      sol_.lam_ug[k][row] = std::max(m, 0.0);
      sol_.lam_lg[k][row] = std::max(-m, 0.0);
    }
    // General rows: their multipliers, and their share of x_{k+1}'s stationarity in pi_k.
    const int ngk = general_rows(k);
    if (ngk > 0) {
      const Index gen0 = nr_ + static_cast<Index>(bc_[k].size());
      auto m = gm_.head(ngk);
      for (int i = 0; i < ngk; ++i) {
        m[i] = lambda[general_row(k, i)];
        sol_.lam_ug[k][gen0 + i] = std::max(m[i], 0.0);
        sol_.lam_lg[k][gen0 + i] = std::max(-m[i], 0.0);
      }
      for_each_general_block(k, [&](const auto& Jg, int first) {
        sol_.pi[k].head(nx_).noalias() -= Jg.rightCols(nx_).transpose() * gm_.segment(first, Jg.rows());
      });
    }
  }
}

}  // namespace nmpc
