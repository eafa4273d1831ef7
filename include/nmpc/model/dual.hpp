// Dual<T, N>: forward-mode automatic differentiation with N directions held inline.
//
// A Dual carries a value and N directional derivatives; arithmetic and the usual elementary
// functions propagate them by the chain rule. N is a compile-time constant, so a Dual lives on the
// stack and the hot path allocates nothing. Nesting gives second derivatives:
// Dual<Dual<double, N>, N> seeded in both levels yields the full Hessian (forward over forward).
//
//     Dual<double, 2> x(3.0, 0), y(2.0, 1);   // value, seed direction
//     auto z = x * sin(y);                     // z.d[0] = dz/dx, z.d[1] = dz/dy
//
// Common mistakes: a function of the model that branches on a value (if (x > 0)) differentiates the
// branch taken, as every forward-mode tool does; use value_of() to compare.
#pragma once

#include <array>
#include <cmath>
#include <type_traits>

// Every loop below runs over the N directions (or a Hessian's triangle), a compile-time constant:
// unrolled completely at -O2 the Dual stays in registers. Measured: the cart-pole's RK4 Jacobian
// (Dual<5>, one step) 970 -> 306 ns (GCC 12, -O2; -O3 alone gives 300).
#if defined(__clang__)
#define NMPC_DUAL_UNROLL _Pragma("clang loop unroll(full)")
#elif defined(__GNUC__)
#define NMPC_DUAL_UNROLL _Pragma("GCC unroll 32")
#else
#define NMPC_DUAL_UNROLL
#endif

// The arithmetic operators are forced inline: GCC left some out of line in a model's functor
// (operator-(double, Dual<5>) in the CSTR's, called once per use).
#define NMPC_AD_INLINE [[gnu::always_inline]] inline

namespace nmpc {

// So that model code inside namespace nmpc calls the same unqualified name for double and Dual.
using std::abs;
using std::acos;
using std::asin;
using std::atan;
using std::atan2;
using std::cos;
using std::cosh;
using std::exp;
using std::log;
using std::log10;
using std::pow;
using std::sin;
using std::sinh;
using std::sqrt;
using std::tan;
using std::tanh;

template <class T, int N>
struct Dual {
  T v{};
  std::array<T, N> d{};

  constexpr Dual() = default;
  constexpr Dual(double value) : v(value) {}  // NOLINT: implicit, constants mix freely
  Dual(const T& value, int seed) : v(value) { d[seed] = T(1.0); }
  template <class U = T, class = std::enable_if_t<!std::is_same_v<U, double>>>
  constexpr Dual(const T& value) : v(value) {}  // NOLINT

  Dual& operator+=(const Dual& o) {
    v += o.v;
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) d[i] += o.d[i];
    return *this;
  }
  Dual& operator-=(const Dual& o) {
    v -= o.v;
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) d[i] -= o.d[i];
    return *this;
  }
  Dual& operator*=(const Dual& o) {
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) d[i] = d[i] * o.v + v * o.d[i];
    v *= o.v;
    return *this;
  }
  Dual& operator/=(const Dual& o) {
    // The value is the quotient itself, not v * (1 / o.v): a Dual's value is then the plain
    // double computation's to the bit (the Jacobian pass gives the value pass's numbers).
    const T inv = T(1.0) / o.v;
    v = v / o.v;
    NMPC_DUAL_UNROLL
    for (int i = 0; i < N; ++i) d[i] = (d[i] - v * o.d[i]) * inv;
    return *this;
  }
};

template <class T>
struct is_dual : std::false_type {};
template <class T, int N>
struct is_dual<Dual<T, N>> : std::true_type {};

inline double value_of(double x) { return x; }
template <class T, int N>
double value_of(const Dual<T, N>& x) {
  return value_of(x.v);
}

