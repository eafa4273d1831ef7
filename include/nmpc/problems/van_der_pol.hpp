// The Van der Pol oscillator of the paper (section 4.1), written as an nmpc model functor:
//     x1' = (1 - x2^2) x1 - x2 + u,    x2' = x1.
// It has no parameters. Also a compact example of how to write a model (see ode_model.hpp).
#pragma once

#include "nmpc/model/ode_model.hpp"

namespace nmpc::problems {

struct VanDerPol {
  static constexpr int nx = 2;
  static constexpr int nu = 1;

  static ModelInfo info() {
    ModelInfo i;
    i.name = "van-der-pol";
    i.state_names = {"x1", "x2"};
    i.state_units = {"", ""};
    i.control_names = {"u"};
    i.control_units = {""};
    i.time_unit = "s";
    return i;
  }

  template <class T>
  void operator()(const T* x, const T* u, const double* /*p*/, T* xdot) const {
    xdot[0] = (1.0 - x[1] * x[1]) * x[0] - x[1] + u[0];
    xdot[1] = x[0];
  }
};

}  // namespace nmpc::problems
