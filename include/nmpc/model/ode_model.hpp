// OdeModel<Functor>: turns a model written once, as a functor templated on the scalar type, into a
// Model with exact first and second derivatives by forward-mode automatic differentiation (Dual).
//
// The functor declares its sizes at compile time, which lets every derivative live on the stack:
//
//     struct Pendulum {
//       static constexpr int nx = 2, nu = 1;
//       static ModelInfo info();        // names, units, parameter names and defaults
//       template <class T>
//       void operator()(const T* x, const T* u, const double* p, T* xdot) const {
//         xdot[0] = x[1];
//         xdot[1] = -p[0] * sin(x[0]) + u[0];
//       }
//     };
//     OdeModel<Pendulum> model;         // a Model: eval, jacobian, hessian, rk4, ...
//
// Common mistakes: call math functions unqualified (sin, not std::sin) so that the Dual overloads
// are found; write parameters as p[i] in the order of info().parameter_names.
#pragma once

#include "nmpc/model/dual.hpp"
#include "nmpc/model/model.hpp"
#include "nmpc/model/second_order.hpp"

#include <array>
#include <utility>
#include <cmath>

namespace nmpc {

namespace detail {

/// M classical RK4 steps of size h/M of the functor f, on any scalar type.
template <class T, int NX, int NU, class F>
void rk4_steps(const F& f, const std::array<T, NX>& x0, const std::array<T, NU>& u, const double* p,
               double h, int M, std::array<T, NX>& x) {
  const double dt = h / M;
  x = x0;
  std::array<T, NX> k1, k2, k3, k4, tmp;
  for (int step = 0; step < M; ++step) {
    f(x.data(), u.data(), p, k1.data());
    for (int i = 0; i < NX; ++i) tmp[i] = x[i] + (0.5 * dt) * k1[i];
    f(tmp.data(), u.data(), p, k2.data());
    for (int i = 0; i < NX; ++i) tmp[i] = x[i] + (0.5 * dt) * k2[i];
    f(tmp.data(), u.data(), p, k3.data());
    for (int i = 0; i < NX; ++i) tmp[i] = x[i] + dt * k3[i];
    f(tmp.data(), u.data(), p, k4.data());
    for (int i = 0; i < NX; ++i) x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
  }
}

}  // namespace detail

template <class Functor>
class OdeModel final : public Model {
 public:
  static constexpr int NX = Functor::nx;
  static constexpr int NU = Functor::nu;
  static constexpr int NZ = NX + NU;
  using D1 = Dual<double, NZ>;
  using D2 = SecondOrder<NZ>;  // the gradient and one triangle of the Hessian

  explicit OdeModel(Functor functor = Functor()) : Model(Functor::info()), f_(functor) {}
  /// With names, units and parameters given at run time (text models, model_jit.hpp).
  OdeModel(Functor functor, ModelInfo info) : Model(std::move(info)), f_(functor) {}

  int nx() const override { return NX; }
  int nu() const override { return NU; }

  bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef xdot) const override {
    std::array<double, NX> xs, out;
    std::array<double, NU> us;
    load(x, u, xs, us);
    f_(xs.data(), us.data(), params(), out.data());
    return store_values(out, xdot);
  }

  bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef xdot, MatrixRef J) const override {
    std::array<D1, NX> xs, out;
    std::array<D1, NU> us;
    seed1(x, u, xs, us);
    f_(xs.data(), us.data(), params(), out.data());
    return store_jacobian(out, xdot, J);
  }

  bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const override {
    std::array<D2, NX> xs, out;
    std::array<D2, NU> us;
    seed2(x, u, xs, us);
    f_(xs.data(), us.data(), params(), out.data());
    return store_hessian(out, lambda, H);
  }

  bool rk4(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next) const override {
    std::array<double, NX> xs, out;
    std::array<double, NU> us;
    load(x, u, xs, us);
    detail::rk4_steps<double, NX, NU>(f_, xs, us, params(), h, M, out);
    return store_values(out, x_next);
  }

  bool rk4_jacobian(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next,
                    MatrixRef J) const override {
    std::array<D1, NX> xs, out;
    std::array<D1, NU> us;
    seed1(x, u, xs, us);
    detail::rk4_steps<D1, NX, NU>(f_, xs, us, params(), h, M, out);
    return store_jacobian(out, x_next, J);
  }

  bool rk4_hessian(ConstVectorRef x, ConstVectorRef u, double h, int M, ConstVectorRef lambda,
                   MatrixRef H) const override {
    std::array<D2, NX> xs, out;
    std::array<D2, NU> us;
    seed2(x, u, xs, us);
    detail::rk4_steps<D2, NX, NU>(f_, xs, us, params(), h, M, out);
    return store_hessian(out, lambda, H);
  }

  std::unique_ptr<Model> clone() const override { return std::make_unique<OdeModel>(*this); }

 private:
  const double* params() const { return info_.parameter_values.data(); }

  static void load(ConstVectorRef x, ConstVectorRef u, std::array<double, NX>& xs,
                   std::array<double, NU>& us) {
    for (int i = 0; i < NX; ++i) xs[i] = x[i];
    for (int i = 0; i < NU; ++i) us[i] = u[i];
  }
  static void seed1(ConstVectorRef x, ConstVectorRef u, std::array<D1, NX>& xs,
                    std::array<D1, NU>& us) {
    for (int i = 0; i < NX; ++i) xs[i] = D1(x[i], i);
    for (int i = 0; i < NU; ++i) us[i] = D1(u[i], NX + i);
  }
  static void seed2(ConstVectorRef x, ConstVectorRef u, std::array<D2, NX>& xs,
                    std::array<D2, NU>& us) {
    for (int i = 0; i < NX; ++i) xs[i] = D2(x[i], i);
    for (int i = 0; i < NU; ++i) us[i] = D2(u[i], NX + i);
  }
  static bool store_values(const std::array<double, NX>& out, VectorRef y) {
    bool finite = true;
    for (int i = 0; i < NX; ++i) {
      y[i] = out[i];
      finite = finite && std::isfinite(out[i]);
    }
    return finite;
  }
  static bool store_jacobian(const std::array<D1, NX>& out, VectorRef y, MatrixRef J) {
    bool finite = true;
    for (int r = 0; r < NX; ++r) {
      y[r] = out[r].v;
      finite = finite && std::isfinite(out[r].v);
      for (int c = 0; c < NZ; ++c) {
        J(r, c) = out[r].d[c];
        finite = finite && std::isfinite(out[r].d[c]);
      }
    }
    return finite;
  }
  static bool store_hessian(const std::array<D2, NX>& out, ConstVectorRef lambda, MatrixRef H) {
    // Finite when every entry is: s - s is 0 for a finite s and NaN for an infinite or NaN one.
    double check = 0.0;
    for (int i = 0; i < NZ; ++i) {
      for (int j = 0; j <= i; ++j) {
        double s = 0.0;
        for (int r = 0; r < NX; ++r) s += lambda[r] * out[r].h[D2::at(i, j)];
        H(i, j) = s;
        H(j, i) = s;
        check += s - s;
      }
    }
    return check == 0.0;
  }

  Functor f_;
};

}  // namespace nmpc
