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
    kind_ = dims.x0_fixed && dense_variables <= kAutoCondensedVariables ? QpSolverKind::Condensed : QpSolverKind::Riccati;
    fallback_ = kind_ == QpSolverKind::Condensed;
  }
  if (kind_ == QpSolverKind::Riccati || fallback_) riccati_.setup(dims);
  if (kind_ == QpSolverKind::Condensed) condensed_.setup(dims);
}

}  // namespace nmpc
