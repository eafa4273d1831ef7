// SecondOrder<N>: forward-mode automatic differentiation to second order in N directions, with the
// Hessian stored once (its lower triangle).
//
// A SecondOrder carries a value, its gradient and its Hessian; arithmetic and the elementary
// functions of dual.hpp propagate them by the chain rule (for a product, H(ab) = a H(b) + b H(a) +
// g(a) g(b)' + g(b) g(a)'). It gives what Dual<Dual<double, N>, N> gives, with 1 + N + N(N+1)/2
// numbers instead of (1 + N)^2: nested duals hold the gradient twice and the Hessian's both
// triangles, and pay for them in every operation. OdeModel uses it for every Hessian.
//
//     SecondOrder<2> x(3.0, 0), y(2.0, 1);   // value, seed direction
//     auto z = x * sin(y);                    // z.g[0] = dz/dx, z.hessian(1, 0) = d2z/dxdy
//
// Common mistakes: as for Dual, a branch on a value (if (x > 0)) differentiates the branch taken;
// compare value_of(x).
#pragma once

#include "nmpc/model/dual.hpp"

#include <array>
#include <cmath>

namespace nmpc {

template <int N>
struct SecondOrder {
  static constexpr int kTriangle = N * (N + 1) / 2;
  /// Position of H(i, j), i >= j, in the packed lower triangle.
  static constexpr int at(int i, int j) { return i * (i + 1) / 2 + j; }

  double v = 0.0;
  std::array<double, N> g{};
  std::array<double, kTriangle> h{};  ///< lower triangle, row by row

  constexpr SecondOrder() = default;
  constexpr SecondOrder(double value) : v(value) {}  // NOLINT: implicit, constants mix freely
  SecondOrder(double value, int seed) : v(value) { g[seed] = 1.0; }

  double hessian(int i, int j) const { return i >= j ? h[at(i, j)] : h[at(j, i)]; }

  SecondOrder& operator+=(const SecondOrder& o) {
    v += o.v;
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) g[i] += o.g[i];
    NMPC_DUAL_UNROLL
    for (int t = 0; t < kTriangle; ++t) h[t] += o.h[t];
    return *this;
  }
  SecondOrder& operator-=(const SecondOrder& o) {
    v -= o.v;
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) g[i] -= o.g[i];
    NMPC_DUAL_UNROLL
    for (int t = 0; t < kTriangle; ++t) h[t] -= o.h[t];
    return *this;
  }
  SecondOrder& operator*=(const SecondOrder& o) {
    NMPC_DUAL_UNROLL
    for (int i = 0, t = 0; i < N; ++i)
      for (int j = 0; j <= i; ++j, ++t) h[t] = v * o.h[t] + o.v * h[t] + g[i] * o.g[j] + g[j] * o.g[i];
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) g[i] = v * o.g[i] + o.v * g[i];
    v *= o.v;
    return *this;
  }
  SecondOrder& operator*=(double b) {
    v *= b;
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) g[i] *= b;
    NMPC_DUAL_UNROLL
    for (int t = 0; t < kTriangle; ++t) h[t] *= b;
    return *this;
  }
};

template <int N>
double value_of(const SecondOrder<N>& x) {
  return x.v;
}

/// f(a) from f's value f0 and first and second derivatives f1, f2 at a.v.
template <int N>
SecondOrder<N> chain(const SecondOrder<N>& a, double f0, double f1, double f2) {
  SecondOrder<N> r;
  r.v = f0;
  NMPC_DUAL_UNROLL
  for (int i = 0, t = 0; i < N; ++i)
    for (int j = 0; j <= i; ++j, ++t) r.h[t] = f1 * a.h[t] + f2 * a.g[i] * a.g[j];
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) r.g[i] = f1 * a.g[i];
  return r;
}

template <int N>
SecondOrder<N> operator-(SecondOrder<N> a) {
  a *= -1.0;
  return a;
}
template <int N>
SecondOrder<N> operator+(SecondOrder<N> a, const SecondOrder<N>& b) { return a += b; }
template <int N>
SecondOrder<N> operator-(SecondOrder<N> a, const SecondOrder<N>& b) { return a -= b; }
template <int N>
SecondOrder<N> operator*(SecondOrder<N> a, const SecondOrder<N>& b) { return a *= b; }
template <int N>
SecondOrder<N> operator/(const SecondOrder<N>& a, const SecondOrder<N>& b) {
  const double inv = 1.0 / b.v;
  return a * chain(b, inv, -inv * inv, 2.0 * inv * inv * inv);
}

// Mixed operations with plain doubles, cheaper than promoting the double.
template <int N>
SecondOrder<N> operator+(SecondOrder<N> a, double b) { a.v += b; return a; }
template <int N>
SecondOrder<N> operator+(double b, SecondOrder<N> a) { a.v += b; return a; }
template <int N>
SecondOrder<N> operator-(SecondOrder<N> a, double b) { a.v -= b; return a; }
template <int N>
SecondOrder<N> operator-(double b, const SecondOrder<N>& a) { return (-a) + b; }
template <int N>
SecondOrder<N> operator*(SecondOrder<N> a, double b) { return a *= b; }
template <int N>
SecondOrder<N> operator*(double b, SecondOrder<N> a) { return a *= b; }
template <int N>
SecondOrder<N> operator/(SecondOrder<N> a, double b) { return a *= 1.0 / b; }
template <int N>
SecondOrder<N> operator/(double b, const SecondOrder<N>& a) {
  const double inv = 1.0 / a.v;
  return chain(a, b * inv, -b * inv * inv, 2.0 * b * inv * inv * inv);
}

