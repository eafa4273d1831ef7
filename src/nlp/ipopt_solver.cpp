// The only file that includes IPOPT: a TNLP that forwards to an NlpProblem.
#include "nmpc/nlp/ipopt_solver.hpp"
#include "nmpc/nlp/ipopt_solver_detail.hpp"

#include <IpIpoptApplication.hpp>
#include <IpIpoptData.hpp>
#include <IpTNLP.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>

namespace nmpc {
namespace {

// IPOPT's convention: a bound of magnitude >= 1e19 is absent.
constexpr double kIpoptInfinity = 2e19;

double to_ipopt_bound(double b) { return std::clamp(b, -kIpoptInfinity, kIpoptInfinity); }

SolveStatus to_status(Ipopt::SolverReturn status) {
  switch (status) {
    case Ipopt::SUCCESS: return SolveStatus::Solved;
    case Ipopt::MAXITER_EXCEEDED: return SolveStatus::MaxIterations;
    case Ipopt::CPUTIME_EXCEEDED: return SolveStatus::TimeLimit;
    case Ipopt::LOCAL_INFEASIBILITY: return SolveStatus::Infeasible;
    case Ipopt::RESTORATION_FAILURE: return SolveStatus::Infeasible;
    case Ipopt::DIVERGING_ITERATES: return SolveStatus::Unbounded;
    case Ipopt::INVALID_NUMBER_DETECTED: return SolveStatus::EvaluationFailed;
    case Ipopt::STOP_AT_TINY_STEP:
    case Ipopt::ERROR_IN_STEP_COMPUTATION: return SolveStatus::NumericalFailure;
    case Ipopt::STOP_AT_ACCEPTABLE_POINT: return SolveStatus::Acceptable;
    default: return SolveStatus::Failed;
  }
}

const char* to_ipopt_word(Ipopt::SolverReturn status) {
  switch (status) {
    case Ipopt::SUCCESS: return "Solve_Succeeded";
    case Ipopt::MAXITER_EXCEEDED: return "Maximum_Iterations_Exceeded";
    case Ipopt::CPUTIME_EXCEEDED: return "Maximum_CpuTime_Exceeded";
    case Ipopt::STOP_AT_TINY_STEP: return "Search_Direction_Becomes_Too_Small";
    case Ipopt::STOP_AT_ACCEPTABLE_POINT: return "Solved_To_Acceptable_Level";
    case Ipopt::LOCAL_INFEASIBILITY: return "Infeasible_Problem_Detected";
    case Ipopt::DIVERGING_ITERATES: return "Diverging_Iterates";
    case Ipopt::RESTORATION_FAILURE: return "Restoration_Failed";
    case Ipopt::ERROR_IN_STEP_COMPUTATION: return "Error_In_Step_Computation";
    case Ipopt::INVALID_NUMBER_DETECTED: return "Invalid_Number_Detected";
    case Ipopt::TOO_FEW_DEGREES_OF_FREEDOM: return "Not_Enough_Degrees_Of_Freedom";
    default: return "Ipopt_Failure";
  }
}

// Forwards IPOPT's callbacks to an NlpProblem. Raw pointers from IPOPT are mapped, not copied.
class TnlpAdapter final : public Ipopt::TNLP {
 public:
  using Number = Ipopt::Number;
  using IIndex = Ipopt::Index;
  using CMap = Eigen::Map<const Vector>;
  using Map = Eigen::Map<Vector>;

  NlpProblem* problem = nullptr;
  const Vector* w0 = nullptr;
  NlpResult* result = nullptr;

  bool get_nlp_info(IIndex& n, IIndex& m, IIndex& nnz_jac, IIndex& nnz_hess,
                    IndexStyleEnum& style) override {
    n = static_cast<IIndex>(problem->num_variables());
    m = static_cast<IIndex>(problem->num_constraints());
    nnz_jac = static_cast<IIndex>(problem->jacobian_pattern().nnz());
    nnz_hess = static_cast<IIndex>(problem->hessian_pattern().nnz());
    style = C_STYLE;
    return true;
  }

