// CondensedIpm: OcpQp with x_0 fixed, solved by full condensing and a dense primal-dual
// interior-point method (HPIPM's cond + dense IPM, acados' "FULL_CONDENSING"), a drop-in
// alternative to RiccatiIpm for short horizons.
//
// Each solve (1) eliminates the states, x_k = Gamma_k U + c_k with U = [u_0; ...; u_N] and c_k the
// free response of x0 and b, forming the dense QP
//     minimize 1/2 U' H U + g' U   subject to  lbu <= U[idx] <= ubu,  lg' <= G U <= ug'
// (H, g and G by the O(N^2) recursions of docs/qp_kernels.md, "Full condensing"; state boxes of
// stages 1..N and the general rows C x + D u become rows of G, their bounds less the free
// response); (2) solves it, in a warm solve, first on the guess's active set held as equalities
// (RiccatiIpmOptions::active_set_warm_rounds), then by the dual active-set method of Goldfarb and
// Idnani (condensed_active_set.cpp; RiccatiIpmOptions::condensed_active_set, the default) and,
// where neither gives an answer, by the Mehrotra predictor-corrector of RiccatiIpm, with one dense
// Cholesky of H + G' W G per iteration; (3) expands: x_k by the dynamics, pi_k by the backward
// recursion of stationarity in x_k, every multiplier in OcpQpSolution's sign convention.
//
//     CondensedIpm ipm(options);                 // the same RiccatiIpmOptions
//     ipm.setup(qp.dims);                        // allocates everything, once
//     OcpQpSolution sol(qp.dims);
//     RiccatiIpmResult res = ipm.solve(qp, sol); // allocates nothing
//     res = ipm.solve_warm(qp, sol);             // sol is the initial guess and the answer
//
// Same options, result type, statuses and tolerances as RiccatiIpm: the stationarity residual is
// the gradient of the Lagrangian in U, which equals RiccatiIpm's in u once pi is expanded (the one
// in x is zero by construction of pi, the dynamics hold by construction of x: res_equality = 0).
// Outcomes: Solved, MaxIterations, TimeLimit, Infeasible (a Farkas certificate of the dense QP:
// lam >= 0 with G'(lam_l - lam_u) ~ 0 and lam_l'lb - lam_u'ub > 0, bounds less the free response;
// trusted only while the primal residual stalls, as in RiccatiIpm), Unbounded (a recession
// direction of the dense QP: H d ~ 0, G d in the recession cone, g'd < 0), NumericalFailure
// (non-finite iterates, or H + G'WG indefinite after regularization up to max_regularization).
//
// Supported: time-varying A, B, b, Q, S, R, q, r; box bounds on x and u; general rows; nx and nu
// varying over the stages (nu = 0 stages and a terminal input nu[N] > 0 included).
// Not supported: x_0 free (setup() throws SetupError: condensing needs a fixed x_0; use RiccatiIpm).
//
// Common mistakes:
//  - The dense QP has sum(nu) variables and its factorization costs (N nu)^3 / 6 per iteration:
//    for long horizons RiccatiIpm (linear in N) is faster. docs/qp_kernels.md has the crossover.
//  - solve_warm() reads u and the multipliers of the guess; x and pi are recomputed (the states
//    are not variables of the dense QP). The active set's warm start reads only the multipliers:
//    a guess from another QP's interior point should carry its multipliers, not zeros.
//  - solve() needs setup() with the same dims (a mismatch gives Failed, "dims differ from setup").
#pragma once

#include "nmpc/core/types.hpp"
#include "nmpc/qp/ocp_qp.hpp"
#include "nmpc/qp/riccati_ipm.hpp"

#include <chrono>
#include <vector>

namespace nmpc {

class CondensedIpm {
 public:
  /// Throws SetupError if options.validate() is not empty.
  explicit CondensedIpm(const RiccatiIpmOptions& options = {});

  /// Allocates every workspace for problems of size `dims`. Throws SetupError on invalid dims and
  /// when dims.x0_fixed is false.
  void setup(const OcpQpDims& dims);

  /// Cold-start solve; `qp.dims` must equal setup()'s, `solution` must match them. Never throws,
  /// never allocates.
  RiccatiIpmResult solve(const OcpQp& qp, OcpQpSolution& solution);

