// The step-length rules of the primal-dual interior points (RiccatiIpm, CondensedIpm) on their
// flat arrays of inequality sides: lam, t, their steps dlam, dt, and mask (1 finite side, 0 absent).
#pragma once

#include "nmpc/core/types.hpp"

#include <algorithm>
#include <array>
#include <limits>

namespace nmpc::detail::ipm {

/// min(cap, the largest alpha keeping t + alpha dt >= 0 and lam + alpha dlam >= 0) over n sides.
/// A side is divided only when it cuts the current alpha (a few times per call, not twice a side).
inline double max_step(Index n, const double* lam, const double* t, const double* dlam, const double* dt, double cap) {
  double alpha = cap;
  for (Index i = 0; i < n; ++i) {
    if (t[i] + alpha * dt[i] < 0.0) alpha = std::min(alpha, -t[i] / dt[i]);
    if (lam[i] + alpha * dlam[i] < 0.0) alpha = std::min(alpha, -lam[i] / dlam[i]);
  }
  return alpha;
}

/// Backtracks alpha (by 0.8, at most 40 times) until every finite side keeps
/// lam_i t_i >= centrality x their mean at the new point (the wide neighbourhood of the central
/// path). Without it Mehrotra's aggressive steps drive a few slacks to 1e-20 while mu is still
/// 1e-8; W = lam / t then exceeds 1e20 and the Newton step loses every digit of stationarity.
/// n_active: the number of finite sides.
inline double centred_step(Index n, Index n_active, const double* lam, const double* t, const double* dlam,
                           const double* dt, const double* mask, double centrality, double alpha) {
  constexpr double kBig = 1e300;
  const double m = static_cast<double>(n_active);
  auto search = [&](double gamma, double a, bool& found) {
    found = false;
    for (int trial = 0; trial < 40; ++trial) {
      double gap = 0.0, min_pair = kBig;
      for (Index i = 0; i < n; ++i) {
        const double pair = (lam[i] + a * dlam[i]) * (t[i] + a * dt[i]);
        const bool on = mask[i] != 0.0;
        gap += on ? pair : 0.0;
        min_pair = std::min(min_pair, on ? pair : kBig);
      }
      if (min_pair >= gamma * gap / m) {
        found = true;
        return a;
      }
      a *= 0.8;
    }
    return a;
  };
  bool found = false;
  const double a = search(centrality, alpha, found);
  if (found) return a;
  // The rule asks min lam_i t_i >= gamma x mean. A current point that breaks it already (a cold
  // start far outside large bounds: the badly scaled reactor's temperatures, 1e2..1e3 from
  // x = 0) can make every alpha fail: 40 cuts to 0.8^40 = 1.3e-4 at every iteration, and the
  // solve crept to its cap. Such a point must then only not lose more than half its centrality.
  double gap0 = 0.0, min0 = kBig;
  for (Index i = 0; i < n; ++i) {
    if (mask[i] == 0.0) continue;
    gap0 += lam[i] * t[i];
    min0 = std::min(min0, lam[i] * t[i]);
  }
  if (!(gap0 > 0.0) || min0 * m >= centrality * gap0) return a;
  return search(0.5 * min0 * m / gap0, alpha, found);
}

/// The primal and dual residuals of the last kWindow iterations. A certificate is trusted only
/// while its residual stalls: a Farkas certificate while the primal residual does (it cannot reach
/// zero on an infeasible problem, and it falls by orders of magnitude within a few iterations on a
/// feasible one), a recession direction while stationarity does. This guards against
/// rounding-made certificates on badly scaled problems.
class StallMonitor {
 public:
  static constexpr std::size_t kWindow = 4;

  StallMonitor() {
    primal_.fill(kNone);
    dual_.fill(kNone);
  }
  /// The residuals of the current iterate (once per iteration, before the tests).
  void record(double primal, double dual) {
    std::rotate(primal_.begin(), primal_.begin() + 1, primal_.end());
    primal_.back() = primal;
    std::rotate(dual_.begin(), dual_.begin() + 1, dual_.end());
    dual_.back() = dual;
  }
  /// `now` is above `tol` and above a tenth of the residual recorded kWindow - 1 iterations ago.
  bool primal_stalled(double now, double tol) const { return now > tol && now > 0.1 * primal_.front(); }
  bool dual_stalled(double now, double tol) const { return now > tol && now > 0.1 * dual_.front(); }

 private:
  static constexpr double kNone = 1e300;  // before kWindow iterations: nothing stalls
  std::array<double, kWindow> primal_{}, dual_{};
};

/// A warm solve's cold restart (RiccatiIpmOptions::warm_start_restart_after), for both interior
/// points: while in its warm phase the loop may go back to the cold point once, after
/// `restart_after` iterations or when the warm iterate fails numerically; `base` is the iteration
/// at which the cold part began, so that max_iterations caps the cold part alone.
class WarmRestart {
 public:
  WarmRestart(bool warm_start, int restart_after) : warm_(warm_start && restart_after > 0), after_(restart_after) {}
  /// Still warm: a failure of the iterate restarts instead of ending the solve.
  bool warm() const { return warm_; }
  /// The warm phase has had its iterations.
  bool due(int it) const { return warm_ && it >= after_; }
  /// The cold part begins at iteration `it` (the caller has reset the iterate to the cold point).
  void begin_cold(int it, StallMonitor& stall, bool& cold_restart) {
    warm_ = false;
    base_ = it;
    stall = StallMonitor{};
    cold_restart = true;
  }
  bool capped(int it, int max_iterations) const { return it - base_ >= max_iterations; }

 private:
  bool warm_;
  int after_;
  int base_ = 0;
};

}  // namespace nmpc::detail::ipm