  bool get_bounds_info(IIndex n, Number* x_l, Number* x_u, IIndex m, Number* g_l,
                       Number* g_u) override {
    const Vector& xl = problem->variable_lower();
    const Vector& xu = problem->variable_upper();
    const Vector& gl = problem->constraint_lower();
    const Vector& gu = problem->constraint_upper();
    for (IIndex i = 0; i < n; ++i) {
      x_l[i] = to_ipopt_bound(xl[i]);
      x_u[i] = to_ipopt_bound(xu[i]);
    }
    for (IIndex i = 0; i < m; ++i) {
      g_l[i] = to_ipopt_bound(gl[i]);
      g_u[i] = to_ipopt_bound(gu[i]);
    }
    return true;
  }

  bool get_starting_point(IIndex n, bool init_x, Number* x, bool, Number*, Number*, IIndex, bool,
                          Number*) override {
    if (init_x) Map(x, n) = *w0;
    return true;
  }

  bool eval_f(IIndex n, const Number* x, bool, Number& f) override {
    return problem->eval_objective(CMap(x, n), f) && std::isfinite(f);
  }
  bool eval_grad_f(IIndex n, const Number* x, bool, Number* grad) override {
    return problem->eval_gradient(CMap(x, n), Map(grad, n));
  }
  bool eval_g(IIndex n, const Number* x, bool, IIndex m, Number* g) override {
    return problem->eval_constraints(CMap(x, n), Map(g, m));
  }
  bool eval_jac_g(IIndex n, const Number* x, bool, IIndex, IIndex nele, IIndex* rows, IIndex* cols,
                  Number* values) override {
    if (values == nullptr) {
      const SparsityPattern& p = problem->jacobian_pattern();
      std::copy(p.rows.begin(), p.rows.end(), rows);
      std::copy(p.cols.begin(), p.cols.end(), cols);
      return true;
    }
    return problem->eval_jacobian(CMap(x, n), Map(values, nele));
  }
  bool eval_h(IIndex n, const Number* x, bool, Number obj_factor, IIndex m, const Number* lambda,
              bool, IIndex nele, IIndex* rows, IIndex* cols, Number* values) override {
    if (values == nullptr) {
      const SparsityPattern& p = problem->hessian_pattern();
      std::copy(p.rows.begin(), p.rows.end(), rows);
      std::copy(p.cols.begin(), p.cols.end(), cols);
      return true;
    }
    return problem->eval_hessian(CMap(x, n), obj_factor, CMap(lambda, m), Map(values, nele));
  }

