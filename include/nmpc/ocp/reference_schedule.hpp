// ReferenceSchedule: the references xs(t), us(t) over closed-loop time, for a reference that moves.
//
// Two forms (docs/scenario_format.md, `[[reference.changes]]` and `[reference] file`):
//   - setpoint changes: from time t_i on, the reference is (xs_i, us_i); before the first change it
//     is the problem's (xs, us). A change applies from the first time within 1e-9 x max(1, |t_i|)
//     of t_i, so that the sample at k Ts = t_i sees it despite rounding;
//   - a table of (t_i, xs_i, us_i) rows, interpolated piecewise linearly between rows and held
//     constant before the first row and after the last.
// The closed loop (simulate_closed_loop) evaluates it at t + k Ts for every stage k of the
// horizon before each step (preview) and passes it to MpcController::set_reference; an empty
// schedule (the default) is the constant (xs, us) of OcpProblem and changes nothing.
//
//     ReferenceSchedule r = ReferenceSchedule::changes(xs, us, {5.0}, Xs_after, Us_after);
//     r.evaluate(6.0, xs_t, us_t);                       // allocation-free
//     r.preview(t, Ts, N, Xs, Us);                       // Xs (N+1) x nx, Us N x nu
//
// Common mistakes: the times are in the model's time unit, like Ts; the table's times must
// increase strictly; evaluate() writes into vectors of size nx and nu, it does not resize them.
#pragma once

#include "nmpc/core/types.hpp"
#include "nmpc/model/model.hpp"  // VectorRef

#include <vector>

namespace nmpc {

class ReferenceSchedule {
 public:
  enum class Kind {
    Constant,  ///< empty: the problem's xs, us
    Changes,   ///< piecewise constant: setpoint changes
    Table,     ///< piecewise linear between rows, held outside them
  };

  /// An empty schedule (Kind::Constant).
  ReferenceSchedule() = default;
  /// Setpoint changes: from times[i] on, xs = Xs.row(i) and us = Us.row(i); before times[0],
  /// (xs0, us0). Throws SetupError unless the times are finite and strictly increasing, the rows
  /// match xs0's and us0's sizes and every value is finite.
  static ReferenceSchedule changes(const Vector& xs0, const Vector& us0, const std::vector<double>& times,
                                   const Matrix& Xs, const Matrix& Us);
  /// A table, interpolated piecewise linearly; at least one row. Throws SetupError as changes().
  static ReferenceSchedule table(const std::vector<double>& times, const Matrix& Xs, const Matrix& Us);

  Kind kind() const { return kind_; }
  bool empty() const { return kind_ == Kind::Constant; }
  Index nx() const { return Xs_.cols(); }
  Index nu() const { return Us_.cols(); }
  /// The rows as given (for changes(): the base (xs0, us0) first, at time -inf).
  const std::vector<double>& times() const { return times_; }
  const Matrix& states() const { return Xs_; }
  const Matrix& inputs() const { return Us_; }

  /// The reference at time t into xs (nx) and us (nu). Not for an empty schedule. Allocates nothing.
  void evaluate(double t, VectorRef xs, VectorRef us) const;
  /// Stage k's reference at t + k Ts: Xs.row(k) for k = 0..N, Us.row(k) for k = 0..N-1 (both
  /// resized when their size is wrong, else allocation-free). Not for an empty schedule.
  void preview(double t, double Ts, int N, Matrix& Xs, Matrix& Us) const;

 private:
  /// The rows around t and the weight of `hi`: the reference is (1 - a) row(lo) + a row(hi).
  void locate(double t, Index& lo, Index& hi, double& a) const;

  Kind kind_ = Kind::Constant;
  std::vector<double> times_;
  Matrix Xs_, Us_;  ///< one row per time
};

/// Copies a per-stage reference (Xs: N+1 rows, Us: N rows) into the methods' stage vectors
/// (xs: N+1 entries, us: N, each already sized); throws SetupError naming the expected sizes.
void store_stage_reference(const Matrix& Xs, const Matrix& Us, std::vector<Vector>& xs, std::vector<Vector>& us);

}  // namespace nmpc
