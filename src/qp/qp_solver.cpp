#include "nmpc/qp/qp_solver.hpp"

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

OcpQpSolver::OcpQpSolver(QpSolverKind kind, const RiccatiIpmOptions& options)
    : kind_(kind), riccati_(options), condensed_(options) {}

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
    kind_ = dims.x0_fixed && dense_variables <= bound ? QpSolverKind::Condensed : QpSolverKind::Riccati;
    fallback_ = kind_ == QpSolverKind::Condensed;
    resting_to_riccati_ = fallback_ && dense_variables > kAutoCondensedVariables;
  }
  if (kind_ == QpSolverKind::Riccati || fallback_) riccati_.setup(dims);
  if (kind_ == QpSolverKind::Condensed) condensed_.setup(dims);
}

}  // namespace nmpc