  void finalize_solution(Ipopt::SolverReturn status, IIndex n, const Number* x, const Number*,
                         const Number*, IIndex m, const Number*, const Number* lambda,
                         Number obj_value, const Ipopt::IpoptData* ip_data,
                         Ipopt::IpoptCalculatedQuantities*) override {
    result->status = to_status(status);
    result->message = to_ipopt_word(status);
    result->local_infeasibility = status == Ipopt::LOCAL_INFEASIBILITY;
    result->w = CMap(x, n);
    result->lambda = CMap(lambda, m);
    result->objective = obj_value;
    result->iterations = ip_data != nullptr ? static_cast<int>(ip_data->iter_count()) : 0;
  }
};

}  // namespace

namespace detail {

IpoptSparsity ipopt_sparsity(NlpProblem& problem) {
  Ipopt::SmartPtr<TnlpAdapter> tnlp = new TnlpAdapter();
  tnlp->problem = &problem;
  IpoptSparsity out;
  Ipopt::Index n = 0, m = 0, nj = 0, nh = 0;
  Ipopt::TNLP::IndexStyleEnum style;
  tnlp->get_nlp_info(n, m, nj, nh, style);
  out.n = n;
  out.m = m;
  out.jacobian.rows.resize(nj);
  out.jacobian.cols.resize(nj);
  out.hessian.rows.resize(nh);
  out.hessian.cols.resize(nh);
  tnlp->eval_jac_g(n, nullptr, false, m, nj, out.jacobian.rows.data(), out.jacobian.cols.data(), nullptr);
  tnlp->eval_h(n, nullptr, false, 1.0, m, nullptr, false, nh, out.hessian.rows.data(), out.hessian.cols.data(),
               nullptr);
  return out;
}

}  // namespace detail

std::string IpoptOptions::validate() const {
  if (!(tolerance > 0.0) || !std::isfinite(tolerance)) return "tolerance must be a positive number";
  if (max_iterations < 0) return "max_iterations must be >= 0";
  if (print_level < 0 || print_level > 12) return "print_level must be in 0..12";
  if (!(max_cpu_time > 0.0)) return "max_cpu_time must be positive";
  if (linear_solver.empty()) return "linear_solver must not be empty";
  if (!(bound_relax_factor >= 0.0) || !std::isfinite(bound_relax_factor))
    return "bound_relax_factor must be a non-negative number";
  if (acceptable_iterations < 0) return "acceptable_iterations must be >= 0";
  return {};
}

struct IpoptSolver::Impl {
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app;
  Ipopt::SmartPtr<TnlpAdapter> tnlp;
};

IpoptSolver::IpoptSolver(const IpoptOptions& options) : options_(options), impl_(new Impl) {
  if (std::string err = options_.validate(); !err.empty()) throw SetupError("ipopt: " + err);
  impl_->app = IpoptApplicationFactory();
  Ipopt::OptionsList& o = *impl_->app->Options();
  o.SetNumericValue("tol", options_.tolerance);
  o.SetIntegerValue("max_iter", options_.max_iterations);
  o.SetIntegerValue("print_level", options_.print_level);
  o.SetNumericValue("max_cpu_time", options_.max_cpu_time);
  o.SetStringValue("linear_solver", options_.linear_solver);
  o.SetStringValue("hessian_approximation", "exact");
  o.SetNumericValue("bound_relax_factor", options_.bound_relax_factor);
  o.SetIntegerValue("acceptable_iter", options_.acceptable_iterations);
  o.SetStringValue("sb", "yes");  // no banner
  // An empty file name: read no ipopt.opt, whatever the working directory holds.
  if (impl_->app->Initialize(std::string()) != Ipopt::Solve_Succeeded)
    throw SetupError("ipopt: initialization failed");
  impl_->tnlp = new TnlpAdapter();
}

IpoptSolver::~IpoptSolver() = default;

NlpResult IpoptSolver::solve(NlpProblem& problem, const Vector& w0) {
  NlpResult result;
  solve(problem, w0, result);
  return result;
}

void IpoptSolver::solve(NlpProblem& problem, const Vector& w0, NlpResult& result) {
  if (w0.size() != problem.num_variables()) {
    throw SetupError("ipopt: initial point has " + std::to_string(w0.size()) + " entries, expected " +
                     std::to_string(problem.num_variables()));
  }
  result.status = SolveStatus::Failed;
  result.message = "not_run";
  result.iterations = 0;
  result.local_infeasibility = false;
  impl_->tnlp->problem = &problem;
  impl_->tnlp->w0 = &w0;
  impl_->tnlp->result = &result;
  Ipopt::ApplicationReturnStatus rc;
  try {
    rc = impl_->app->OptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(GetRawPtr(impl_->tnlp)));
  } catch (...) {
    rc = Ipopt::NonIpopt_Exception_Thrown;
  }
  // Failures before finalize_solution (invalid problem, exceptions) leave the status at Failed.
  if (rc == Ipopt::Invalid_Problem_Definition || rc == Ipopt::NonIpopt_Exception_Thrown ||
      rc == Ipopt::Unrecoverable_Exception || rc == Ipopt::Not_Enough_Degrees_Of_Freedom) {
    result.status = SolveStatus::Failed;
    std::ostringstream msg;
    msg << "ipopt_return_" << static_cast<int>(rc);
    result.message = msg.str();
    if (result.w.size() != w0.size()) result.w = w0;
  }
}

}  // namespace nmpc