  /// Warm-start solve: the sides with positive lam_* in `solution` are the active set's first
  /// guess (RiccatiIpmOptions::active_set_warm_rounds); u and the lam_* are the interior point's
  /// initial guess (pushed into the interior as in RiccatiIpm) where it runs; the answer
  /// overwrites the guess.
  RiccatiIpmResult solve_warm(const OcpQp& qp, OcpQpSolution& solution);

  /// Whether the active set is resting (a recent solve exceeded its budget or gave no answer:
  /// the next solves go to the interior point; RiccatiIpmOptions::active_set_retry_after), and a
  /// solve made by another solver counted against that rest (OcpQpSolver's Auto).
  bool active_set_resting() const { return options_.condensed_active_set && as_wait_ > 0; }
  void count_solve_elsewhere() {
    if (as_wait_ > 0) --as_wait_;
  }

  /// The real-time iteration's split: prepare() condenses what does not depend on x0, b, q, r or
  /// the bounds (Gamma, H, the rows of G: the O(N^2) part) while the plant moves; then
  /// solve_prepared() reads only those vectors of `qp` (x0 measured meanwhile), condenses them
  /// (O(N nx^2)) and solves. The matrices A, B, Q, S, R, C, D must not change in between (they
  /// may for the next prepare()); a solve() condenses everything again and also leaves the
  /// matrices prepared. prepare() returns false when qp.dims differ from setup's; solve_prepared()
  /// before any prepare() or solve() gives Failed, "solve_prepared without prepare". Neither
  /// allocates. The answer equals solve()'s / solve_warm()'s on the same data, to rounding.
  bool prepare(const OcpQp& qp);
  RiccatiIpmResult solve_prepared(const OcpQp& qp, OcpQpSolution& solution, bool warm);

  const RiccatiIpmOptions& options() const { return options_; }
  const OcpQpDims& dims() const { return dims_; }
  void set_time_limit(double seconds) { options_.max_time_s = seconds; }
  /// Sets the four KKT tolerances of the next solves (as RiccatiIpm::set_tolerances).
  void set_tolerances(double stationarity, double equality, double inequality, double complementarity) {
    options_.tol_stationarity = stationarity;
    options_.tol_equality = equality;
    options_.tol_inequality = inequality;
    options_.tol_complementarity = complementarity;
  }
  /// Variables of the dense QP: the sum of nu over the stages.
  Index dense_variables() const { return n_; }
  /// General rows of the dense QP: state boxes of stages 1..N plus the general rows.
  Index dense_rows() const { return nr_; }

 private:
  RiccatiIpmResult run(const OcpQp& qp, OcpQpSolution& solution, bool warm, bool prepared);
  bool same_dims(const OcpQpDims& d) const;
  void condense(const OcpQp& qp);           // condense_matrices + condense_vectors
  void condense_matrices(const OcpQp& qp);  // Gamma, H, rows of G (x0-independent)
  template <class Sizes>
  void condense_matrices_sized(const OcpQp& qp);  // at compile-time (nx, nu) where Sizes fixes them
  void condense_vectors(const OcpQp& qp);   // free response, g, row bounds
  template <class Sizes>
  void condense_vectors_sized(Sizes, const OcpQp& qp);
  void init_cold();
  void init_warm(const OcpQpSolution& guess);
  void row_values(const double* u, double* out) const;
  void add_rows_transposed(const double* y, double* out) const;
  void residuals();
  bool factor(double& reg_used);
  void assemble(double reg);
  void newton_step(bool correction);
  double refine();  // returns max |rho| of the residual it removed
  double max_step(double cap) const;
  double centred_step(double alpha) const;
  bool infeasibility_certificate(bool use_step);
  bool unboundedness_certificate();
  void expand(const OcpQp& qp, OcpQpSolution& solution) const;
  template <class Sizes>
  void expand_sized(Sizes, const OcpQp& qp, OcpQpSolution& solution) const;
  // The dense active-set solve (condensed_active_set.cpp, RiccatiIpmOptions::condensed_active_set).
  enum class ActiveSetOutcome { Solved, NotConvex, Infeasible, TimeLimit, Failed };
  bool factor_active_set();
  /// TimeLimit when options_.max_time_s since `start` ran out (checked before each added side).
  ActiveSetOutcome solve_active_set(int& changes, std::chrono::steady_clock::time_point start);
  /// The warm start: the sides whose multipliers in `guess` are positive, held as equalities
  /// (options_.active_set_warm_rounds). True with u_, lam_, t_ set when the rounds found a set
  /// whose minimizer is feasible with multipliers >= 0; `solves` counts its factorizations.
  bool solve_guessed_active_set(const OcpQpSolution& guess, int& solves);
  void load_guess_multipliers(const OcpQpSolution& guess);  // into lam_, the dense layout
  void side_normal(Index side);
  void add_side(Index side, double multiplier);
  void drop_side(Index position);
  static double objective_of(const OcpQp& qp, const OcpQpSolution& solution);

