// Every transcription: the NLP's gradient, sparse Jacobian and sparse Hessian of the Lagrangian
// against finite differences of its own function values (so a missing pattern entry shows as a
// mismatch), the dense stage blocks (nlp/stage_problem.hpp) against finite differences on their
// own, and the sparsity IPOPT receives equal to the transcription's, without dense blocks.
#include "nmpc/nlp/ipopt_solver_detail.hpp"
#include "nmpc/transcribe/direct_collocation.hpp"
#include "nmpc/model/stage_function.hpp"
#include "nmpc/transcribe/multiple_shooting.hpp"
#include "support/tolerances.hpp"
#include "support/vdp_problem.hpp"

#include <gtest/gtest.h>

#include <functional>
#include <memory>
#include <random>
#include <set>

namespace nmpc {
namespace {

OcpProblem vdp_ocp(int N) {
  OcpProblem p = test::vdp_problem(N);
  p.QN = 3.0 * Matrix::Identity(2, 2);
  return p;
}

OcpProblem cstr_problem(int N) {
  OcpProblem p;
  p.model = make_builtin_model("cstr");
  p.N = N;
  p.Ts = 0.25;
  p.xs = (Vector(3) << 0.8778, 324.5, 0.659).finished();
  p.us = (Vector(2) << 300.0, 0.1).finished();
  p.Q = (Vector(3) << 6.48869e-1, 4.74840e-6, 1.15132).finished().asDiagonal();
  p.R = (Vector(2) << 2.22222e-5, 200.0).finished().asDiagonal();
  p.Q(0, 2) = p.Q(2, 0) = 0.1;  // a full (non-diagonal) weight exercises the cross terms
  p.QN = 10.0 * p.Q;
  p.u_min = (Vector(2) << 285.0, 0.085).finished();
  p.u_max = (Vector(2) << 315.0, 0.115).finished();
  p.du_min = (Vector(2) << -3.0, -0.03).finished();
  p.du_max = (Vector(2) << 3.0, 0.03).finished();
  p.fill_defaults();
  return p;
}

// Soft state bounds on both problems: one-sided and two-sided bounds, so that soft rows of both
// signs exist, with a quadratic penalty so that the slack Hessian is not zero.
OcpProblem soft(OcpProblem p) {
  p.x_min = p.xs - Vector::Constant(p.nx(), 0.5);
  p.x_max = Vector::Constant(p.nx(), kInf);
  p.x_max[0] = p.xs[0] + 0.5;
  p.soft_state_bounds = true;
  p.soft_l1 = 10.0;
  p.soft_l2 = 3.0;
  return p;
}

// Nonlinear path rows in x and u (one soft and two-sided, one hard and one-sided) and a terminal
// row, on any model size: every kind of nonlinear row's derivatives and sparsity.
template <int NX, int NU>
struct TestPath {
  static constexpr int nx = NX, nu = NU, ny = 2;
  template <class T>
  void operator()(const T* x, const T* u, const double* p, T* y) const {
    y[0] = x[0] * x[NX - 1] + sin(u[0]) * p[0];
    y[1] = x[0] * x[0] + u[NU - 1] * u[NU - 1] * x[1];
  }
};
template <int NX, int NU>
struct TestTerminal {
  static constexpr int nx = NX, nu = NU, ny = 1;
  template <class T>
  void operator()(const T* x, const T*, const double*, T* y) const {
    y[0] = x[0] * x[0] + 1e-3 * x[1] * x[1] * x[1];
  }
};

template <int NX, int NU>
OcpProblem constrained(OcpProblem p, bool soft_terminal) {
  p.path.function = std::make_shared<AdStageFunction<TestPath<NX, NU>>>(TestPath<NX, NU>{}, std::vector<double>{1.5});
  p.path.lower = (Vector(2) << -1.0, -kInf).finished();
  p.path.upper = (Vector(2) << 1.0, 4.0).finished();
  p.path.soft = {true, false};
  p.terminal.function = std::make_shared<AdStageFunction<TestTerminal<NX, NU>>>();
  p.terminal.lower = Vector::Constant(1, 0.1);
  p.terminal.upper = Vector::Constant(1, kInf);
  p.terminal.soft = {soft_terminal};
  return p;
}

struct Case {
  std::string name;
  std::function<std::unique_ptr<Transcription>(int N)> make;
};

std::vector<Case> cases() {
  return {
      {"ms_vdp", [](int N) { return std::make_unique<MultipleShooting>(vdp_ocp(N), MultipleShootingOptions{}); }},
      {"ms_vdp_m3", [](int N) { return std::make_unique<MultipleShooting>(vdp_ocp(N), MultipleShootingOptions{3}); }},
      {"ms_cstr", [](int N) { return std::make_unique<MultipleShooting>(cstr_problem(N), MultipleShootingOptions{}); }},
      {"dc_vdp_legendre", [](int N) {
         return std::make_unique<DirectCollocation>(vdp_ocp(N), DirectCollocationOptions{});
       }},
      {"dc_vdp_radau_quadrature", [](int N) {
         return std::make_unique<DirectCollocation>(
             vdp_ocp(N), DirectCollocationOptions{2, CollocationPoints::Radau, CollocationCost::Quadrature});
       }},
      {"dc_cstr_legendre_quadrature", [](int N) {
         return std::make_unique<DirectCollocation>(
             cstr_problem(N), DirectCollocationOptions{3, CollocationPoints::Legendre, CollocationCost::Quadrature});
       }},
      {"dc_cstr_radau", [](int N) {
         return std::make_unique<DirectCollocation>(cstr_problem(N),
                                                    DirectCollocationOptions{4, CollocationPoints::Radau});
       }},
      {"ms_vdp_soft", [](int N) { return std::make_unique<MultipleShooting>(soft(vdp_ocp(N)), MultipleShootingOptions{}); }},
      {"ms_cstr_soft", [](int N) { return std::make_unique<MultipleShooting>(soft(cstr_problem(N)), MultipleShootingOptions{}); }},
      {"dc_vdp_radau_soft", [](int N) {
         return std::make_unique<DirectCollocation>(soft(vdp_ocp(N)),
                                                    DirectCollocationOptions{3, CollocationPoints::Radau});
       }},
      {"dc_cstr_legendre_quadrature_soft", [](int N) {
         return std::make_unique<DirectCollocation>(
             soft(cstr_problem(N)), DirectCollocationOptions{2, CollocationPoints::Legendre, CollocationCost::Quadrature});
       }},
      {"ms_vdp_path_terminal", [](int N) {
         return std::make_unique<MultipleShooting>(constrained<2, 1>(vdp_ocp(N), false), MultipleShootingOptions{});
       }},
      {"ms_cstr_soft_path_soft_terminal", [](int N) {
         return std::make_unique<MultipleShooting>(constrained<3, 2>(soft(cstr_problem(N)), true),
                                                   MultipleShootingOptions{});
       }},
      {"dc_vdp_radau_path_soft_terminal", [](int N) {
         return std::make_unique<DirectCollocation>(constrained<2, 1>(vdp_ocp(N), true),
                                                    DirectCollocationOptions{3, CollocationPoints::Radau});
       }},
      {"dc_cstr_legendre_quadrature_path", [](int N) {
         return std::make_unique<DirectCollocation>(
             constrained<3, 2>(cstr_problem(N), false),
             DirectCollocationOptions{2, CollocationPoints::Legendre, CollocationCost::Quadrature});
       }},
  };
}

Matrix dense(const SparsityPattern& p, const Vector& values, Index rows, Index cols, bool symmetric) {
  Matrix M = Matrix::Zero(rows, cols);
  for (Index i = 0; i < p.nnz(); ++i) {
    M(p.rows[i], p.cols[i]) += values[i];
    if (symmetric && p.rows[i] != p.cols[i]) M(p.cols[i], p.rows[i]) += values[i];
  }
  return M;
}

// A random point near the reference, with each variable's own scale for the differences.
void random_point(const Transcription& t, std::mt19937& rng, Vector& w, Vector& scale) {
  const OcpProblem& p = t.problem();
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  t.initial_guess(InitialGuess::Reference, nullptr, w);
  scale.resize(w.size());
  const Index stage = t.stage_size();
  for (Index i = 0; i < w.size(); ++i) {
    const Index in_stage = i % stage;
    const bool in_interval = i < t.num_variables() - t.nx();
    const bool is_control = in_interval && in_stage >= t.control_offset(0) && in_stage < t.slack_offset(0);
    const bool is_slack = in_interval && in_stage >= t.slack_offset(0);
    const double ref = is_slack ? 0.5 : is_control ? p.us[in_stage - t.control_offset(0)] : p.xs[in_stage % t.nx()];
    scale[i] = std::max(0.1, 0.05 * std::abs(ref));
    w[i] = ref + scale[i] * U(rng);
  }
}

// Constraint multipliers uniform in [-1, 1].
void random_multipliers(Index m, std::mt19937& rng, Vector& lambda) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  lambda.resize(m);
  for (Index i = 0; i < m; ++i) lambda[i] = U(rng);
}

class TranscriptionDerivatives : public ::testing::TestWithParam<Case> {};

TEST_P(TranscriptionDerivatives, GradientJacobianAndHessianMatchFiniteDifferences) {
  auto t = GetParam().make(4);
  std::mt19937 rng(3);
  const Index n = t->num_variables(), m = t->num_constraints();
  for (int trial = 0; trial < 3; ++trial) {
    Vector w, scale, lambda;
    random_point(*t, rng, w, scale);
    random_multipliers(m, rng, lambda);
    const double sigma = 0.7;

    Vector grad(n), g(m), jac(t->jacobian_pattern().nnz()), hess(t->hessian_pattern().nnz());
    ASSERT_TRUE(t->eval_gradient(w, grad));
    ASSERT_TRUE(t->eval_jacobian(w, jac));
    ASSERT_TRUE(t->eval_hessian(w, sigma, lambda, hess));
    const Matrix J = dense(t->jacobian_pattern(), jac, m, n, false);
    const Matrix H = dense(t->hessian_pattern(), hess, n, n, true);

    Vector fd_grad(n);
    Matrix fd_J(m, n), fd_H(n, n);
    // Gradient of the Lagrangian, from the AD gradient and Jacobian: differences give the Hessian.
    auto lagrangian_gradient = [&](const Vector& ww) {
      Vector gr(n), jv(t->jacobian_pattern().nnz());
      EXPECT_TRUE(t->eval_gradient(ww, gr));
      EXPECT_TRUE(t->eval_jacobian(ww, jv));
      return Vector(sigma * gr + dense(t->jacobian_pattern(), jv, m, n, false).transpose() * lambda);
    };
    for (Index c = 0; c < n; ++c) {
      const double h = 1e-6 * scale[c];
      Vector wp = w, wm = w;
      wp[c] += h;
      wm[c] -= h;
      double fp, fm;
      Vector gp(m), gm(m);
      ASSERT_TRUE(t->eval_objective(wp, fp) && t->eval_objective(wm, fm));
      ASSERT_TRUE(t->eval_constraints(wp, gp) && t->eval_constraints(wm, gm));
      fd_grad[c] = (fp - fm) / (2 * h);
      fd_J.col(c) = (gp - gm) / (2 * h);
      fd_H.col(c) = (lagrangian_gradient(wp) - lagrangian_gradient(wm)) / (2 * h);
    }
    auto rel = [](const auto& a, const auto& b) {
      return (a - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff());
    };
    EXPECT_LT(rel(grad, fd_grad), 1e-6);
    EXPECT_LT(rel(J, fd_J), 1e-6);
    EXPECT_LT(rel(H, fd_H), 1e-6);
  }
}

// The whole constraint Jacobian as the stage blocks state it: interval k's dynamics and other rows
// over (y_k, x_{k+1}), a rate row's implied -1 on u_{k-1}, the terminal rows over (y_{N-1}, x_N).
Matrix jacobian_from_blocks(const StageStructuredNlp& t) {
  Matrix J = Matrix::Zero(t.num_constraints(), t.num_variables());
  const Index cols = t.stage_size() + t.nx();
  for (int k = 0; k < t.horizon(); ++k) {
    const Index row0 = t.constraint_offset(k), col0 = t.state_offset(k);
    J.block(row0, col0, t.dynamics_rows(), cols) = t.dynamics_jacobian(k);
    const Index other = t.block_rows() - t.dynamics_rows();
    J.block(row0 + t.dynamics_rows(), col0, other, cols) = t.row_jacobian(k);
    for (Index r = 0; r < other; ++r) {
      const StageRow& row = t.stage_rows()[static_cast<std::size_t>(r)];
      if (row.kind == RowKind::Rate && k > 0) J(row0 + t.dynamics_rows() + r, t.control_offset(k - 1) + row.input) = -1.0;
    }
  }
  J.block(t.terminal_row_offset(), t.state_offset(t.horizon() - 1), t.terminal_row_count(), cols) = t.terminal_jacobian();
  return J;
}

// The Lagrangian Hessian as the stage blocks state it (block diagonal: y_0, ..., y_{N-1}, x_N).
Matrix hessian_from_blocks(const StageStructuredNlp& t) {
  Matrix H = Matrix::Zero(t.num_variables(), t.num_variables());
  for (int k = 0; k <= t.horizon(); ++k) {
    const auto B = t.hessian_block(k);
    H.block(t.state_offset(k), t.state_offset(k), B.rows(), B.cols()) = B;
  }
  return H;
}

// The dense stage blocks themselves (not the sparse gathers) against central differences of the
// constraints and of the Lagrangian's gradient (itself from the blocks), with every row's kind.
TEST_P(TranscriptionDerivatives, StageBlocksMatchFiniteDifferences) {
  auto t = GetParam().make(4);
  std::mt19937 rng(11);
  const Index n = t->num_variables(), m = t->num_constraints();
  // The kinds: rate rows first (one per input, with rate bounds), then soft-bound, then path.
  const auto& rows = t->stage_rows();
  ASSERT_EQ(static_cast<Index>(rows.size()), t->block_rows() - t->dynamics_rows());
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const Index soft0 = t->rate_rows(), path0 = soft0 + static_cast<Index>(t->soft_rows().size());
    const Index i = static_cast<Index>(r);
    EXPECT_EQ(rows[r].kind, i < soft0 ? RowKind::Rate : i < path0 ? RowKind::SoftBound : RowKind::Path) << r;
  }
  EXPECT_EQ(t->terminal_row_count(), static_cast<int>(t->terminal_rows().size()));
  for (int trial = 0; trial < 2; ++trial) {
    Vector w, scale, lambda;
    random_point(*t, rng, w, scale);
    random_multipliers(m, rng, lambda);
    const double sigma = 0.7;
    ASSERT_TRUE(t->eval_blocks(w, {.jacobian = true, .hessian = true, .obj_factor = sigma, .lambda = lambda.data()}));
    const Matrix J = jacobian_from_blocks(*t), H = hessian_from_blocks(*t);
    EXPECT_EQ(H, H.transpose()) << "a Hessian block is not symmetric";

    auto lagrangian_gradient = [&](const Vector& ww) {
      Vector gr(n);
      EXPECT_TRUE(t->eval_gradient(ww, gr));
      EXPECT_TRUE(t->eval_blocks(ww, {.jacobian = true}));
      return Vector(sigma * gr + jacobian_from_blocks(*t).transpose() * lambda);
    };
    Matrix fd_J(m, n), fd_H(n, n);
    for (Index c = 0; c < n; ++c) {
      const double h = 1e-6 * scale[c];
      Vector wp = w, wm = w, gp(m), gm(m);
      wp[c] += h;
      wm[c] -= h;
      ASSERT_TRUE(t->eval_constraints(wp, gp) && t->eval_constraints(wm, gm));
      fd_J.col(c) = (gp - gm) / (2 * h);
      fd_H.col(c) = (lagrangian_gradient(wp) - lagrangian_gradient(wm)) / (2 * h);
    }
    auto rel = [](const Matrix& a, const Matrix& b) {
      return (a - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff());
    };
    EXPECT_LT(rel(J, fd_J), test::kFiniteDifferenceFirst);
    EXPECT_LT(rel(H, fd_H), test::kFiniteDifferenceSecond);
  }
}

