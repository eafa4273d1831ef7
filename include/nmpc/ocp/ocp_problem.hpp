// OcpProblem: the continuous-time optimal control problem that every method transcribes.
//
//     min   sum_{k<N} (x_k-xs_k)'Q(x_k-xs_k) + (u_k-us_k)'R(u_k-us_k)  +  (x_N-xs_N)'QN(x_N-xs_N)
//     s.t.  x_0 = measured state,  x' = f(x, u) with u piecewise constant over intervals of Ts,
//           x_min <= x_k <= x_max,  u_min <= u_k <= u_max,
//           du_min <= u_k - u_{k-1} <= du_max   (u_{-1} = the input applied before the step)
//
// The reference (xs_k, us_k) is xs, us at every stage unless `reference` moves (stage k then sees
// the reference of t + k Ts; the methods take it through set_reference). The cost has no factor
// 1/2, as in the paper. Absent bounds are +-kInf. It sits after the model and
// before the transcription (multiple shooting, collocation, successive linearization).
//
//     OcpProblem p;
//     p.model = make_builtin_model("van-der-pol");
//     p.N = 10; p.Ts = 0.25; p.Q = Matrix::Identity(2, 2); ...
//     p.fill_defaults();   // absent bounds become +-kInf, xs/us zero
//     p.validate();        // throws SetupError naming the field
//
// Common mistakes: Q, R, QN must be symmetric positive semidefinite (R positive definite for a
// well-posed NLP); a rate bound needs both du_min and du_max finite or infinite per input as wanted.
#pragma once

#include "nmpc/core/types.hpp"
#include "nmpc/model/model.hpp"
#include "nmpc/model/stage_function.hpp"
#include "nmpc/ocp/reference_schedule.hpp"

#include <memory>
#include <string>
#include <vector>

namespace nmpc {

/// One row of nonlinear constraints as the methods impose it: output `output` of h, plus
/// sign x s[slack] for a soft row (slack >= 0: index into the stage's slacks; sign = +1 the lower
/// side's row, h + s >= lower; -1 the upper side's, h - s <= upper), slack = -1 for a hard row
/// (both sides in one row).
struct NonlinearRow {
  int output, slack;
  double sign;
  bool has_lower() const { return slack < 0 || sign > 0.0; }
  bool has_upper() const { return slack < 0 || sign < 0.0; }
};

/// Nonlinear constraints  lower <= h(x, u) <= upper  of one kind (path or terminal), row by row
/// hard or soft. A soft row gets a slack s >= 0 per stage (lower - s <= h <= upper + s) costing
/// soft_l1 s + soft_l2 s^2, as the soft state bounds.
struct NonlinearConstraints {
  std::shared_ptr<const StageFunction> function;  ///< h; null: no constraints of this kind
  Vector lower, upper;             ///< function->ny() entries; -kInf / +kInf where a side is absent
  std::vector<bool> soft;          ///< per row; empty: every row hard
  std::vector<std::string> names;  ///< per row, for messages and reports; empty: "h1", "h2", ...
  /// Per row, the expression's text where it came from a scenario file (for reports); empty
  /// when h was written in C++.
  std::vector<std::string> expressions;
  int size() const { return function ? function->ny() : 0; }
  bool is_soft(int row) const { return !soft.empty() && soft[static_cast<std::size_t>(row)]; }
  /// The soft rows' count.
  int soft_count() const;
  /// Row i's name (names[i], or "h<i+1>").
  std::string name(int row) const;
  /// The rows: a hard output is one row, a soft one a row per finite side sharing one slack;
  /// the slacks are numbered from first_slack, one per soft output in order.
  std::vector<NonlinearRow> rows(int first_slack) const;
  /// Per output: whether it depends on u (StageFunction::depends_on_input).
  std::vector<bool> depends_on_input() const;
  /// A row's bounds, shared by every method: the output's [lower, upper] for a hard row, its own
  /// side for a soft row's (the other infinite); both infinite when the row is not imposed (a
  /// path row on x alone at the measured x_0 acts on data).
  double row_lower(const NonlinearRow& row, bool imposed) const {
    return imposed && row.has_lower() ? lower[row.output] : -kInf;
  }
  double row_upper(const NonlinearRow& row, bool imposed) const {
    return imposed && row.has_upper() ? upper[row.output] : kInf;
  }
};

struct OcpProblem {
  std::shared_ptr<const Model> model;
  int N = 0;         ///< horizon, number of intervals
  double Ts = 0.0;   ///< sampling time, in the model's time unit

  Matrix Q, R, QN;   ///< nx x nx, nu x nu, nx x nx
  Vector xs, us;     ///< state and input references (constant; the default of `reference`)
  /// A reference that moves over closed-loop time (empty: xs, us at every time). The closed loop
  /// gives the controller stage k's reference at t + k Ts (reference_preview).
  ReferenceSchedule reference;

  Vector x_min, x_max;    ///< state bounds (nx)
  Vector u_min, u_max;    ///< input bounds (nu)
  Vector du_min, du_max;  ///< input-rate bounds per sample (nu)

  /// Soft state bounds: x_min - s <= x_k <= x_max + s with a slack s >= 0 per bounded state and
  /// stage k >= 1 (for collocation, per interval, shared by its points), costing
  /// soft_l1 * s + soft_l2 * s^2. The L1 term makes the penalty exact (the
  /// hard-bound solution is recovered whenever it exists and soft_l1 exceeds the bound's
  /// multiplier); the quadratic term keeps the problem strictly convex in s. With soft bounds an
  /// initial state outside the bounds is steered back instead of making the problem infeasible.
  bool soft_state_bounds = false;
  double soft_l1 = 1e3;
  double soft_l2 = 1e2;

  /// Path constraints at every stage's (x_k, u_k), k = 0..N-1 (at k = 0, where x_0 is the
  /// measured state, only the rows that depend on u: as the state bounds, a row on x alone is not
  /// imposed on a measurement). The methods impose them at the mesh points.
  NonlinearConstraints path;
  /// Terminal constraints on x_N (the function is called with u = 0 and must not depend on it).
  NonlinearConstraints terminal;

  int nx() const { return model ? model->nx() : 0; }
  int nu() const { return model ? model->nu() : 0; }

  /// Gives every empty member its default: bounds +-kInf, xs and us zero, QN = Q.
  void fill_defaults();
  /// Throws SetupError if a size, sign or bound is inconsistent.
  void validate() const;
  /// True when some input has a finite rate bound.
  bool has_rate_bounds() const;
  /// Whether a path or terminal row is soft, or the state bounds are: the soft penalties apply.
  bool has_soft_rows() const { return soft_state_bounds || path.soft_count() > 0 || terminal.soft_count() > 0; }
  /// Indices of the states with a finite lower or upper bound.
  std::vector<int> bounded_states() const;

  double stage_cost(ConstVectorRef x, ConstVectorRef u) const;
  double terminal_cost(ConstVectorRef x) const;
  /// The stage cost against a given reference (x_ref, u_ref) instead of xs, us.
  double stage_cost(ConstVectorRef x, ConstVectorRef u, ConstVectorRef x_ref, ConstVectorRef u_ref) const;

  /// The reference over the horizon seen at closed-loop time t: Xs.row(k) (k = 0..N) and
  /// Us.row(k) (k < N) at t + k Ts; xs, us in every row when `reference` is empty. Resizes Xs
  /// (N+1 x nx) and Us (N x nu) only when their size is wrong.
  void reference_preview(double t, Matrix& Xs, Matrix& Us) const;
};

}  // namespace nmpc
