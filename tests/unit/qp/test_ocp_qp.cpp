// OcpQp / OcpQpDims validation and the OcpQpNlp adapter (derivatives, patterns, mapping back).
#include "nmpc/qp/ocp_qp.hpp"
#include "nmpc/qp/ocp_qp_nlp.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <limits>
#include <string>

namespace nmpc {
namespace {

OcpQp small_qp() {
  std::mt19937 rng(5);
  test::RandomQpSpec sp;
  sp.N = 4;
  sp.nx_min = sp.nx_max = 3;
  sp.nu_min = sp.nu_max = 2;
  sp.ng_max = 2;
  sp.box_fraction = 1.0;
  return test::random_feasible_qp(rng, sp);
}

// The message must name the field and the stage.
void expect_setup_error(const OcpQp& qp, const std::string& needle) {
  try {
    qp.validate();
    ADD_FAILURE() << "no SetupError, expected one mentioning " << needle;
  } catch (const SetupError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(OcpQp, ValidDataPasses) { EXPECT_NO_THROW(small_qp().validate()); }

TEST(OcpQp, ValidateNamesFieldAndStage) {
  OcpQp qp = small_qp();
  qp.A[2] = Matrix::Zero(2, 3);
  expect_setup_error(qp, "A[2]");
  qp = small_qp();
  qp.S[1] = Matrix::Zero(3, 2);  // transposed
  expect_setup_error(qp, "S[1]");
  qp = small_qp();
  qp.q[3][0] = std::numeric_limits<double>::quiet_NaN();
  expect_setup_error(qp, "q[3]");
  qp = small_qp();
  qp.lbu[0][0] = qp.ubu[0][0] + 1.0;
  expect_setup_error(qp, "lbu[0]");
  qp = small_qp();
  qp.ug[2][0] = std::numeric_limits<double>::quiet_NaN();
  expect_setup_error(qp, "ug[2]");
  qp = small_qp();
  qp.idxbx[4][0] = 3;  // nx = 3
  expect_setup_error(qp, "idxbx[4]");
  qp = small_qp();
  qp.idxbx[1][1] = qp.idxbx[1][0];
  expect_setup_error(qp, "repeats");
  qp = small_qp();
  qp.Q[0](0, 1) += 1.0;
  expect_setup_error(qp, "Q[0]");
  qp = small_qp();
  qp.lbx[2][0] = kInf;
  expect_setup_error(qp, "lbx[2]");
  qp = small_qp();
  qp.x0 = Vector::Zero(2);
  expect_setup_error(qp, "x0");
}

TEST(OcpQpDims, ValidateRejectsInconsistentSizes) {
  OcpQpDims d = OcpQpDims::uniform(3, 2, 1);
  EXPECT_NO_THROW(d.validate());
  d.nbu[1] = 2;
  EXPECT_THROW(d.validate(), SetupError);
  d = OcpQpDims::uniform(3, 2, 1);
  d.ng.pop_back();
  EXPECT_THROW(d.validate(), SetupError);
  EXPECT_THROW(OcpQp{d}, SetupError);
}

TEST(OcpQpSolution, SizesFollowDims) {
  const OcpQp qp = small_qp();
  OcpQpSolution s(qp.dims);
  EXPECT_TRUE(s.matches(qp.dims));
  EXPECT_EQ(s.pi.size(), static_cast<std::size_t>(qp.dims.N));
  EXPECT_EQ(s.lam_lg[1].size(), qp.dims.ng[1]);
  OcpQpDims other = qp.dims;
  other.nx[2] = 5;
  EXPECT_FALSE(s.matches(other));
}

// The adapter's gradient and Jacobian against central differences, the Hessian against the data
// (the objective is quadratic: the Hessian is exact), for x0 fixed and free.
TEST(OcpQpNlp, DerivativesMatchFiniteDifferences) {
  for (bool fixed : {true, false}) {
    OcpQp qp = small_qp();
    qp.dims.x0_fixed = fixed;
    OcpQpNlp nlp(qp);
    const Index n = nlp.num_variables(), m = nlp.num_constraints();
    EXPECT_EQ(n, 4 * 3 + 4 * 2 + (fixed ? 0 : 3) + 3 - 3 + 0);
    std::mt19937 rng(9);
    const Vector w = test::random_vector(rng, n, 1.0);
    Vector grad(n), g(m), jac(nlp.jacobian_pattern().nnz());
    ASSERT_TRUE(nlp.eval_gradient(w, grad));
    ASSERT_TRUE(nlp.eval_jacobian(w, jac));
    Matrix J = Matrix::Zero(m, n);
    for (Index i = 0; i < jac.size(); ++i)
      J(nlp.jacobian_pattern().rows[i], nlp.jacobian_pattern().cols[i]) += jac[i];
    const double h = 1e-6;
    for (Index j = 0; j < n; ++j) {
      Vector wp = w, wm = w;
      wp[j] += h;
      wm[j] -= h;
      double fp = 0, fm = 0;
      Vector gp(m), gm(m);
      ASSERT_TRUE(nlp.eval_objective(wp, fp) && nlp.eval_objective(wm, fm));
      ASSERT_TRUE(nlp.eval_constraints(wp, gp) && nlp.eval_constraints(wm, gm));
      EXPECT_NEAR(grad[j], (fp - fm) / (2 * h), 1e-6);
      EXPECT_LE(((gp - gm) / (2 * h) - J.col(j)).lpNorm<Eigen::Infinity>(), 1e-7);
    }
    Vector hv(nlp.hessian_pattern().nnz());
    ASSERT_TRUE(nlp.eval_hessian(w, 2.0, Vector::Zero(m), hv));
    for (Index i = 0; i < hv.size(); ++i) {
      EXPECT_GE(nlp.hessian_pattern().rows[i], nlp.hessian_pattern().cols[i]);  // lower triangle
    }
    // H applied to a direction equals the gradient's change along it.
    const Vector dir = test::random_vector(rng, n, 1.0);
    Vector Hd = Vector::Zero(n);
    for (Index i = 0; i < hv.size(); ++i) {
      const int r = nlp.hessian_pattern().rows[i], c = nlp.hessian_pattern().cols[i];
      Hd[r] += 0.5 * hv[i] * dir[c];
      if (r != c) Hd[c] += 0.5 * hv[i] * dir[r];
    }
    Vector grad2(n);
    ASSERT_TRUE(nlp.eval_gradient(w + dir, grad2));
    EXPECT_LE((grad2 - grad - Hd).lpNorm<Eigen::Infinity>(), 1e-10);
  }
}

TEST(OcpQpNlp, PackAndMapBackRoundTrip) {
  const OcpQp qp = small_qp();
  OcpQpNlp nlp(qp);
  std::mt19937 rng(3);
  OcpQpSolution s(qp.dims);
  for (Index k = 0; k <= qp.dims.N; ++k) {
    s.x[k] = test::random_vector(rng, qp.dims.nx[k]);
    s.u[k] = test::random_vector(rng, qp.dims.nu[k]);
  }
  s.x[0] = qp.x0;
  const Vector w = nlp.pack(s);
  OcpQpSolution back;
  nlp.solution_from_nlp(w, Vector::Zero(nlp.num_constraints()), back);
  EXPECT_EQ(test::primal_difference(s, back), 0.0);
  // Bounds of the NLP: stage-1 input bounds sit at the u_1 entries.
  const Index ou1 = 2 + 3;  // [u_0 (2)] [x_1 (3)] [u_1 ...] with x0 fixed
  EXPECT_EQ(nlp.variable_lower()[ou1 + qp.idxbu[1][0]], qp.lbu[1][0]);
}

}  // namespace
}  // namespace nmpc