template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator-(const Dual<T, N>& a) {
  Dual<T, N> r;
  r.v = -a.v;
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) r.d[i] = -a.d[i];
  return r;
}
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator+(Dual<T, N> a, const Dual<T, N>& b) { return a += b; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator-(Dual<T, N> a, const Dual<T, N>& b) { return a -= b; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator*(Dual<T, N> a, const Dual<T, N>& b) { return a *= b; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator/(Dual<T, N> a, const Dual<T, N>& b) { return a /= b; }

// Mixed operations with plain doubles, cheaper than promoting the double to a Dual.
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator+(Dual<T, N> a, double b) { a.v += b; return a; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator+(double b, Dual<T, N> a) { a.v += b; return a; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator-(Dual<T, N> a, double b) { a.v -= b; return a; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator-(double b, const Dual<T, N>& a) { return (-a) + b; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator*(Dual<T, N> a, double b) {
  a.v *= b;
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) a.d[i] *= b;
  return a;
}
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator*(double b, const Dual<T, N>& a) { return a * b; }
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator/(Dual<T, N> a, double b) {
  const double inv = 1.0 / b;
  a.v = a.v / b;  // the quotient, as the double computation's (see operator/=)
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) a.d[i] = a.d[i] * inv;
  return a;
}
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> operator/(double b, const Dual<T, N>& a) {
  Dual<T, N> r;
  r.v = b / a.v;
  const T dr = -r.v / a.v;
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) r.d[i] = dr * a.d[i];
  return r;
}

// Chain rule for a scalar function with value fv and derivative dfv at a.v.
template <class T, int N>
NMPC_AD_INLINE Dual<T, N> chain(const Dual<T, N>& a, const T& fv, const T& dfv) {
  Dual<T, N> r;
  r.v = fv;
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) r.d[i] = dfv * a.d[i];
  return r;
}

template <class T, int N>
Dual<T, N> exp(const Dual<T, N>& a) {
  using std::exp;
  const T e = exp(a.v);
  return chain(a, e, e);
}
template <class T, int N>
Dual<T, N> log(const Dual<T, N>& a) {
  using std::log;
  return chain(a, log(a.v), T(1.0) / a.v);
}
template <class T, int N>
Dual<T, N> sqrt(const Dual<T, N>& a) {
  using std::sqrt;
  const T s = sqrt(a.v);
  return chain(a, s, T(0.5) / s);
}
template <class T, int N>
Dual<T, N> sin(const Dual<T, N>& a) {
  using std::cos;
  using std::sin;
  return chain(a, sin(a.v), cos(a.v));
}
template <class T, int N>
Dual<T, N> cos(const Dual<T, N>& a) {
  using std::cos;
  using std::sin;
  return chain(a, cos(a.v), -sin(a.v));
}
template <class T, int N>
Dual<T, N> tan(const Dual<T, N>& a) {
  using std::tan;
  const T t = tan(a.v);
  return chain(a, t, T(1.0) + t * t);
}
template <class T, int N>
Dual<T, N> tanh(const Dual<T, N>& a) {
  using std::tanh;
  const T t = tanh(a.v);
  return chain(a, t, T(1.0) - t * t);
}
template <class T, int N>
Dual<T, N> atan(const Dual<T, N>& a) {
  using std::atan;
  return chain(a, atan(a.v), T(1.0) / (T(1.0) + a.v * a.v));
}
/// a^p for a constant exponent p.
template <class T, int N>
Dual<T, N> pow(const Dual<T, N>& a, double p) {
  using std::pow;
  return chain(a, pow(a.v, p), p * pow(a.v, p - 1.0));
}
template <class T, int N>
Dual<T, N> asin(const Dual<T, N>& a) {
  using std::asin;
  using std::sqrt;
  return chain(a, asin(a.v), T(1.0) / sqrt(T(1.0) - a.v * a.v));
}
template <class T, int N>
Dual<T, N> acos(const Dual<T, N>& a) {
  using std::acos;
  using std::sqrt;
  return chain(a, acos(a.v), T(-1.0) / sqrt(T(1.0) - a.v * a.v));
}
template <class T, int N>
Dual<T, N> sinh(const Dual<T, N>& a) {
  using std::cosh;
  using std::sinh;
  return chain(a, sinh(a.v), cosh(a.v));
}
template <class T, int N>
Dual<T, N> cosh(const Dual<T, N>& a) {
  using std::cosh;
  using std::sinh;
  return chain(a, cosh(a.v), sinh(a.v));
}
template <class T, int N>
Dual<T, N> log10(const Dual<T, N>& a) {
  using std::log10;
  return chain(a, log10(a.v), T(1.0 / std::log(10.0)) / a.v);
}
/// |a|; at a = 0 the derivative of the branch a >= 0 (+1), as every branch of forward mode.
template <class T, int N>
Dual<T, N> abs(const Dual<T, N>& a) {
  return value_of(a) < 0.0 ? -a : a;
}

/// f(a, b) from its value fv and partial derivatives fa, fb at (a.v, b.v).
template <class T, int N>
Dual<T, N> chain2(const Dual<T, N>& a, const Dual<T, N>& b, const T& fv, const T& fa, const T& fb) {
  Dual<T, N> r;
  r.v = fv;
  NMPC_DUAL_UNROLL
  for (int i = 0; i < N; ++i) r.d[i] = fa * a.d[i] + fb * b.d[i];
  return r;
}
template <class T, int N>
Dual<T, N> atan2(const Dual<T, N>& y, const Dual<T, N>& x) {
  using std::atan2;
  const T r2 = x.v * x.v + y.v * y.v;
  return chain2(y, x, atan2(y.v, x.v), x.v / r2, -y.v / r2);
}
/// a^b with both varying: d/da = b a^(b-1), d/db = a^b log a (finite for a > 0 only, as log).
template <class T, int N>
Dual<T, N> pow(const Dual<T, N>& a, const Dual<T, N>& b) {
  using std::log;
  using std::pow;
  const T f = pow(a.v, b.v);
  return chain2(a, b, f, b.v * pow(a.v, b.v - 1.0), f * log(a.v));
}
/// c^b for a constant base c > 0.
template <class T, int N>
Dual<T, N> pow(double c, const Dual<T, N>& b) {
  using std::pow;
  const T f = pow(c, b.v);
  return chain(b, f, f * std::log(c));
}

}  // namespace nmpc
