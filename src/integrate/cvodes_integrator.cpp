// The only file that includes SUNDIALS.
#include "nmpc/integrate/cvodes_integrator.hpp"

#include <cvodes/cvodes.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <cmath>
#include <cstdlib>

namespace nmpc {

std::string CvodesOptions::validate() const {
  if (!(rtol > 0.0) || !std::isfinite(rtol)) return "rtol must be a positive number";
  if (!(atol > 0.0) || !std::isfinite(atol)) return "atol must be a positive number";
  if (max_steps < 1) return "max_steps must be >= 1";
  return {};
}

struct CvodesIntegrator::Impl {
  SUNContext ctx = nullptr;
  N_Vector y = nullptr;
  SUNMatrix A = nullptr;
  SUNLinearSolver LS = nullptr;
  void* mem = nullptr;
  const Model* model = nullptr;
  int nx = 0;
  Vector u, x, xdot;
  Matrix J;

  ~Impl() {
    if (mem) CVodeFree(&mem);
    if (LS) SUNLinSolFree(LS);
    if (A) SUNMatDestroy(A);
    if (y) N_VDestroy(y);
    if (ctx) SUNContext_Free(&ctx);
  }

  static int rhs(realtype, N_Vector y, N_Vector ydot, void* data) {
    auto* self = static_cast<Impl*>(data);
    Eigen::Map<const Vector> xs(N_VGetArrayPointer(y), self->nx);
    Eigen::Map<Vector> out(N_VGetArrayPointer(ydot), self->nx);
    return self->model->eval(xs, self->u, out) ? 0 : 1;  // > 0: recoverable, CVODES retries smaller
  }

  static int jac(realtype, N_Vector y, N_Vector, SUNMatrix Jm, void* data, N_Vector, N_Vector, N_Vector) {
    auto* self = static_cast<Impl*>(data);
    Eigen::Map<const Vector> xs(N_VGetArrayPointer(y), self->nx);
    if (!self->model->jacobian(xs, self->u, self->xdot, self->J)) return 1;
    for (int c = 0; c < self->nx; ++c) {
      realtype* col = SUNDenseMatrix_Column(Jm, c);
      for (int r = 0; r < self->nx; ++r) col[r] = self->J(r, c);
    }
    return 0;
  }
};

CvodesIntegrator::CvodesIntegrator(const Model& model, const CvodesOptions& options)
    : model_(model.clone()), options_(options), impl_(new Impl) {
  if (std::string err = options_.validate(); !err.empty()) throw SetupError("plant: " + err);
  Impl& s = *impl_;
  s.model = model_.get();
  s.nx = model_->nx();
  s.u.setZero(model_->nu());
  s.x.setZero(s.nx);
  s.xdot.setZero(s.nx);
  s.J.setZero(s.nx, s.nx + model_->nu());
  if (SUNContext_Create(nullptr, &s.ctx) != 0) throw SetupError("plant: SUNContext_Create failed");
  s.y = N_VNew_Serial(s.nx, s.ctx);
  N_VConst(0.0, s.y);
  s.mem = CVodeCreate(CV_BDF, s.ctx);
  if (!s.y || !s.mem || CVodeInit(s.mem, &Impl::rhs, 0.0, s.y) != CV_SUCCESS)
    throw SetupError("plant: CVODES initialisation failed");
  CVodeSStolerances(s.mem, options_.rtol, options_.atol);
  CVodeSetUserData(s.mem, &s);
  CVodeSetMaxNumSteps(s.mem, options_.max_steps);
  s.A = SUNDenseMatrix(s.nx, s.nx, s.ctx);
  s.LS = SUNLinSol_Dense(s.y, s.A, s.ctx);
  if (CVodeSetLinearSolver(s.mem, s.LS, s.A) != CV_SUCCESS) throw SetupError("plant: CVODES linear solver");
  CVodeSetJacFn(s.mem, &Impl::jac);
  // Failures are reported through IntegrationResult; keep CVODES from printing to stderr.
  CVodeSetErrHandlerFn(s.mem, [](int, const char*, const char*, char*, void*) {}, nullptr);
}

CvodesIntegrator::~CvodesIntegrator() = default;

IntegrationResult CvodesIntegrator::integrate(ConstVectorRef x, ConstVectorRef u, double dt, VectorRef x_next) {
  Impl& s = *impl_;
  IntegrationResult result;
  if (!x.allFinite() || !u.allFinite()) {
    result.message = "non_finite_input";
    return result;
  }
  s.u = u;
  Eigen::Map<Vector>(N_VGetArrayPointer(s.y), s.nx) = x;
  CVodeReInit(s.mem, 0.0, s.y);
  CVodeSetStopTime(s.mem, dt);
  realtype t = 0.0;
  const int flag = CVode(s.mem, dt, s.y, &t, CV_NORMAL);
  x_next = Eigen::Map<const Vector>(N_VGetArrayPointer(s.y), s.nx);
  if (flag < 0) {
    char* name = CVodeGetReturnFlagName(flag);  // malloc'ed by CVODES
    result.message = name != nullptr ? name : "cvodes_failure";
    free(name);
    return result;
  }
  if (!x_next.allFinite()) {
    result.message = "non_finite_state";
    return result;
  }
  result.ok = true;
  return result;
}

}  // namespace nmpc
