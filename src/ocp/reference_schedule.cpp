#include "nmpc/ocp/reference_schedule.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace nmpc {
namespace {

void check_rows(const std::vector<double>& times, const Matrix& Xs, const Matrix& Us, const char* what) {
  const std::string name(what);
  if (static_cast<Index>(times.size()) != Xs.rows() || static_cast<Index>(times.size()) != Us.rows())
    throw SetupError(name + ": " + std::to_string(times.size()) + " times but " + std::to_string(Xs.rows()) +
                     " state rows and " + std::to_string(Us.rows()) + " input rows");
  for (std::size_t i = 0; i < times.size(); ++i) {
    if (!std::isfinite(times[i])) throw SetupError(name + ": time " + std::to_string(i + 1) + " is not finite");
    if (i > 0 && !(times[i] > times[i - 1]))
      throw SetupError(name + ": times must increase strictly (time " + std::to_string(i + 1) + ")");
  }
  if (!Xs.allFinite() || !Us.allFinite()) throw SetupError(name + ": references must be finite");
}

}  // namespace

ReferenceSchedule ReferenceSchedule::changes(const Vector& xs0, const Vector& us0, const std::vector<double>& times,
                                             const Matrix& Xs, const Matrix& Us) {
  check_rows(times, Xs, Us, "reference changes");
  if (Xs.cols() != xs0.size() || Us.cols() != us0.size())
    throw SetupError("reference changes: rows of " + std::to_string(Xs.cols()) + " states and " +
                     std::to_string(Us.cols()) + " inputs, expected " + std::to_string(xs0.size()) + " and " +
                     std::to_string(us0.size()));
  if (!xs0.allFinite() || !us0.allFinite()) throw SetupError("reference changes: references must be finite");
  ReferenceSchedule r;
  r.kind_ = Kind::Changes;
  r.times_.reserve(times.size() + 1);
  r.times_.push_back(-kInf);
  r.times_.insert(r.times_.end(), times.begin(), times.end());
  r.Xs_.resize(Xs.rows() + 1, xs0.size());
  r.Us_.resize(Us.rows() + 1, us0.size());
  r.Xs_.row(0) = xs0.transpose();
  r.Us_.row(0) = us0.transpose();
  r.Xs_.bottomRows(Xs.rows()) = Xs;
  r.Us_.bottomRows(Us.rows()) = Us;
  return r;
}

ReferenceSchedule ReferenceSchedule::table(const std::vector<double>& times, const Matrix& Xs, const Matrix& Us) {
  if (times.empty()) throw SetupError("reference table: no rows");
  check_rows(times, Xs, Us, "reference table");
  ReferenceSchedule r;
  r.kind_ = Kind::Table;
  r.times_ = times;
  r.Xs_ = Xs;
  r.Us_ = Us;
  return r;
}

void ReferenceSchedule::locate(double t, Index& lo, Index& hi, double& a) const {
  const std::size_t n = times_.size();
  a = 0.0;
  if (kind_ == Kind::Changes) {
    // The last change at or before t (within rounding of the sample times).
    std::size_t i = 0;
    for (std::size_t j = 1; j < n; ++j)
      if (t >= times_[j] - 1e-9 * std::max(1.0, std::abs(times_[j]))) i = j;
    lo = hi = static_cast<Index>(i);
    return;
  }
  // Table: held outside [t_0, t_last], linear in between.
  if (!(t > times_.front())) {
    lo = hi = 0;
    return;
  }
  if (!(t < times_.back())) {
    lo = hi = static_cast<Index>(n) - 1;
    return;
  }
  hi = static_cast<Index>(std::upper_bound(times_.begin(), times_.end(), t) - times_.begin());
  lo = hi - 1;
  a = (t - times_[static_cast<std::size_t>(lo)]) /
      (times_[static_cast<std::size_t>(hi)] - times_[static_cast<std::size_t>(lo)]);
}

void ReferenceSchedule::evaluate(double t, VectorRef xs, VectorRef us) const {
  Index lo = 0, hi = 0;
  double a = 0.0;
  locate(t, lo, hi, a);
  if (lo == hi) {
    xs = Xs_.row(lo).transpose();
    us = Us_.row(lo).transpose();
  } else {
    xs = ((1.0 - a) * Xs_.row(lo) + a * Xs_.row(hi)).transpose();
    us = ((1.0 - a) * Us_.row(lo) + a * Us_.row(hi)).transpose();
  }
}

void ReferenceSchedule::preview(double t, double Ts, int N, Matrix& Xs, Matrix& Us) const {
  if (Xs.rows() != N + 1 || Xs.cols() != nx()) Xs.resize(N + 1, nx());
  if (Us.rows() != N || Us.cols() != nu()) Us.resize(N, nu());
  for (int k = 0; k <= N; ++k) {
    Index lo = 0, hi = 0;
    double a = 0.0;
    locate(t + k * Ts, lo, hi, a);
    if (lo == hi) {
      Xs.row(k) = Xs_.row(lo);
      if (k < N) Us.row(k) = Us_.row(lo);
    } else {
      Xs.row(k) = (1.0 - a) * Xs_.row(lo) + a * Xs_.row(hi);
      if (k < N) Us.row(k) = (1.0 - a) * Us_.row(lo) + a * Us_.row(hi);
    }
  }
}

void store_stage_reference(const Matrix& Xs, const Matrix& Us, std::vector<Vector>& xs, std::vector<Vector>& us) {
  const Index N = static_cast<Index>(us.size()), nx = xs.empty() ? 0 : xs[0].size(),
              nu = us.empty() ? 0 : us[0].size();
  if (static_cast<Index>(xs.size()) != N + 1 || Xs.rows() != N + 1 || Xs.cols() != nx || Us.rows() != N ||
      Us.cols() != nu)
    throw SetupError("set_reference: expected Xs " + std::to_string(N + 1) + "x" + std::to_string(nx) + " and Us " +
                     std::to_string(N) + "x" + std::to_string(nu) + ", got " + std::to_string(Xs.rows()) + "x" +
                     std::to_string(Xs.cols()) + " and " + std::to_string(Us.rows()) + "x" +
                     std::to_string(Us.cols()));
  for (Index k = 0; k <= N; ++k) xs[static_cast<std::size_t>(k)] = Xs.row(k).transpose();
  for (Index k = 0; k < N; ++k) us[static_cast<std::size_t>(k)] = Us.row(k).transpose();
}

}  // namespace nmpc
