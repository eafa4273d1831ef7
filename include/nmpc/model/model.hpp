// Model: the runtime interface to a continuous-time ODE  x' = f(x, u; p)  and its exact derivatives.
//
// It is the first link of the chain model -> transcription -> NLP/QP -> solver -> controller ->
// closed loop -> report. A model is written once, as a functor templated on the scalar type (see
// ode_model.hpp); OdeModel<Functor> implements this interface with automatic differentiation, so
// transcriptions and solvers see values, Jacobians and Hessians without knowing the model.
//
// Besides f itself, the interface offers the RK4 map  x+ = Phi(x, u; h, M)  (M steps of size h/M)
// with its derivatives, differentiated through the integrator: that is what multiple shooting needs.
//
//     std::unique_ptr<Model> m = make_builtin_model("van-der-pol");
//     Vector xdot(m->nx());
//     m->eval(x, u, xdot);
//
// Common mistakes: every eval returns false, never throws, when the result is not finite (a
// division by a zero tank level, an overflowing exponential): callers must check it. Jacobians are
// nx x (nx + nu) with the state columns first; Hessians are (nx + nu) x (nx + nu), of the weighted
// sum lambda' f.
#pragma once

#include "nmpc/core/types.hpp"

#include <memory>
#include <string>
#include <vector>

namespace nmpc {

/// Names, units and parameters of a model: everything about it that is not the equations.
struct ModelInfo {
  std::string name;                          ///< e.g. "van-der-pol"
  std::vector<std::string> state_names;      ///< nx entries
  std::vector<std::string> state_units;      ///< nx entries ("" when dimensionless)
  std::vector<std::string> control_names;    ///< nu entries
  std::vector<std::string> control_units;    ///< nu entries
  std::string time_unit = "s";
  std::vector<std::string> parameter_names;  ///< np entries
  std::vector<double> parameter_values;      ///< np entries: the defaults, or the overridden values
};

using ConstVectorRef = Eigen::Ref<const Vector>;
using VectorRef = Eigen::Ref<Vector>;
using MatrixRef = Eigen::Ref<Matrix>;

class Model {
 public:
  virtual ~Model() = default;

  virtual int nx() const = 0;
  virtual int nu() const = 0;
  const ModelInfo& info() const { return info_; }

  /// Sets the parameter `name`; throws SetupError naming it if the model has no such parameter.
  void set_parameter(const std::string& name, double value);
  double parameter(const std::string& name) const;
  /// Renames the states and inputs (names only: messages, files, figures). Throws SetupError naming
  /// `state_names` or `control_names` when a count differs from nx or nu, or a name is empty.
  void rename(const std::vector<std::string>& state_names, const std::vector<std::string>& control_names);

  /// xdot = f(x, u).
  virtual bool eval(ConstVectorRef x, ConstVectorRef u, VectorRef xdot) const = 0;
  /// xdot = f(x, u) and J = [df/dx, df/du] (nx x (nx+nu)).
  virtual bool jacobian(ConstVectorRef x, ConstVectorRef u, VectorRef xdot, MatrixRef J) const = 0;
  /// H = sum_i lambda_i d2 f_i / dz2 with z = (x, u), (nx+nu) x (nx+nu).
  virtual bool hessian(ConstVectorRef x, ConstVectorRef u, ConstVectorRef lambda,
                       MatrixRef H) const = 0;

  /// x_next = Phi(x, u): M classical RK4 steps of size h / M with u held.
  virtual bool rk4(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next) const = 0;
  /// x_next and J = [dPhi/dx, dPhi/du].
  virtual bool rk4_jacobian(ConstVectorRef x, ConstVectorRef u, double h, int M, VectorRef x_next,
                            MatrixRef J) const = 0;
  /// H = sum_i lambda_i d2 Phi_i / dz2.
  virtual bool rk4_hessian(ConstVectorRef x, ConstVectorRef u, double h, int M,
                           ConstVectorRef lambda, MatrixRef H) const = 0;

  virtual std::unique_ptr<Model> clone() const = 0;

 protected:
  explicit Model(ModelInfo info) : info_(std::move(info)) {}
  ModelInfo info_;
};

/// The built-in models: "van-der-pol" and "cstr". Throws SetupError for an unknown name.
std::unique_ptr<Model> make_builtin_model(const std::string& name);
/// Names accepted by make_builtin_model.
std::vector<std::string> builtin_model_names();

}  // namespace nmpc
