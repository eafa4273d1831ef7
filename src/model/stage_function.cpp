#include "nmpc/model/stage_function.hpp"

namespace nmpc {

bool StageFunction::depends_on_input(int row) const {
  // dh_row/du at a few fixed, unremarkable points: a derivative that is zero at all of them is
  // taken as none. A point where h is not finite proves nothing, so the row is kept.
  const int n = nx(), m = nu();
  Vector x(n), u(m), y(ny());
  Matrix J(ny(), n + m);
  for (int point = 0; point < 4; ++point) {
    for (int i = 0; i < n; ++i) x[i] = 0.37 + 0.11 * point + 0.013 * i;
    for (int i = 0; i < m; ++i) u[i] = 0.29 + 0.17 * point + 0.019 * i;
    if (point == 3) {
      x = -x;
      u = -u;
    }
    if (!jacobian(x, u, y, J)) return true;
    if (J.row(row).tail(m).cwiseAbs().maxCoeff() > 0.0) return true;
  }
  return false;
}

}  // namespace nmpc