template <int N>
SecondOrder<N> exp(const SecondOrder<N>& a) {
  const double e = std::exp(a.v);
  return chain(a, e, e, e);
}
template <int N>
SecondOrder<N> log(const SecondOrder<N>& a) {
  const double inv = 1.0 / a.v;
  return chain(a, std::log(a.v), inv, -inv * inv);
}
template <int N>
SecondOrder<N> sqrt(const SecondOrder<N>& a) {
  const double s = std::sqrt(a.v);
  return chain(a, s, 0.5 / s, -0.25 / (s * a.v));
}
template <int N>
SecondOrder<N> sin(const SecondOrder<N>& a) {
  const double s = std::sin(a.v), c = std::cos(a.v);
  return chain(a, s, c, -s);
}
template <int N>
SecondOrder<N> cos(const SecondOrder<N>& a) {
  const double s = std::sin(a.v), c = std::cos(a.v);
  return chain(a, c, -s, -c);
}
template <int N>
SecondOrder<N> tan(const SecondOrder<N>& a) {
  const double t = std::tan(a.v), d = 1.0 + t * t;
  return chain(a, t, d, 2.0 * t * d);
}
template <int N>
SecondOrder<N> tanh(const SecondOrder<N>& a) {
  const double t = std::tanh(a.v), d = 1.0 - t * t;
  return chain(a, t, d, -2.0 * t * d);
}
template <int N>
SecondOrder<N> atan(const SecondOrder<N>& a) {
  const double d = 1.0 / (1.0 + a.v * a.v);
  return chain(a, std::atan(a.v), d, -2.0 * a.v * d * d);
}
/// a^p for a constant exponent p.
template <int N>
SecondOrder<N> pow(const SecondOrder<N>& a, double p) {
  return chain(a, std::pow(a.v, p), p * std::pow(a.v, p - 1.0), p * (p - 1.0) * std::pow(a.v, p - 2.0));
}
template <int N>
SecondOrder<N> asin(const SecondOrder<N>& a) {
  const double w = 1.0 - a.v * a.v, d = 1.0 / std::sqrt(w);
  return chain(a, std::asin(a.v), d, a.v * d / w);
}
template <int N>
SecondOrder<N> acos(const SecondOrder<N>& a) {
  const double w = 1.0 - a.v * a.v, d = 1.0 / std::sqrt(w);
  return chain(a, std::acos(a.v), -d, -a.v * d / w);
}
template <int N>
SecondOrder<N> sinh(const SecondOrder<N>& a) {
  const double s = std::sinh(a.v), c = std::cosh(a.v);
  return chain(a, s, c, s);
}
template <int N>
SecondOrder<N> cosh(const SecondOrder<N>& a) {
  const double s = std::sinh(a.v), c = std::cosh(a.v);
  return chain(a, c, s, c);
}
template <int N>
SecondOrder<N> log10(const SecondOrder<N>& a) {
  const double inv = 1.0 / (a.v * std::log(10.0));
  return chain(a, std::log10(a.v), inv, -inv / a.v);
}
/// |a|; at a = 0 the derivatives of the branch a >= 0, as every branch of forward mode.
template <int N>
SecondOrder<N> abs(const SecondOrder<N>& a) {
  return a.v < 0.0 ? -a : a;
}

/// f(a, b) from its value f0, gradient (fa, fb) and Hessian (faa, fab, fbb) at (a.v, b.v).
template <int N>
SecondOrder<N> chain2(const SecondOrder<N>& a, const SecondOrder<N>& b, double f0, double fa, double fb,
                      double faa, double fab, double fbb) {
  SecondOrder<N> r;
  r.v = f0;
  NMPC_DUAL_UNROLL
  for (int i = 0, t = 0; i < N; ++i)
    for (int j = 0; j <= i; ++j, ++t)
      r.h[t] = fa * a.h[t] + fb * b.h[t] + faa * a.g[i] * a.g[j] + fbb * b.g[i] * b.g[j] +
               fab * (a.g[i] * b.g[j] + b.g[i] * a.g[j]);
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) r.g[i] = fa * a.g[i] + fb * b.g[i];
  return r;
}
template <int N>
SecondOrder<N> atan2(const SecondOrder<N>& y, const SecondOrder<N>& x) {
  const double r2 = x.v * x.v + y.v * y.v, r4 = r2 * r2;
  return chain2(y, x, std::atan2(y.v, x.v), x.v / r2, -y.v / r2, -2.0 * x.v * y.v / r4,
                (y.v * y.v - x.v * x.v) / r4, 2.0 * x.v * y.v / r4);
}
/// a^b with both varying (finite for a > 0 only, as log a).
template <int N>
SecondOrder<N> pow(const SecondOrder<N>& a, const SecondOrder<N>& b) {
  const double f = std::pow(a.v, b.v), la = std::log(a.v), g = std::pow(a.v, b.v - 1.0);
  return chain2(a, b, f, b.v * g, f * la, b.v * (b.v - 1.0) * std::pow(a.v, b.v - 2.0), g * (1.0 + b.v * la),
                f * la * la);
}
/// c^b for a constant base c > 0.
template <int N>
SecondOrder<N> pow(double c, const SecondOrder<N>& b) {
  const double f = std::pow(c, b.v), lc = std::log(c);
  return chain(b, f, f * lc, f * lc * lc);
}

}  // namespace nmpc
