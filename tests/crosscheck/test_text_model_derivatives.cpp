// Text models compiled by the jit: values, first and second derivatives of f and of the RK4 map
// against the built-in functors on the same points (the twins in examples/), against the graph's
// interpreter, and against central finite differences for a model using every function.
#include "nmpc/model/model_jit.hpp"
#include "nmpc/model/text_model.hpp"
#include "nmpc/scenario/scenario.hpp"

#include <gtest/gtest.h>

#include <random>

namespace nmpc {
namespace {

Vector random_point(std::mt19937& rng, const Vector& c, const Vector& s) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Vector v(c.size());
  for (Index i = 0; i < c.size(); ++i) v[i] = c[i] + s[i] * U(rng);
  return v;
}

double relative_error(const Matrix& a, const Matrix& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff());
}

struct Twin {
  std::string builtin, text_file;
  Vector x_center, x_spread, u_center, u_spread;
};

class TextTwin : public ::testing::TestWithParam<Twin> {};

// The text twin computes what the built-in computes, operation for operation: equal to the last bit.
TEST_P(TextTwin, EqualsTheBuiltInModelInValuesAndEveryDerivative) {
  const Twin& t = GetParam();
  const Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/" + t.text_file);
  const Model& text = *s.problem.model;
  const auto builtin = make_builtin_model(t.builtin);
  ASSERT_EQ(text.nx(), builtin->nx());
  ASSERT_EQ(text.nu(), builtin->nu());
  EXPECT_EQ(text.info().state_names, builtin->info().state_names);
  EXPECT_EQ(text.info().control_names, builtin->info().control_names);
  EXPECT_EQ(text.info().state_units, builtin->info().state_units);
  EXPECT_EQ(text.info().parameter_names, builtin->info().parameter_names);
  EXPECT_EQ(text.info().parameter_values, builtin->info().parameter_values);
  const int nx = text.nx(), nz = nx + text.nu();
  std::mt19937 rng(11);
  for (int trial = 0; trial < 25; ++trial) {
    const Vector x = random_point(rng, t.x_center, t.x_spread);
    const Vector u = random_point(rng, t.u_center, t.u_spread);
    const Vector lambda = random_point(rng, Vector::Zero(nx), Vector::Ones(nx));
    Vector f1(nx), f2(nx);
    Matrix J1(nx, nz), J2(nx, nz), H1(nz, nz), H2(nz, nz);
    ASSERT_TRUE(text.eval(x, u, f1));
    ASSERT_TRUE(builtin->eval(x, u, f2));
    EXPECT_EQ(f1, f2);
    ASSERT_TRUE(text.jacobian(x, u, f1, J1));
    ASSERT_TRUE(builtin->jacobian(x, u, f2, J2));
    EXPECT_EQ(J1, J2);
    ASSERT_TRUE(text.hessian(x, u, lambda, H1));
    ASSERT_TRUE(builtin->hessian(x, u, lambda, H2));
    EXPECT_EQ(H1, H2);
    for (int M : {1, 3}) {
      ASSERT_TRUE(text.rk4(x, u, 0.25, M, f1));
      ASSERT_TRUE(builtin->rk4(x, u, 0.25, M, f2));
      EXPECT_EQ(f1, f2);
      ASSERT_TRUE(text.rk4_jacobian(x, u, 0.25, M, f1, J1));
      ASSERT_TRUE(builtin->rk4_jacobian(x, u, 0.25, M, f2, J2));
      EXPECT_EQ(J1, J2);
      ASSERT_TRUE(text.rk4_hessian(x, u, 0.25, M, lambda, H1));
      ASSERT_TRUE(builtin->rk4_hessian(x, u, 0.25, M, lambda, H2));
      EXPECT_EQ(H1, H2);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    Examples, TextTwin,
    ::testing::Values(Twin{"van-der-pol", "vdp_text.toml", Vector::Zero(2), Vector::Constant(2, 2.0),
                           Vector::Zero(1), Vector::Constant(1, 1.0)},
                      Twin{"cstr", "cstr_text.toml", (Vector(3) << 0.5, 320.0, 0.5).finished(),
                           (Vector(3) << 0.4, 30.0, 0.2).finished(), (Vector(2) << 300.0, 0.1).finished(),
                           (Vector(2) << 15.0, 0.015).finished()}),
    [](const auto& param_info) { return param_info.param.builtin == "cstr" ? std::string("cstr") : std::string("vdp"); });

// Every function and operator of the language in one model, at points inside every domain.
TextModelSpec every_function_model() {
  TextModelSpec spec;
  spec.name = "every-function";
  spec.states = {"a", "b", "c"};
  spec.controls = {"v", "w"};
  spec.parameters = {{"k", 0.7}, {"m", 1.3}};
  spec.definitions = {{"s", "sin(a)*cos(b) + tan(0.3*c)"},
                      {"r", "asin(0.4*v) - acos(0.3*w) + atan(b - a)"},
                      {"h", "sinh(0.5*a) * cosh(0.2*b) + tanh(c*v)"}};
  spec.ode = {{"a", "s*r - h/m + exp(-a^2) + log(c) - log10(c + 1)"},
              {"b", "sqrt(c + a^2) * abs(w - 2) + atan2(b, c) - pow(c, a) + k^3 * b^-2"},
              {"c", "min(a*v, b) + max(c, w*b) + pow(2, v*c) + c^2.5 - -a*b^4/(1 + w^2)"}};
  return spec;
}

TEST(TextModelDerivatives, EveryFunctionMatchesTheInterpreterAndFiniteDifferences) {
  const TextModelGraph graph = build_text_model_graph(every_function_model());
  JitLoad load;
  const auto model = compile_text_model(graph, JitOptions::from_environment(), &load);
  const int nx = 3, nu = 2, nz = nx + nu;
  std::mt19937 rng(5);
  const Vector xc = (Vector(3) << 0.3, 1.2, 1.5).finished(), xs = (Vector(3) << 0.25, 0.3, 0.4).finished();
  const Vector uc = (Vector(2) << 0.5, 0.8).finished(), us = Vector::Constant(2, 0.3);
  const double* p = model->info().parameter_values.data();
  for (int trial = 0; trial < 30; ++trial) {
    const Vector x = random_point(rng, xc, xs), u = random_point(rng, uc, us);
    const Vector lambda = random_point(rng, Vector::Zero(nx), Vector::Ones(nx));
    Vector f(nx), interpreted(nx);
    ASSERT_TRUE(model->eval(x, u, f));
    evaluate_text_model(graph, x.data(), u.data(), p, interpreted.data());
    EXPECT_EQ(f, interpreted);  // the same operations: the same bits

    Matrix J(nx, nz), H(nz, nz);
    ASSERT_TRUE(model->jacobian(x, u, f, J));
    ASSERT_TRUE(model->hessian(x, u, lambda, H));
    // Central differences of f (for J) and of J' lambda (for H), steps of 1e-6.
    Vector z(nz);
    z << x, u;
    const auto f_at = [&](const Vector& zz) {
      Vector out(nx);
      evaluate_text_model(graph, zz.data(), zz.data() + nx, p, out.data());
      return out;
    };
    const auto grad_at = [&](const Vector& zz) {
      Vector fx(nx);
      Matrix Jz(nx, nz);
      EXPECT_TRUE(model->jacobian(zz.head(nx), zz.tail(nu), fx, Jz));
      return Vector(Jz.transpose() * lambda);
    };
    Matrix Jfd(nx, nz), Hfd(nz, nz);
    for (int c = 0; c < nz; ++c) {
      const double step = 1e-6;
      Vector zp = z, zm = z;
      zp[c] += step;
      zm[c] -= step;
      Jfd.col(c) = (f_at(zp) - f_at(zm)) / (2 * step);
      Hfd.col(c) = (grad_at(zp) - grad_at(zm)) / (2 * step);
    }
    EXPECT_LT(relative_error(J, Jfd), 1e-7) << "trial " << trial << "\n" << J << "\n\n" << Jfd;
    EXPECT_LT(relative_error(H, Hfd), 1e-6) << "trial " << trial << "\n" << H << "\n\n" << Hfd;
    EXPECT_LT((H - H.transpose()).cwiseAbs().maxCoeff(), 1e-12);

    // RK4: its Jacobian against differences of the RK4 map, its Hessian against differences of
    // the RK4 Jacobian.
    Matrix Jr(nx, nz), Hr(nz, nz), Jrfd(nx, nz), Hrfd(nz, nz);
    Vector xn(nx);
    ASSERT_TRUE(model->rk4_jacobian(x, u, 0.1, 2, xn, Jr));
    ASSERT_TRUE(model->rk4_hessian(x, u, 0.1, 2, lambda, Hr));
    for (int c = 0; c < nz; ++c) {
      const double step = 1e-6;
      Vector zp = z, zm = z;
      zp[c] += step;
      zm[c] -= step;
      Vector xp(nx), xm(nx);
      Matrix Jp(nx, nz), Jm(nx, nz);
      ASSERT_TRUE(model->rk4(zp.head(nx), zp.tail(nu), 0.1, 2, xp));
      ASSERT_TRUE(model->rk4(zm.head(nx), zm.tail(nu), 0.1, 2, xm));
      Jrfd.col(c) = (xp - xm) / (2 * step);
      ASSERT_TRUE(model->rk4_jacobian(zp.head(nx), zp.tail(nu), 0.1, 2, xp, Jp));
      ASSERT_TRUE(model->rk4_jacobian(zm.head(nx), zm.tail(nu), 0.1, 2, xm, Jm));
      Hrfd.col(c) = (Jp.transpose() * lambda - Jm.transpose() * lambda) / (2 * step);
    }
    EXPECT_LT(relative_error(Jr, Jrfd), 1e-7) << "trial " << trial;
    EXPECT_LT(relative_error(Hr, Hrfd), 1e-6) << "trial " << trial;
  }
}

// x^2 is a product: exact first and second derivatives at x = 0 (exp(2 log x) would give NaN).
TEST(TextModelDerivatives, WholeNumberPowersAreExactAtZero) {
  TextModelSpec spec;
  spec.states = {"x"};
  spec.controls = {"u"};
  spec.ode = {{"x", "x^2 + u^3 + pow(u, 2)"}};
  const auto model = compile_text_model(build_text_model_graph(spec));
  Vector x = Vector::Zero(1), u = Vector::Zero(1), f(1), lambda = Vector::Ones(1);
  Matrix J(1, 2), H(2, 2);
  ASSERT_TRUE(model->jacobian(x, u, f, J));
  ASSERT_TRUE(model->hessian(x, u, lambda, H));
  EXPECT_EQ(J(0, 0), 0.0);
  EXPECT_EQ(J(0, 1), 0.0);
  EXPECT_EQ(H(0, 0), 2.0);
  EXPECT_EQ(H(1, 1), 2.0);  // from pow(u, 2); u^3 contributes 6u = 0
  EXPECT_EQ(H(0, 1), 0.0);
}

// Names that are C++ keywords or that the generated code's own identifiers would clash with are
// ordinary names: the same model under them gives the same numbers.
TEST(TextModelDerivatives, NamesThatAreKeywordsOrGeneratedIdentifiersWork) {
  TextModelSpec plain, hostile;
  plain.states = {"x1", "x2", "x3"};
  plain.controls = {"u1", "u2"};
  plain.parameters = {{"k", 2.0}};
  plain.definitions = {{"d", "k*x1*x2"}};
  plain.ode = {{"x1", "x2 - d + u1"}, {"x2", "sin(x3)*u2"}, {"x3", "d^2 - x1"}};
  hostile.states = {"T", "x", "xdot"};
  hostile.controls = {"double", "return"};
  hostile.parameters = {{"p", 2.0}};
  hostile.definitions = {{"v0", "p*T*x"}};
  hostile.ode = {{"T", "x - v0 + double"}, {"x", "sin(xdot)*return"}, {"xdot", "v0^2 - T"}};
  const auto a = compile_text_model(build_text_model_graph(plain));
  const auto b = compile_text_model(build_text_model_graph(hostile));
  EXPECT_EQ(b->info().state_names, hostile.states);
  EXPECT_EQ(b->info().control_names, hostile.controls);
  std::mt19937 rng(3);
  for (int trial = 0; trial < 10; ++trial) {
    const Vector x = random_point(rng, Vector::Zero(3), Vector::Ones(3));
    const Vector u = random_point(rng, Vector::Zero(2), Vector::Ones(2));
    Vector fa(3), fb(3);
    Matrix Ja(3, 5), Jb(3, 5), Ha(5, 5), Hb(5, 5);
    ASSERT_TRUE(a->jacobian(x, u, fa, Ja));
    ASSERT_TRUE(b->jacobian(x, u, fb, Jb));
    ASSERT_TRUE(a->rk4_hessian(x, u, 0.1, 1, Vector::Ones(3), Ha));
    ASSERT_TRUE(b->rk4_hessian(x, u, 0.1, 1, Vector::Ones(3), Hb));
    EXPECT_EQ(fa, fb);
    EXPECT_EQ(Ja, Jb);
    EXPECT_EQ(Ha, Hb);
  }
}

TEST(TextModelDerivatives, ParametersAreSetByNameAfterCompilation) {
  TextModelSpec spec;
  spec.states = {"x"};
  spec.controls = {"u"};
  spec.parameters = {{"a", 2.0}, {"b", 3.0}};
  spec.ode = {{"x", "a*x + b*u"}};
  auto model = compile_text_model(build_text_model_graph(spec));
  Vector x = Vector::Ones(1), u = Vector::Ones(1), f(1);
  ASSERT_TRUE(model->eval(x, u, f));
  EXPECT_EQ(f[0], 5.0);
  model->set_parameter("b", -1.0);
  ASSERT_TRUE(model->eval(x, u, f));
  EXPECT_EQ(f[0], 1.0);
  auto copy = model->clone();
  ASSERT_TRUE(copy->eval(x, u, f));
  EXPECT_EQ(f[0], 1.0);
  EXPECT_THROW(model->set_parameter("c", 1.0), SetupError);
}

TEST(TextModelDerivatives, NonFiniteValuesAreReportedNotThrown) {
  TextModelSpec spec;
  spec.states = {"h"};
  spec.controls = {"u"};
  spec.ode = {{"h", "u - sqrt(h)"}};
  const auto model = compile_text_model(build_text_model_graph(spec));
  Vector x = Vector::Constant(1, -1.0), u = Vector::Zero(1), f(1);
  EXPECT_FALSE(model->eval(x, u, f));
  Matrix J(1, 2);
  EXPECT_FALSE(model->jacobian(x, u, f, J));
}

}  // namespace
}  // namespace nmpc