TEST_P(TranscriptionDerivatives, IpoptReceivesTheTranscriptionsSparsityWithoutDenseBlocks) {
  for (int N : {5, 10}) {
    auto t = GetParam().make(N);
    const detail::IpoptSparsity ip = detail::ipopt_sparsity(*t);
    EXPECT_EQ(ip.n, t->num_variables());
    EXPECT_EQ(ip.m, t->num_constraints());
    EXPECT_EQ(ip.jacobian.rows, t->jacobian_pattern().rows);
    EXPECT_EQ(ip.jacobian.cols, t->jacobian_pattern().cols);
    EXPECT_EQ(ip.hessian.rows, t->hessian_pattern().rows);
    EXPECT_EQ(ip.hessian.cols, t->hessian_pattern().cols);
    std::set<std::pair<int, int>> jac, hess;
    for (Index i = 0; i < ip.jacobian.nnz(); ++i) {
      EXPECT_TRUE(jac.emplace(ip.jacobian.rows[i], ip.jacobian.cols[i]).second) << "duplicate Jacobian entry";
      EXPECT_LT(ip.jacobian.rows[i], ip.m);
      EXPECT_LT(ip.jacobian.cols[i], ip.n);
    }
    for (Index i = 0; i < ip.hessian.nnz(); ++i) {
      EXPECT_TRUE(hess.emplace(ip.hessian.rows[i], ip.hessian.cols[i]).second) << "duplicate Hessian entry";
      EXPECT_GE(ip.hessian.rows[i], ip.hessian.cols[i]) << "Hessian entries must be in the lower triangle";
    }
    // No entry couples variables more than one stage apart: a dense block spanning the horizon
    // would. (Stage size = distance between consecutive x_k.)
    const Index stage = t->state_offset(1);
    for (Index i = 0; i < ip.hessian.nnz(); ++i)
      EXPECT_LT(ip.hessian.rows[i] - ip.hessian.cols[i], stage);
  }
  // Linear growth: the nonzeros per added stage are the same from N = 5 to 10 and 10 to 20.
  auto nnz = [&](int N) {
    auto t = GetParam().make(N);
    return std::make_pair(t->jacobian_pattern().nnz(), t->hessian_pattern().nnz());
  };
  const auto a = nnz(5), b = nnz(10), c = nnz(20);
  EXPECT_EQ(2 * (b.first - a.first), c.first - b.first);
  EXPECT_EQ(2 * (b.second - a.second), c.second - b.second);
}

