// DenseLu against Eigen::PartialPivLU (the same pivoting rule, so the same factors) and against
// the residuals of its own solves, on seeded random matrices of the SQP's elimination sizes and
// on matrices that need pivoting (a zero leading entry, a permutation).
#include "nmpc/core/dense_lu.hpp"
#include "support/no_alloc_guard.hpp"

#include <Eigen/LU>
#include <gtest/gtest.h>

#include <random>

namespace nmpc {
namespace {

Matrix random_matrix(std::mt19937& rng, Index rows, Index cols) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Matrix m(rows, cols);
  for (Index j = 0; j < cols; ++j)
    for (Index i = 0; i < rows; ++i) m(i, j) = u(rng);
  return m;
}

TEST(DenseLu, SolvesAndTransposedSolvesMatchPartialPivLu) {
  std::mt19937 rng(5);
  int cases = 0;
  for (Index n : {1, 2, 3, 5, 8, 12, 20, 33, 63}) {
    for (int rep = 0; rep < 20; ++rep) {
      Matrix K = random_matrix(rng, n, n);
      if (rep % 4 == 0 && n > 1) K(0, 0) = 0.0;  // the first pivot must come from another row
      if (rep % 4 == 1) K = Matrix(K.rowwise().reverse()).eval();
      const Matrix B = random_matrix(rng, n, 4);
      const Vector c = random_matrix(rng, n, 1).col(0);
      DenseLu lu;
      lu.resize(n);
      lu.compute(K);
      Matrix X = B;
      lu.solve_in_place(X);
      Vector y = c;
      lu.solve_transposed_in_place(y);
      const Eigen::PartialPivLU<Matrix> ref(K);
      const Matrix Xref = ref.solve(B);
      const Vector yref = ref.transpose().solve(c);
      const double scale = 1.0 + Xref.cwiseAbs().maxCoeff() + yref.cwiseAbs().maxCoeff();
      SCOPED_TRACE("n = " + std::to_string(n) + ", rep " + std::to_string(rep));
      EXPECT_LE((K * X - B).cwiseAbs().maxCoeff(), 1e-11 * scale);
      EXPECT_LE((K.transpose() * y - c).cwiseAbs().maxCoeff(), 1e-11 * scale);
      EXPECT_LE((X - Xref).cwiseAbs().maxCoeff(), 1e-10 * scale);
      EXPECT_LE((y - yref).cwiseAbs().maxCoeff(), 1e-10 * scale);
      ++cases;
    }
  }
  EXPECT_EQ(cases, 180);
}

// From 32 rows, several right-hand sides at once take the blocked solve (where the CPU has AVX2
// + FMA); one column at a time the plain one. Both give the same answer to rounding.
TEST(DenseLu, ABlockedSolveOfManyColumnsMatchesColumnByColumn) {
  std::mt19937 rng(6);
  for (Index n : {32, 40, 63}) {
    for (Index cols : {2, 5, 29}) {
      Matrix K = random_matrix(rng, n, n);
      K(0, 0) = 0.0;  // pivoting
      DenseLu lu;
      lu.resize(n);
      lu.compute(K);
      const Matrix B = random_matrix(rng, n, cols);
      Matrix X = B;
      lu.solve_in_place(X);
      for (Index r = 0; r < cols; ++r) {
        Vector x = B.col(r);
        lu.solve_in_place(x);
        EXPECT_LE((X.col(r) - x).cwiseAbs().maxCoeff(), 1e-11 * (1.0 + x.cwiseAbs().maxCoeff()))
            << "n " << n << ", column " << r << " of " << cols;
      }
      EXPECT_LE((K * X - B).cwiseAbs().maxCoeff(), 1e-11 * (1.0 + X.cwiseAbs().maxCoeff())) << n;
    }
  }
}

// Below 32 rows, several right-hand sides go four at a time through AVX2 vectors (where the CPU
// has them; lu_solve_small), one column alone the plain solve. Every size of the compile-time
// dispatch and past it, column counts that leave one to three in the last group of four, and a
// block of a taller matrix (a leading dimension past n, as the SQP's E_ has): the same answers.
TEST(DenseLu, ASmallSolveOfSeveralColumnsMatchesColumnByColumn) {
  std::mt19937 rng(8);
  int cases = 0;
  for (Index n = 1; n <= 31; ++n) {
    for (Index cols : {2, 3, 4, 5, 6, 9}) {
      Matrix K = random_matrix(rng, n, n);
      if (n > 1) K(0, 0) = 0.0;  // pivoting
      DenseLu lu;
      lu.resize(n);
      lu.compute(K);
      const Matrix B = random_matrix(rng, n + 3, cols);
      Matrix Xbuf = B;
      auto X = Xbuf.topRows(n);
      lu.solve_in_place(X);
      EXPECT_EQ(Xbuf.bottomRows(3), B.bottomRows(3)) << "rows past n written, n " << n;
      for (Index r = 0; r < cols; ++r) {
        Vector x = B.col(r).head(n);
        lu.solve_in_place(x);
        EXPECT_LE((X.col(r) - x).cwiseAbs().maxCoeff(), 1e-11 * (1.0 + x.cwiseAbs().maxCoeff()))
            << "n " << n << ", column " << r << " of " << cols;
      }
      EXPECT_LE((K * X - B.topRows(n)).cwiseAbs().maxCoeff(), 1e-11 * (1.0 + X.cwiseAbs().maxCoeff())) << n;
      ++cases;
    }
  }
  EXPECT_EQ(cases, 31 * 6);
}

TEST(DenseLu, ASingularMatrixGivesNonFiniteSolvesNotACrash) {
  Matrix K = Matrix::Zero(3, 3);
  K(0, 0) = 1.0;
  K(1, 1) = 1.0;  // the third row and column are zero
  DenseLu lu;
  lu.resize(3);
  lu.compute(K);
  Matrix X = Matrix::Ones(3, 1);
  lu.solve_in_place(X);
  EXPECT_FALSE(X.allFinite());
  Matrix Y = Matrix::Ones(3, 5);  // several columns: the same, four at a time
  lu.solve_in_place(Y);
  for (Index r = 0; r < 5; ++r) EXPECT_FALSE(Y.col(r).allFinite()) << r;
}

TEST(DenseLu, FactorAndSolvesAllocateNothing) {
  if (!test::counts_malloc())
    GTEST_SKIP() << "malloc is not counted in this build (a sanitizer owns it); the Release suite checks this";
  std::mt19937 rng(6);
  const Matrix K = random_matrix(rng, 8, 8);
  Matrix B = random_matrix(rng, 8, 4);
  Vector c = random_matrix(rng, 8, 1).col(0);
  DenseLu lu;
  lu.resize(8);
  test::NoAllocGuard guard;
  lu.compute(K);
  lu.solve_in_place(B);
  lu.solve_transposed_in_place(c);
  EXPECT_EQ(guard.allocations(), 0);
}

}  // namespace
}  // namespace nmpc
