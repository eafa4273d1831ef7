// The Van der Pol OCP the transcription tests share, built in code (no scenario file).
#pragma once

#include "nmpc/ocp/ocp_problem.hpp"

namespace nmpc::test {

/// N intervals of Ts = 0.25, Q = R = I (QN = Q), -0.75 <= u <= 1, the reference at the origin;
/// fill_defaults() has run, so a test may change any field after.
inline OcpProblem vdp_problem(int N) {
  OcpProblem p;
  p.model = make_builtin_model("van-der-pol");
  p.N = N;
  p.Ts = 0.25;
  p.Q = Matrix::Identity(2, 2);
  p.R = Matrix::Identity(1, 1);
  p.u_min = Vector::Constant(1, -0.75);
  p.u_max = Vector::Constant(1, 1.0);
  p.fill_defaults();
  return p;
}

}  // namespace nmpc::test
