#include "nmpc/qp/qp_solver.hpp"

namespace nmpc {

QpSolverKind parse_qp_solver(const std::string& word) {
  if (word == "riccati") return QpSolverKind::Riccati;
  if (word == "condensed") return QpSolverKind::Condensed;
  throw SetupError("unknown QP solver \"" + word + "\" (riccati or condensed)");
}

const char* to_string(QpSolverKind kind) { return kind == QpSolverKind::Condensed ? "condensed" : "riccati"; }

OcpQpSolver::OcpQpSolver(QpSolverKind kind, const RiccatiIpmOptions& options)
    : kind_(kind), riccati_(options), condensed_(options) {}

void OcpQpSolver::setup(const OcpQpDims& dims) {
  if (kind_ == QpSolverKind::Riccati) {
    riccati_.setup(dims);
  } else {
    condensed_.setup(dims);
  }
}

}  // namespace nmpc