  RiccatiIpmOptions options_;
  OcpQpDims dims_;
  bool is_setup_ = false;
  Index n_ = 0;   // dense variables (sum nu)
  Index nb_ = 0;  // box rows on U
  Index nr_ = 0;  // general rows of the dense QP
  Index ni_ = 0;  // nb_ + nr_
  Index nx_max_ = 0, nu_max_ = 0, ng_max_ = 0;
  int size_kind_ = 0;  // 0: stage sizes at run time; else the compile-time (nx, nu) of uniform dims
  // Per stage: offset of u_k in U (N + 2 entries, the last is n_), of x_k in the state arrays,
  // of Gamma_k in gamma_, of stage k's box rows and of its general rows (state boxes first).
  std::vector<Index> ou_, ox_, og_, ob_, orow_;
  std::vector<Index> idx_u_;      // nb_: box row i bounds U[idx_u_[i]]
  std::vector<Index> prefix_;     // nr_: row r of G is zero from column prefix_[r] on
  std::vector<Index> group_;      // starts of the runs of rows with equal prefix, then nr_
  std::vector<Index> start_;      // nr_: row r of G is zero before column start_[r] (per solve)
  // Condensing: Gamma_k (nx[k] x ou[k], column-major, stage after stage), the free response c_k
  // and the dense data: H (n x n, full), g, G' (n x nr, column-major: each row of G contiguous).
  Vector gamma_, free_, hess_, grad_, g_rows_t_;
  // Recursion scratch: W_{k+1}, W_k, W A, W B, K = S + B'W A, the adjoint of the free response.
  Vector w_next_, w_now_, wa_, wb_, kmat_, adj_, adj_next_;
  // Past the small sizes (AVX2): A' and B' (for A' W A, B' W A, B' W B as products) and C Gamma_k.
  Vector a_t_, b_t_, c_gamma_;
  Vector factor_, dinv_;  // the Cholesky factor of H + G'WG (lower, n x n), 1 / its diagonal
  // IPM arrays as in RiccatiIpm. Primal (n): iterate, step, saved step, stationarity residual,
  // refinement residual, right-hand side, scratch. Sides (2 ni: [lower; upper]): lam, t, 1/t,
  // steps, saved steps, mask (1 finite, 0 absent side), bound d (0 on absent sides), residuals.
  // Rows (ni): g(U), g(dU), W, v.
  Vector u_, du_, sdu_, res_u_, rho_, rhs_, hu_;
  Vector lam_, t_, tinv_, dlam_, dt_, sdlam_, sdt_, mask_, d_, res_t_, res_c_;
  Vector gz_, dgz_, w_, v_;
  Index n_active_ = 0;
  // Active-set workspaces: J = L^{-T} as factored (j0) and as rotated during a solve (n x n), R
  // (n x n, upper), the step vectors, the normal of the side being added, the active sides, their
  // multipliers and membership (2 ni), 1 / the norm of each general row.
  Vector as_j0_, as_j_, as_r_, as_dv_, as_z_, as_rdual_, as_normal_, as_mult_, as_row_scale_;
  std::vector<Index> as_active_;
  std::vector<Index> as_free_;  // the warm start's free variables, then its fixed ones
  std::vector<unsigned char> as_in_;
  Index as_count_ = 0;
  // Whether as_j0_ and as_row_scale_ belong to the condensed matrices, or those matrices' H was
  // found not positive definite (then no solve of the same matrices factors it again).
  enum class ActiveSetFactor { Stale, Ready, NotConvex };
  ActiveSetFactor as_factor_ = ActiveSetFactor::Stale;
  int as_wait_ = 0;           // solves left that skip the active set (active_set_retry_after)
  double matrix_scale_ = 1.0;  // max(1, largest |entry| of Q, S, R): condense_matrices' share
  double cost_scale_ = 1.0;    // and of q, r too
  bool condensed_ = false;     // the matrices of the last prepare() / solve() are condensed
  double mu_ = 0.0;
  double res_stat_ = 0.0, res_ineq_ = 0.0, res_comp_ = 0.0;
};

}  // namespace nmpc
