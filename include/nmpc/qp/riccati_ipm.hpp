// RiccatiIpm: a primal-dual interior-point solver for OcpQp, the structure-exploiting method of
// HPIPM (Frison & Diehl 2020), written with Eigen.
//
// Each iteration is one Mehrotra predictor-corrector step. The inequality constraints are
// condensed into the stage Hessians (Q, S, R gain G' W G with W = lam / t) and gradients; the
// Newton system is then an equality-constrained LQ problem, solved by a backward Riccati recursion
// over the stages and a forward substitution: O(N (nx + nu)^3) per iteration, with one
// factorization shared by predictor and corrector. The notation is docs/formulation.md's.
//
//     RiccatiIpm ipm(options);
//     ipm.setup(qp.dims);                        // allocates everything, once
//     OcpQpSolution sol(qp.dims);
//     RiccatiIpmResult res = ipm.solve(qp, sol); // allocates nothing
//     ... next MPC step: shift sol, change qp's data ...
//     res = ipm.solve_warm(qp, sol);             // sol is the initial guess and the answer
//     (or RiccatiIpm::shift(qp.dims, sol) first: the previous plan moved one stage forward)
//
// Outcomes: Solved (all four KKT residuals below their tolerances), MaxIterations, Infeasible
// (the dual iterate is a Farkas certificate: E'pi - G'(lam_l - lam_u) ~ 0 with a positive value),
// Unbounded (the step is a recession direction with H d ~ 0, E d ~ 0, G d in the recession cone and
// a negative slope), NumericalFailure (non-finite iterates, or a Riccati factor that stays
// indefinite after regularization up to max_regularization).
//
// Common mistakes:
//  - solve() needs setup() with the same dims (sizes are compared; a mismatch gives
//    NumericalFailure with message "dims differ from setup", never a reallocation).
//  - The tolerances are absolute max-norms (stationarity: relative to the cost's scale when that
//    exceeds 1); scale a badly scaled problem (temperatures in K next to concentrations) first.
//  - Warm starting an interior-point method helps less than warm starting an active-set method:
//    the guess is pushed warm_start_push into the interior; a far-off guess can cost iterations.
#pragma once

#include "nmpc/core/types.hpp"
#include "nmpc/qp/ocp_qp.hpp"

#include <Eigen/Cholesky>  // kept: includers may rely on it

#include <limits>
#include <string>
#include <vector>

