// A model in other units: the twin of a functor's plant with states x_b = Dx x and inputs
// u_b = Du u (Dx, Du diagonal), f_b(x_b, u_b) = Dx f(Dx^-1 x_b, Du^-1 u_b); and the OCP that goes
// with it (weights Dx^-1 Q Dx^-1, Du^-1 R Du^-1, references and bounds scaled). The two OCPs are
// the same problem: their closed loops map onto each other exactly, and a solver that is
// insensitive to units takes the same iterations on both.
#pragma once

#include "nmpc/model/ode_model.hpp"
#include "nmpc/ocp/ocp_problem.hpp"

#include <array>
#include <memory>

namespace nmpc::test {

template <class Base>
struct Scaled {
  static constexpr int nx = Base::nx;
  static constexpr int nu = Base::nu;
  std::array<double, nx> dx{};
  std::array<double, nu> du{};

  static ModelInfo info() {
    ModelInfo i = Base::info();
    i.name += "-scaled";
    return i;
  }

  template <class T>
  void operator()(const T* xb, const T* ub, const double* p, T* xdot) const {
    T x[nx], u[nu], f[nx];
    for (int i = 0; i < nx; ++i) x[i] = xb[i] / dx[i];
    for (int i = 0; i < nu; ++i) u[i] = ub[i] / du[i];
    Base{}(x, u, p, f);
    for (int i = 0; i < nx; ++i) xdot[i] = dx[i] * f[i];
  }
};

/// The OCP `p` (whose model is OdeModel<Base>) in the units x_b = Dx x, u_b = Du u.
template <class Base>
OcpProblem scaled_problem(const OcpProblem& p, const Vector& dx, const Vector& du) {
  Scaled<Base> f;
  for (int i = 0; i < Base::nx; ++i) f.dx[i] = dx[i];
  for (int i = 0; i < Base::nu; ++i) f.du[i] = du[i];
  OcpProblem s = p;
  s.model = std::make_shared<OdeModel<Scaled<Base>>>(f);
  const Vector ix = dx.cwiseInverse(), iu = du.cwiseInverse();
  s.Q = ix.asDiagonal() * p.Q * ix.asDiagonal();
  s.QN = ix.asDiagonal() * p.QN * ix.asDiagonal();
  s.R = iu.asDiagonal() * p.R * iu.asDiagonal();
  s.xs = dx.cwiseProduct(p.xs);
  s.us = du.cwiseProduct(p.us);
  s.x_min = dx.cwiseProduct(p.x_min);
  s.x_max = dx.cwiseProduct(p.x_max);
  s.u_min = du.cwiseProduct(p.u_min);
  s.u_max = du.cwiseProduct(p.u_max);
  s.du_min = du.cwiseProduct(p.du_min);
  s.du_max = du.cwiseProduct(p.du_max);
  s.validate();
  return s;
}

}  // namespace nmpc::test