INSTANTIATE_TEST_SUITE_P(AllTranscriptions, TranscriptionDerivatives, ::testing::ValuesIn(cases()),
                         [](const auto& param_info) { return param_info.param.name; });

TEST(Transcription, ShiftGuessMovesEveryStageUpByOne) {
  MultipleShooting ms(vdp_ocp(4), {});
  Vector prev(ms.num_variables());
  for (Index i = 0; i < prev.size(); ++i) prev[i] = static_cast<double>(i);
  Vector x0(2);
  x0 << 7.0, 8.0;
  ms.set_initial_state(x0, Vector::Zero(1));
  Vector w0;
  ms.initial_guess(InitialGuess::Shift, &prev, w0);
  EXPECT_EQ(ms.state(w0, 0), x0);
  EXPECT_EQ(ms.control(w0, 0), ms.control(prev, 1));
  EXPECT_EQ(ms.state(w0, 2), ms.state(prev, 3));
  EXPECT_EQ(ms.control(w0, 3), ms.control(prev, 3));  // the last interval is kept
  EXPECT_EQ(ms.state(w0, 4), ms.state(prev, 4));
  ms.initial_guess(InitialGuess::Zeros, nullptr, w0);
  EXPECT_EQ(w0.tail(w0.size() - 2).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(ms.state(w0, 0), x0);
}

TEST(Transcription, SoftStateBoundsMoveTheStateBoundsToSoftRows) {
  // x1 in [-0.2, 0.5] (two rows per point), x2 >= -1 (one row per point): 2 slacks per interval.
  OcpProblem p = vdp_ocp(3);
  p.x_min << -0.2, -1.0;
  p.x_max << 0.5, kInf;
  p.soft_state_bounds = true;
  MultipleShooting ms(p, {});
  DirectCollocation dc(p, DirectCollocationOptions{2, CollocationPoints::Radau});
  for (Transcription* t : {static_cast<Transcription*>(&ms), static_cast<Transcription*>(&dc)}) {
    SCOPED_TRACE(t->method_name());
    const int points = t->extra_states() + 1;  // the collocation states and x_{k+1}
    ASSERT_EQ(t->slacks(), 2);
    EXPECT_EQ(t->stage_size(), 2 + 2 * t->extra_states() + 1 + 2);
    ASSERT_EQ(t->soft_rows().size(), static_cast<std::size_t>(3 * points));
    EXPECT_EQ(t->block_rows(), t->dynamics_rows() + 3 * points);
    for (int k = 0; k < 3; ++k) {
      for (int j = 0; j < 2; ++j) {
        EXPECT_EQ(t->variable_lower()[t->slack_offset(k) + j], 0.0);
        EXPECT_EQ(t->variable_upper()[t->slack_offset(k) + j], kInf);
      }
      for (Index v = t->state_offset(k + 1); v < t->state_offset(k + 1) + 2; ++v) {
        EXPECT_EQ(t->variable_lower()[v], -kInf) << "soft states have no hard bound";
        EXPECT_EQ(t->variable_upper()[v], kInf);
      }
    }
    // Row values and bounds at a point with x1 = -0.5 everywhere and slacks 0.25, 0.75.
    Vector w = Vector::Constant(t->num_variables(), -0.5), g(t->num_constraints());
    for (int k = 0; k < 3; ++k) w.segment(t->slack_offset(k), 2) << 0.25, 0.75;
    ASSERT_TRUE(t->eval_constraints(w, g));
    for (int k = 0; k < 3; ++k) {
      for (std::size_t r = 0; r < t->soft_rows().size(); ++r) {
        const auto& row = t->soft_rows()[r];
        const Index gi = t->constraint_offset(k) + t->soft_row_offset() + static_cast<Index>(r);
        EXPECT_DOUBLE_EQ(g[gi], -0.5 + row.sign * (row.slack == 0 ? 0.25 : 0.75));
        EXPECT_EQ(t->constraint_lower()[gi], row.sign > 0 ? p.x_min[row.state] : -kInf);
        EXPECT_EQ(t->constraint_upper()[gi], row.sign > 0 ? kInf : p.x_max[row.state]);
        EXPECT_EQ(row.slack, row.state);  // both states are bounded, in order
      }
    }
  }
}

}  // namespace
}  // namespace nmpc
