#include "nmpc/qp/qp_solver.hpp"

#include <algorithm>

namespace nmpc {

QpSolverKind parse_qp_solver(const std::string& word) {
  if (word == "riccati") return QpSolverKind::Riccati;
  if (word == "condensed") return QpSolverKind::Condensed;
  if (word == "auto") return QpSolverKind::Auto;
  throw SetupError("unknown QP solver \"" + word + "\" (riccati, condensed or auto)");
}

const char* to_string(QpSolverKind kind) {
  switch (kind) {
    case QpSolverKind::Riccati: return "riccati";
    case QpSolverKind::Condensed: return "condensed";
    case QpSolverKind::Auto: return "auto";
  }
  return "riccati";
}

QpWorkEstimate estimate_qp_work(const OcpQpDims& dims) {
  QpWorkEstimate w;
  double inputs_before = 0.0, dense_rows = 0.0;
  for (Index k = 0; k <= dims.N; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const double nx = static_cast<double>(dims.nx[ku]), nu = static_cast<double>(dims.nu[ku]);
    const double ng = static_cast<double>(dims.ng[ku]), nz = nx + nu;
    w.riccati += kAutoRiccatiIterations * (2.0 * nx * nx * nz + 2.0 * nx * nz * nz + nu * nu * nu / 3.0 + ng * nz * nz);
    w.condensed += 4.0 * nx * nx * nx + 4.0 * nx * nx * nu + 2.0 * (nx + nu + ng) * nx * inputs_before;
    dense_rows += ng + (k > 0 ? static_cast<double>(dims.nbx[ku]) : 0.0);
    inputs_before += nu;
  }
  const double n = inputs_before;
  w.condensed += kAutoCondensedFactors * (n * n * n / 3.0 + dense_rows * n * n);
  return w;
}

OcpQpSolver::OcpQpSolver(QpSolverKind kind, const RiccatiIpmOptions& options)
    : kind_(kind), riccati_(options), condensed_(options), stage_active_set_(options) {}

void OcpQpSolver::setup(const OcpQpDims& dims) {
  if (kind_ == QpSolverKind::Auto) {
    Index dense_variables = 0;
    for (Index nu : dims.nu) dense_variables += nu;
    // Above kAutoCondensedVariables only a QP whose rows are its input boxes: condensed, a state
    // bound or a general row is a dense row over the inputs before it (x_0's bounds, fixed, drop).
    bool input_boxes_only = true;
    for (Index k = 0; k <= dims.N; ++k) {
      const auto ku = static_cast<std::size_t>(k);
      if (dims.ng[ku] > 0 || (k > 0 && dims.nbx[ku] > 0)) input_boxes_only = false;
    }
    const Index bound = riccati_.options().condensed_active_set && input_boxes_only ? kAutoActiveSetVariables
                                                                                    : kAutoCondensedVariables;
    Index max_states = 0;
    for (Index nx : dims.nx) max_states = std::max(max_states, nx);
    // Past the small stages, also where condensing costs fewer operations (the chain of masses).
    const QpWorkEstimate work = estimate_qp_work(dims);
    const bool by_count = max_states > kAutoSmallStates && work.condensed < work.riccati;
    kind_ = dims.x0_fixed && (dense_variables <= bound || by_count) ? QpSolverKind::Condensed : QpSolverKind::Riccati;
    fallback_ = kind_ == QpSolverKind::Condensed;
    // While the active set rests the dense interior point takes over; at small stages above 30
    // variables it is slower than the Riccati recursion, which takes those solves instead. Where
    // the count chose condensing it is the faster one (the chain of masses' real-time iteration:
    // 377 M instructions with the rests on Riccati, 248 M without).
    resting_to_riccati_ = fallback_ && dense_variables > kAutoCondensedVariables && !by_count;
  }
  if (kind_ == QpSolverKind::Riccati || fallback_) riccati_.setup(dims);
  if (kind_ == QpSolverKind::Condensed) condensed_.setup(dims);
  if (riccati_.options().stage_active_set) stage_active_set_.setup(dims);
}

}  // namespace nmpc
