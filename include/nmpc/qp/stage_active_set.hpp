// StageActiveSet: a warm start that solves an OCP QP on its guess's active set by one Riccati
// recursion, before any condensing or interior point.
//
// In an SQP or a closed loop the last QP's active set is mostly the next one's (measured: one
// round of CondensedIpm's guessed active set for 394 of the 398 warm QPs of the cart-pole's
// converged SQP). Where that set holds only input bounds, the QP on it is an equality-constrained
// LQ problem: each fixed input drops out of its stage (its value moves into the linear terms and
// the dynamics' constant) and the rest is one backward Riccati recursion and one forward pass,
// linear in N, where condensing is quadratic in N and the dense factor cubic in N nu. Its answer is
// kept when it is the QP's: every Riccati pivot positive (the reduced Hessian positive definite:
// the answer is the QP's minimizer), the stationarity residual within tol_stationarity, every
// inactive side holding (to half tol_inequality) and every fixed input's multiplier >= 0 (to half
// the stationarity tolerance). An input side in the wrong state (a free input past its bound, a
// fixed one with a negative multiplier) changes state and the recursion runs again, up to
// RiccatiIpmOptions::active_set_warm_rounds rounds (block principal pivoting, as CondensedIpm's
// warm start; Murty's rule, one side per round, once the count stops falling). Otherwise the
// caller's solver takes the QP from the same guess, which this leaves untouched.
//
// Left to the caller's solver: a guess with a state bound or a general row active (a fixed state
// is no variable to eliminate), a free x_0, inputs at the last stage.
//
//     StageActiveSet shortcut(options);
//     shortcut.setup(dims);                                    // allocates, once
//     RiccatiIpmResult r;
//     if (!shortcut.solve(qp, solution, r)) r = ipm.solve_warm(qp, solution);  // allocates nothing
#pragma once

#include "nmpc/qp/ocp_qp.hpp"
#include "nmpc/qp/riccati_ipm.hpp"

#include <vector>

namespace nmpc {

class StageActiveSet {
 public:
  explicit StageActiveSet(const RiccatiIpmOptions& options = {});

  /// Allocates every workspace for QPs of size `dims`. Throws SetupError on invalid dims. Dims it
  /// cannot serve (x_0 free, inputs at stage N) leave it off: solve() then answers nothing.
  void setup(const OcpQpDims& dims);
  bool is_setup() const { return is_setup_; }

  /// With `solution` the guess (its multipliers name the active sides: those above 1e-6 x the
  /// largest): true when the QP on that active set is the QP's answer, then `solution` and
  /// `result` are it (Solved); false leaves `solution` as it was. Allocates nothing.
  bool solve(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result);

  /// The real-time iteration's split: prepare() takes the guess's active set and factors what
  /// does not depend on x_0 or the QP's vectors (true when the set holds only input bounds and
  /// the factor's pivots are positive); solve_prepared() is solve() for the QP whose matrices
  /// prepare() saw (its x_0 and vectors read now), once: a second call, or one without
  /// prepare(), answers nothing. A solve() in between drops the preparation.
  bool prepare(const OcpQp& qp, const OcpQpSolution& guess);
  bool solve_prepared(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result);
  bool prepared() const { return prepared_; }

  void set_tolerances(double stationarity, double equality, double inequality, double complementarity) {
    options_.tol_stationarity = stationarity;
    options_.tol_equality = equality;
    options_.tol_inequality = inequality;
    options_.tol_complementarity = complementarity;
  }
  const RiccatiIpmOptions& options() const { return options_; }

  /// Solves tried and solves answered since setup (for the measurements of docs/qp_kernels.md).
  long tried() const { return tried_; }
  long answered() const { return answered_; }

 private:
  /// The guess's active input sides in fixed_; false when it holds another side active.
  bool guess_active_set(const OcpQp& qp, const OcpQpSolution& guess);
  /// The recursion's matrices (P_k, K_k and Ru's factor per stage: what does not depend on x_0 or
  /// the QP's vectors), sizes NX, NU at compile time or -1 (the stage's own); false on a pivot
  /// that is not positive.
  template <int NX, int NU>
  bool factor(const OcpQp& qp);
  /// Its vectors (p_k, kff_k) and the forward pass from x_0 into answer_.
  template <int NX, int NU>
  void substitute(const OcpQp& qp);
  /// The rounds from fixed_ (the first one's factor done when `factored`); true with `solution`
  /// and `result` the answer.
  bool rounds(const OcpQp& qp, OcpQpSolution& solution, RiccatiIpmResult& result, bool factored);
  /// answer_'s stationarity residual within the tolerance (relative to `scale`: cost_scale(qp))
  /// and its state bounds and general rows held (else Fails); its input sides in the wrong state (a
  /// free input past a bound, a fixed one with a negative multiplier) into exchanges_ (Exchange);
  /// else Holds, the fixed inputs' multipliers in fixed_lam_ and `result` the answer's, with its
  /// objective.
  enum class Verdict { Holds, Exchange, Fails };
  template <int NX, int NU>
  Verdict answer_holds(const OcpQp& qp, double scale, RiccatiIpmResult& result);

  RiccatiIpmOptions options_;
  OcpQpDims dims_;
  bool is_setup_ = false;
  int kind_ = 0;  // which size-specialized recursion serves the QP (0: the general one)
  // Per stage: 0 free, -1 at its lower bound, +1 at its upper bound (one entry per input box row),
  // and the fixed inputs' multipliers.
  std::vector<std::vector<signed char>> fixed_;
  std::vector<Vector> fixed_lam_;
  // The input sides in the wrong state after a round: stage, box row, its next state.
  struct Exchange {
    Index k, j;
    signed char to;
  };
  std::vector<Exchange> exchanges_;  // capacity: every input box row (reserved by setup)
  OcpQpSolution answer_;
  // The recursion's memory: per stage the cost-to-go P_k (nx x nx), p_k, the feedback K_k
  // (nu x nx) and kff_k, at the offsets below; then the scratch of one stage.
  Vector mem_;
  std::vector<Index> oP_, op_, oK_, ok_, oL_, oS_;  // ... and Ru's factor L_k (nu x nu), Sk_k (nu x nx)
  Index o_scratch_ = 0;
  Index mx_ = 0, mu_ = 0;  // the largest stage sizes (the scratch's)
  bool prepared_ = false;
  long tried_ = 0, answered_ = 0;
};

}  // namespace nmpc
