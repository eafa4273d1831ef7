// CvodesIntegrator: integrates a Model accurately over one sampling interval with the input held,
// using SUNDIALS CVODES (BDF, Newton, dense linear solver, the model's exact AD Jacobian). It is the
// plant of the closed-loop simulation, as in the authors' code (CVODES, rtol = atol = 1e-8).
//
//     CvodesIntegrator plant(model, {.rtol = 1e-8, .atol = 1e-8});
//     IntegrationResult r = plant.integrate(x, u, Ts, x_next);   // r.ok, r.message
//
// This header does not include SUNDIALS: src/integrate/cvodes_integrator.cpp is the only file that
// does. Common mistakes: the integrator owns a clone of the model, so changing a parameter of the
// original afterwards does not change the plant (which is how model mismatch is set up).
#pragma once

#include "nmpc/model/model.hpp"

#include <memory>
#include <string>

namespace nmpc {

struct CvodesOptions {
  double rtol = 1e-8;       ///< relative tolerance
  double atol = 1e-8;       ///< absolute tolerance
  long max_steps = 100000;  ///< internal steps per integrate() call

  /// Empty when usable, otherwise a message naming the bad field.
  std::string validate() const;
};

struct IntegrationResult {
  bool ok = false;
  std::string message;  ///< CVODES' flag name on failure
};

class CvodesIntegrator {
 public:
  CvodesIntegrator(const Model& model, const CvodesOptions& options = {});
  ~CvodesIntegrator();
  CvodesIntegrator(const CvodesIntegrator&) = delete;
  CvodesIntegrator& operator=(const CvodesIntegrator&) = delete;

  /// x_next = x(t + dt) from x(t) = x with u held constant. Never throws for a failed integration.
  IntegrationResult integrate(ConstVectorRef x, ConstVectorRef u, double dt, VectorRef x_next);

  const Model& model() const { return *model_; }

 private:
  struct Impl;
  std::unique_ptr<Model> model_;
  CvodesOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace nmpc