namespace nmpc {

struct RiccatiIpmOptions {
  /// max |grad_z L| <= tol_stationarity * max(1, largest |entry| of Q, S, R, q, r): absolute for a
  /// cost of unit scale; relative for larger costs, whose rounding floor is proportionally higher.
  double tol_stationarity = 1e-8;
  double tol_equality = 1e-8;        ///< max |A x + B u + b - x_next|
  double tol_inequality = 1e-8;      ///< max violation of lb <= g(x,u) <= ub (slack residual)
  double tol_complementarity = 1e-8; ///< max lam_i t_i
  int max_iterations = 50;           ///< iteration cap (MaxIterations when reached)
  /// Wall-time budget of one solve, seconds (infinite: none). When it runs out the solver stops
  /// with TimeLimit and returns its current iterate.
  double max_time_s = std::numeric_limits<double>::infinity();
  double mu0 = 1.0;                  ///< cold start: lam_i t_i = mu0
  double initial_slack = 1.0;        ///< cold start: smallest slack t_i
  double step_fraction = 0.995;      ///< fraction-to-the-boundary factor tau in (0, 1)
  double centrality = 1e-3;          ///< keep every lam_i t_i >= centrality * mean (0: off)
  /// Warm start: slacks at least this. Successive QPs of a closed loop or of an SQP solve differ
  /// little, so the guess's active set is worth keeping close to the boundary: at 1e-6 instead of
  /// 1e-2 the QPs took 38% fewer iterations in the cart-pole's SQP, 18% in the CSTR's, and
  /// successive linearization 39% fewer on both paper plants (session 9).
  double warm_start_push = 1e-6;
  /// Warm start: multipliers at least this. Multipliers are in the cost's units: a problem whose
  /// active multipliers are large (an L1 penalty of 1e3) wants a larger floor (see SqpSolver).
  double warm_start_multiplier_push = 1e-6;
  /// Warm start: a warm solve not finished after this many interior-point iterations starts
  /// again from the cold point (then max_iterations more), as does one whose warm iterate fails
  /// numerically. A guess far from the new QP's solution, its slacks pushed only to
  /// warm_start_push, can take the interior point longer than a cold start does (measured:
  /// successive linearization on an unseen plant, two QPs at the cap of 50 that a cold start
  /// solves in 11; docs/qp_kernels.md). 0: never restart.
  int warm_start_restart_after = 15;
  /// First diagonal shift tried on a Riccati factor that is not positive definite, relative to
  /// max(1, its largest diagonal entry); multiplied by 10 until the Cholesky succeeds.
  double regularization = 1e-12;
  double max_regularization = 1e-2;  ///< largest relative shift before NumericalFailure
  /// Farkas certificate test (normalized by max |pi|, |lam|): |E'pi - G'(lam_l - lam_u)| and the
  /// negative parts of lam at most this, the certificate's value at least this.
  double infeasibility_tolerance = 1e-6;
  /// Recession direction test (normalized by max |d|): |H d|, |E d| and the recession cone
  /// violation at most this, the slope below -sqrt(this).
  double unboundedness_tolerance = 1e-9;
  int extra_refinement_steps = 4;    ///< iterative refinements added when a factor was regularized
  /// Without regularization, one step of iterative refinement runs only when the largest barrier
  /// weight lam/t exceeds this times the cost's scale (the condensed solve then loses digits);
  /// 0 refines every iteration (the behaviour before this option).
  double refine_weight_ratio = 1e8;
  double divergence_limit = 1e20;    ///< |iterate| beyond this without a certificate: failure
  /// CondensedIpm only: the dense QP is first solved by the dual active-set method of Goldfarb
  /// and Idnani (from the unconstrained minimum, one active side added or dropped per
  /// iteration, O(n^2) each); its answer is kept when it passes the interior point's stopping
  /// test above, else the interior point solves the QP from the caller's guess (H not positive
  /// definite to 1e-14 relative, an infeasible QP, or more than 2 (n + 2 ni) + 10 changes). The
  /// result's iterations count the active-set changes and the interior point's steps. max_time_s
  /// holds for both (checked before each change: TimeLimit); max_iterations caps the interior point.
  bool condensed_active_set = true;
  /// The active set's budget: when a solve took more than max(10, this x n) changes (n the dense
  /// variables), or the active set could not answer, the next active_set_retry_after solves of the
  /// same CondensedIpm go straight to the interior point. Each change costs O(n^2), an interior
  /// point step O(n^3): with many active bounds the interior point is faster (measured, N nu = 40
  /// with a rate bound, successive linearization: 46.5 changes per step, 0.21 ms, against 5.2
  /// interior-point steps, 0.066 ms).
  double active_set_changes_per_variable = 1.0 / 3.0;
  int active_set_retry_after = 8;
  /// CondensedIpm's warm solves (solve_warm; solve_prepared with warm where the preparation did
  /// not factor H for the active set, which the cold steps then reuse): before the cold active
  /// set, the sides whose multipliers in the guess are positive (above 1e-6 x the largest) are
  /// held as equalities and the QP on the free variables is solved by one Cholesky of its
  /// Hessian (reduced: the fixed inputs drop out) and one of the active general rows' Schur
  /// complement. Its answer is kept when every multiplier is >= 0 and every side holds and it
  /// passes the interior point's stopping test; otherwise the sides in the wrong state (negative
  /// multiplier, or violated) change state and it tries again (all of them while their number
  /// falls, else one: block principal pivoting with Murty's rule), up to this many rounds, before
  /// the cold active set. Each round costs about one interior-point iteration. In an SQP or a
  /// closed loop the last QP's active set is mostly right (measured: one round for 142 of 144
  /// warm QPs of the CSTR's converged SQP, 394 of 398 of the cart-pole's, condensed).
  /// 0: no warm start (the active set always starts from the unconstrained minimum). Also the
  /// rounds of the stage active set below (0: it is off too).
  int active_set_warm_rounds = 5;
  /// OcpQpSolver's warm solves (both kinds; not a real-time iteration's prepared condensed QP):
  /// first the guess's active set on the stage QP (StageActiveSet), where the guess holds only
  /// input bounds active: the fixed inputs eliminated, one Riccati recursion on the rest, linear in
  /// N, with up to active_set_warm_rounds rounds of exchanging the input sides in the wrong state;
  /// kept when every side holds, every multiplier is >= 0 and the stationarity is within the
  /// tolerance, else the solver's own path from the same guess (docs/qp_kernels.md, "The stage
  /// active set").
  bool stage_active_set = true;

