// Scaling: the OCP in variables of order one, x~ = x / sx and u~ = u / su, so that a 350 K
// temperature and a 1 kmol/m3 concentration count alike in every tolerance of the solvers, and the
// QP's conditioning does not depend on the units (GRAMPC's xScale / uScale; IPOPT scales its NLP
// the same way from its gradients).
//
// The scaled problem is the same problem: its model is f~(x~, u~) = f(sx x~, su u~) / sx (and the
// RK4 map, which commutes with a diagonal change of variables, Phi~ = Phi(sx x~, su u~) / sx), its
// weights S Q S, its bounds and references divided by the scales, its path and terminal functions
// h(sx x~, su u~). ScaledModel and ScaledStageFunction wrap the originals with exact derivatives
// (chain rule through the diagonal), so the solvers see the same kind of model as before. The
// controller scales the measured state in and the input out (make_controller, ControllerOptions::
// scaling): the closed loop is unchanged up to the solvers' tolerances.
//
//     ScalingOptions s;  s.mode = ScalingMode::Automatic;      // or Given with s.x, s.u
//     Vector sx, su;  scaling_factors(problem, s, sx, su);
//     OcpProblem scaled = scale_problem(problem, sx, su);
//
// Common mistakes: a scale is a typical magnitude (the variable divided by it is of order one),
// not its inverse; it must be positive and finite.
#pragma once

#include "nmpc/ocp/ocp_problem.hpp"

#include <string>

namespace nmpc {

enum class ScalingMode {
  None,       ///< the solvers see the problem in its own units
  Automatic,  ///< from the references and bounds (scaling_factors)
  Given,      ///< ScalingOptions::x and ::u
};
/// "none" / "auto" / "given"; throws SetupError for another word.
ScalingMode parse_scaling_mode(const std::string& word);
const char* to_string(ScalingMode mode);

struct ScalingOptions {
  ScalingMode mode = ScalingMode::None;
  Vector x, u;  ///< Given: the typical magnitude of each state and input (positive)
};

/// The scales of `options` for `problem`. Automatic: per variable, |reference| when it is not zero,
/// else half the width of its bounds when both are finite, else the larger finite |bound|, else 1.
/// Throws SetupError when a given scale is missing, not positive or not finite.
void scaling_factors(const OcpProblem& problem, const ScalingOptions& options, Vector& sx, Vector& su);

/// The problem in x~ = x / sx, u~ = u / su (see above). The moving reference is left out: the
/// scaled controller scales the one it is given (set_reference).
OcpProblem scale_problem(const OcpProblem& problem, const Vector& sx, const Vector& su);

/// f~(x~, u~) = f(sx x~, su u~) / sx, with its derivatives and RK4 map, from `base`.
class ScaledModel final : public Model {
 public:
  ScaledModel(std::shared_ptr<const Model> base, Vector sx, Vector su);
  int nx() const override { return base_->nx(); }
  int nu() const override { return base_->nu(); }
  bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef xdot) const override;
  bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef xdot, MatrixRef J) const override;
  bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const override;
  bool rk4(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next) const override;
  bool rk4_jacobian(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next,
                    MatrixRef J) const override;
  bool rk4_hessian(ConstVectorRef x, ConstVectorRef u, double h, int M, ConstVectorRef lambda,
                   MatrixRef H) const override;
  std::unique_ptr<Model> clone() const override { return std::make_unique<ScaledModel>(*this); }

 private:
  std::shared_ptr<const Model> base_;
  Vector sx_, su_;
};

/// h~(x~, u~) = h(sx x~, su u~) with its derivatives, from `base` (outputs not scaled).
class ScaledStageFunction final : public StageFunction {
 public:
  ScaledStageFunction(std::shared_ptr<const StageFunction> base, Vector sx, Vector su);
  int nx() const override { return base_->nx(); }
  int nu() const override { return base_->nu(); }
  int ny() const override { return base_->ny(); }
  bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef y) const override;
  bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef y, MatrixRef J) const override;
  bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda, MatrixRef H) const override;
  bool depends_on_input(int row) const override { return base_->depends_on_input(row); }

 private:
  std::shared_ptr<const StageFunction> base_;
  Vector sx_, su_;
};

}  // namespace nmpc
