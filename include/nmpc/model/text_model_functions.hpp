// The operations of the text-model language on any scalar type (double, Dual, SecondOrder), as the
// generated code of a text model calls them and as the graph evaluator computes them on doubles:
// one definition, so a folded constant, an interpreted value and a compiled value agree bit for bit.
//
// Each wrapper calls the unqualified function with std's in scope, so that a Dual or SecondOrder
// argument finds its own overload (argument-dependent lookup into namespace nmpc).
#pragma once

#include "nmpc/model/dual.hpp"
#include "nmpc/model/second_order.hpp"

#include <cmath>

namespace nmpc::textfn {

// clang-format off
template <class T> T sin(const T& a) { using std::sin; return sin(a); }
template <class T> T cos(const T& a) { using std::cos; return cos(a); }
template <class T> T tan(const T& a) { using std::tan; return tan(a); }
template <class T> T asin(const T& a) { using std::asin; return asin(a); }
template <class T> T acos(const T& a) { using std::acos; return acos(a); }
template <class T> T atan(const T& a) { using std::atan; return atan(a); }
template <class T> T sinh(const T& a) { using std::sinh; return sinh(a); }
template <class T> T cosh(const T& a) { using std::cosh; return cosh(a); }
template <class T> T tanh(const T& a) { using std::tanh; return tanh(a); }
template <class T> T exp(const T& a) { using std::exp; return exp(a); }
template <class T> T log(const T& a) { using std::log; return log(a); }
template <class T> T log10(const T& a) { using std::log10; return log10(a); }
template <class T> T sqrt(const T& a) { using std::sqrt; return sqrt(a); }
template <class T> T abs(const T& a) { using std::abs; return abs(a); }
template <class T> T atan2(const T& y, const T& x) { using std::atan2; return atan2(y, x); }
template <class T> T min(const T& a, const T& b) { return value_of(b) < value_of(a) ? b : a; }
template <class T> T max(const T& a, const T& b) { return value_of(b) > value_of(a) ? b : a; }
// clang-format on

/// a^b for any mix of constant and varying arguments (a varying base with a constant exponent,
/// a constant base with a varying exponent, or both varying).
template <class A, class B>
auto pow(const A& a, const B& b) {
  using std::pow;
  return pow(a, b);
}

/// a^n for a whole number n, by repeated multiplication (n > 0) and one division (n < 0): the
/// derivatives are those of the product, exact at a = 0 too.
template <class T>
T powi(const T& a, int n) {
  const int m = n < 0 ? -n : n;
  if (m == 0) return T(1.0);
  T r = a;
  for (int i = 1; i < m; ++i) r = r * a;
  if (n < 0) return 1.0 / r;
  return r;
}

}  // namespace nmpc::textfn