  /// Empty when the options are usable, otherwise a message naming the bad field.
  std::string validate() const;
};

/// `options` for a QP whose slacks carry an L1 penalty `l1_weight` (soft rows; 0: none): the
/// warm start's multiplier floor raised to 1e-4 l1_weight. Soft rows' multipliers reach about
/// l1_weight (1e3 by default); warm-started next to them, the other multipliers at a floor of 1e-2
/// left the interior point far off its central path and it stalled (41 of 89 warm starts hit the
/// iteration cap on the soft VdP scenario, 0.9 ms per step); a floor of 1e-4 l1_weight removed
/// that (0.14 ms). Used by the SQP's QPs and by successive linearization's.
RiccatiIpmOptions with_soft_row_warm_start(RiccatiIpmOptions options, double l1_weight);

/// max(1, the largest |entry| of qp's Q, S, R, q, r): the scale RiccatiIpm's stationarity
/// tolerance is relative to.
double cost_scale(const OcpQp& qp);

struct RiccatiIpmResult {
  SolveStatus status = SolveStatus::Failed;
  const char* message = "";       ///< a static string; solve() allocates nothing
  int iterations = 0;             ///< Newton (predictor-corrector) steps taken
  double res_stationarity = 0.0;  ///< final residuals, as in the options' tolerances
  double res_equality = 0.0;
  double res_inequality = 0.0;
  double res_complementarity = 0.0;
  double objective = 0.0;         ///< the cost at the returned point
  double max_regularization = 0.0;///< largest diagonal shift the Riccati factors needed
  /// The shift of the Newton matrix nearest the answer: RiccatiIpm's factorization at the
  /// returned iterate; CondensedIpm's last step's (0 for its active set's answer, which needs a
  /// positive definite Hessian). 0 at a Solved answer: the QP's Hessian with the barrier terms of
  /// its active rows is positive definite on the dynamics' null space there, so the answer is a
  /// local minimizer even where earlier iterates needed a shift (a nonconvex QP).
  double final_regularization = 0.0;
  double max_multiplier = 0.0;    ///< the largest multiplier of the returned point
  bool active_set = false;        ///< CondensedIpm: the answer is the active-set method's
  bool cold_restart = false;      ///< a warm solve started again cold (warm_start_restart_after)
  /// NumericalFailure because the iterates grew past divergence_limit without a certificate: seen
  /// on QPs at the edge of feasibility (infeasible by 1.5e-9, below the Farkas test's reach),
  /// whose multipliers are unbounded; not a sign of an indefinite Hessian.
  bool diverged = false;
};

namespace detail {
/// One stage's sizes and views (private to the solver; in the header so that RiccatiIpm can hold
/// them by value). Everything lives in RiccatiIpm's one aligned block of memory: the stage's
/// matrices contiguously per stage, its vectors in horizon-long arrays (so that the step length,
/// centrality and update loops run over the whole horizon at once); `o*` are offsets into those
/// arrays, the pointers are bound by setup() (and re-bound after a copy of the solver).
struct RiccatiStage {
  Index nx = 0, nu = 0, nx1 = 0, nbx = 0, nbu = 0, nb = 0, ng = 0, ni = 0;
  Index nz = 0;   // nu + nx: the stage's primal vectors are stacked as z = [u; x]
  int kind = 0;   // which size-specialized kernel serves the stage (0: the general one)
  Index oz = 0;   // offset into the primal arrays (nz entries)
  Index op = 0;   // offset into the dynamics arrays (nx1 entries)
  Index oi = 0;   // offset into the inequality-side arrays (2 ni: [lower ni; upper ni])
  Index og = 0;   // offset into the inequality-row arrays (ni)
  Index om = 0;   // offset of the stage's matrices in the block
  // Stage data on z, contiguous (per solve): H = [R S; S' Q], H0 its lower triangle with Q
  // symmetrized, BA = [B A] (nx1 x nz), DC = [D C] (ng x nz), and BAt = [B A]' (nz x nx1; only
  // for the stages whose factorization takes the AVX2 kernels).
  double *H = nullptr, *H0 = nullptr, *BA = nullptr, *DC = nullptr, *BAt = nullptr;
  // Riccati factorization: M = [Rt St'; St Qt] + [B A]' P_next [B A] (lower), its partial
  // Cholesky F = [L; St' L^{-T}] with P in the trailing block (mirrored to full), scratch
  // PBA = P_next [B A] and GW = diag(w_g) [D C] (their transposes with the AVX2 kernels), and
  // P0 = chol(P_0) (stage 0, free x_0 only).
  double *M = nullptr, *F = nullptr, *PBA = nullptr, *GW = nullptr, *P0 = nullptr;
  Index* idxb = nullptr;  // nb: box row i bounds z[idxb[i]] ([idxbu; nu + idxbx])
};
}  // namespace detail

class RiccatiIpm {
 public:
  /// Throws SetupError if options.validate() is not empty.
  explicit RiccatiIpm(const RiccatiIpmOptions& options = {});

  /// Allocates every workspace for problems of size `dims`. Throws SetupError on invalid dims.
  void setup(const OcpQpDims& dims);

  /// Cold-start solve. `qp.dims` must equal the dims given to setup(); `solution` must match them
  /// (OcpQpSolution(dims)); it is overwritten with the final iterate. Never throws, never allocates.
  RiccatiIpmResult solve(const OcpQp& qp, OcpQpSolution& solution);

