// StageFunction: a vector function y = h(x, u; p) of one stage's state and input, with exact
// first and second derivatives: the nonlinear path and terminal constraints of an OCP
// (ocp_problem.hpp, docs/formulation.md "Nonlinear constraints").
//
// It is written once, as a functor templated on the scalar type, like a model (ode_model.hpp);
// AdStageFunction<Functor> differentiates it with the same forward-mode AD (Dual, SecondOrder):
//
//     struct KeepOut {                       // (x1 - 0.5)^2 + x2^2 >= 0.04
//       static constexpr int nx = 2, nu = 1, ny = 1;
//       template <class T>
//       void operator()(const T* x, const T* u, const double* p, T* y) const {
//         y[0] = (x[0] - 0.5) * (x[0] - 0.5) + x[1] * x[1];
//       }
//     };
//     auto h = std::make_shared<AdStageFunction<KeepOut>>();   // parameters: none
//
// Text constraints in a scenario file ([constraints.path.NAME], text_model.hpp) are compiled
// into the same class, so both are as fast.
//
// Common mistakes: a terminal constraint is a function of x alone; it is still called with an
// input vector (of zeros) of the model's nu, and must not depend on it. Call math functions
// unqualified (sin, not std::sin), as in a model.
#pragma once

#include "nmpc/model/dual.hpp"
#include "nmpc/model/model.hpp"
#include "nmpc/model/second_order.hpp"

#include <array>
#include <cmath>
#include <memory>
#include <vector>

namespace nmpc {

class StageFunction {
 public:
  virtual ~StageFunction() = default;

  virtual int nx() const = 0;
  virtual int nu() const = 0;
  /// Number of outputs (constraint rows).
  virtual int ny() const = 0;

  /// y = h(x, u). False when a value is not finite.
  virtual bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef y) const = 0;
  /// y and J = [dh/dx, dh/du] (ny x (nx + nu)).
  virtual bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef y, MatrixRef J) const = 0;
  /// H = sum_i lambda_i d2 h_i / dz2 with z = (x, u), (nx + nu) x (nx + nu).
  virtual bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const = 0;

  /// Whether output `row` depends on the input u. A row that does not cannot be changed at
  /// stage 0 (x_0 is the measured state) and is not imposed there, as the state bounds are not.
  /// The default probes dh/du at a few fixed points; a functor that knows better says so with a
  /// `static bool depends_on_input(int row)` (generated text constraints do).
  virtual bool depends_on_input(int row) const;
};

/// The functor's outputs differentiated by forward-mode AD. `parameters` are the functor's p
/// (a copy is kept).
template <class Functor>
class AdStageFunction final : public StageFunction {
 public:
  static constexpr int NX = Functor::nx;
  static constexpr int NU = Functor::nu;
  static constexpr int NY = Functor::ny;
  static constexpr int NZ = NX + NU;
  using D1 = Dual<double, NZ>;
  using D2 = SecondOrder<NZ>;

  explicit AdStageFunction(Functor functor = Functor(), std::vector<double> parameters = {})
      : f_(functor), p_(std::move(parameters)) {}

  int nx() const override { return NX; }
  int nu() const override { return NU; }
  int ny() const override { return NY; }

  bool depends_on_input(int row) const override {
    if constexpr (requires { Functor::depends_on_input(0); }) return Functor::depends_on_input(row);
    else return StageFunction::depends_on_input(row);
  }

  bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef y) const override {
    std::array<double, NX> xs;
    std::array<double, NU> us;
    std::array<double, NY> out;
    for (int i = 0; i < NX; ++i) xs[i] = x[i];
    for (int i = 0; i < NU; ++i) us[i] = u[i];
    f_(xs.data(), us.data(), p_.data(), out.data());
    bool finite = true;
    for (int i = 0; i < NY; ++i) {
      y[i] = out[i];
      finite = finite && std::isfinite(out[i]);
    }
    return finite;
  }

  bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef y, MatrixRef J) const override {
    std::array<D1, NX> xs;
    std::array<D1, NU> us;
    std::array<D1, NY> out;
    for (int i = 0; i < NX; ++i) xs[i] = D1(x[i], i);
    for (int i = 0; i < NU; ++i) us[i] = D1(u[i], NX + i);
    f_(xs.data(), us.data(), p_.data(), out.data());
    bool finite = true;
    for (int r = 0; r < NY; ++r) {
      y[r] = out[r].v;
      finite = finite && std::isfinite(out[r].v);
      for (int c = 0; c < NZ; ++c) {
        J(r, c) = out[r].d[c];
        finite = finite && std::isfinite(out[r].d[c]);
      }
    }
    return finite;
  }

  bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const override {
    std::array<D2, NX> xs;
    std::array<D2, NU> us;
    std::array<D2, NY> out;
    for (int i = 0; i < NX; ++i) xs[i] = D2(x[i], i);
    for (int i = 0; i < NU; ++i) us[i] = D2(u[i], NX + i);
    f_(xs.data(), us.data(), p_.data(), out.data());
    for (int i = 0; i < NZ; ++i) {
      for (int j = 0; j <= i; ++j) {
        double s = 0.0;
        for (int r = 0; r < NY; ++r) s += lambda[r] * out[r].h[D2::at(i, j)];
        H(i, j) = s;
        H(j, i) = s;
      }
    }
    return H.allFinite();
  }

 private:
  Functor f_;
  std::vector<double> p_;
};

}  // namespace nmpc