  /// Warm-start solve: `solution` holds the initial guess on entry (primal x, u, dual pi and the
  /// lam_*; slacks are recomputed from the primal guess) and the answer on exit. With x0 fixed,
  /// x[0] of the guess is replaced by qp.x0.
  RiccatiIpmResult solve_warm(const OcpQp& qp, OcpQpSolution& solution);

  /// Shifts `solution` (sized for `dims`) one stage towards the start of the horizon, the warm
  /// start of the next MPC step (a receding horizon): stage k takes stage k+1's x, u, pi and
  /// multipliers wherever their sizes agree, and the last stage of each keeps its own value (it
  /// is duplicated). Then solve_warm(). Allocates nothing.
  static void shift(const OcpQpDims& dims, OcpQpSolution& solution);

  const RiccatiIpmOptions& options() const { return options_; }
  const OcpQpDims& dims() const { return dims_; }
  /// Sets options().max_time_s for the next solves (an SQP hands each QP what is left of its
  /// own budget). seconds > 0; infinity removes the budget.
  void set_time_limit(double seconds) { options_.max_time_s = seconds; }
  /// Sets the four KKT tolerances of the next solves (an SQP solves its early QPs inexactly).
  /// Each > 0.
  void set_tolerances(double stationarity, double equality, double inequality, double complementarity) {
    options_.tol_stationarity = stationarity;
    options_.tol_equality = equality;
    options_.tol_inequality = inequality;
    options_.tol_complementarity = complementarity;
  }

 private:
  friend struct RiccatiIpmKernels;
  RiccatiIpmResult run(const OcpQp& qp, OcpQpSolution& solution, bool warm);
  bool same_dims(const OcpQpDims& d) const;
  void bind();
  void load_data(const OcpQp& qp);
  void init_cold(const OcpQp& qp);
  void init_warm(const OcpQp& qp, const OcpQpSolution& guess);
  bool backward(bool factor, bool predictor, double& reg_used);
  void backward_vector(bool correction);
  void forward(bool correction, bool need_dpi);
  void refine();
  double max_step(double cap) const;
  double centred_step(double alpha) const;
  bool infeasibility_certificate(bool use_step);
  bool unboundedness_certificate();
  double objective_value();
  void store(OcpQpSolution& solution) const;

  RiccatiIpmOptions options_;
  OcpQpDims dims_;
  bool is_setup_ = false;
  std::vector<detail::RiccatiStage> st_;
  Vector mem_;                  // the one block: every array and matrix below points into it
  const double* bound_ = nullptr;  // mem_.data() when the pointers were bound
  std::vector<Index> idx_;      // the stages' idxb
  Index nz_all_ = 0, np_all_ = 0, ni_all_ = 0, ng_all_ = 0;  // array lengths over the horizon
  // Horizon-long arrays (stage k at its offsets). Primal (nz): iterate, step, saved step, [r; q],
  // stationarity residual, Riccati vector lp = [L^{-1}(rt + B'Pbp); p], refinement residual,
  // scratch. Dynamics (nx1): multiplier, step, saved step, b, residual, P_next b + p_next,
  // refinement residual. Sides (2 ni): lam, t, steps, saved steps, mask (1 finite, 0 absent side),
  // bound d (0 on absent sides), residuals res_t, res_c, and 1 / t. Rows (ni): g(z), g(dz), W, rhs v.
  double *z_ = nullptr, *dz_ = nullptr, *sdz_ = nullptr, *hv_ = nullptr, *res_z_ = nullptr,
         *lp_ = nullptr, *rho_z_ = nullptr, *sz_ = nullptr, *hz_ = nullptr;
  double *pi_ = nullptr, *dpi_ = nullptr, *sdpi_ = nullptr, *b_ = nullptr, *res_pi_ = nullptr,
         *pbp_ = nullptr, *rho_pi_ = nullptr;
  double *lam_ = nullptr, *t_ = nullptr, *tinv_ = nullptr, *dlam_ = nullptr, *dt_ = nullptr, *sdlam_ = nullptr,
         *sdt_ = nullptr, *mask_ = nullptr, *d_ = nullptr, *res_t_ = nullptr, *res_c_ = nullptr;
  double *gz_ = nullptr, *dgz_ = nullptr, *w_ = nullptr, *v_ = nullptr;
  Index n_active_ = 0;  // number of finite inequality sides
  double cost_scale_ = 1.0;  // max(1, largest |entry| of Q, S, R, q, r)
  double mu_ = 0.0;
  double res_stat_ = 0.0, res_eq_ = 0.0, res_ineq_ = 0.0, res_comp_ = 0.0;
  double gap_ = 0.0;  // sum lam t at the last residual evaluation
  bool factor_failed_ = false;
};

}  // namespace nmpc
