// The AVX2 kernels (src/qp/detail/avx2_kernels.cpp) against plain loops, at every edge of their
// blocking (rows past a multiple of 8 and of 4, columns past a multiple of 4, the lower
// triangle's diagonal blocks), and RiccatiIpm with them against RiccatiIpm without them.
#include "nmpc/qp/riccati_ipm.hpp"
#include "qp/detail/avx2_kernels.hpp"
#include "qp/detail/small_dense.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace nmpc {
namespace {

namespace avx2 = detail::avx2;

std::vector<double> random_values(std::mt19937& rng, Index n) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> v(static_cast<std::size_t>(n));
  for (double& x : v) x = u(rng);
  return v;
}

// The KKT conditions at the returned point, at the solver's default tolerances with room for
// the checker's own rounding (as test_riccati_ipm.cpp checks them).
void expect_kkt(const OcpQp& qp, const OcpQpSolution& sol) {
  const test::KktErrors e = test::kkt_errors(qp, sol);
  const double scale = test::data_scale(qp);
  EXPECT_LE(std::max({e.stationarity, e.dynamics, e.primal}), 1e-7 * scale);
  EXPECT_EQ(e.dual, 0.0);
  EXPECT_LE(e.complementarity, 1e-7 * std::max(1.0, e.max_multiplier));
}

// Restores the kernels' state at the end of a test that turns them off.
struct KernelsOn {
  ~KernelsOn() { avx2::set_enabled(true); }
};

#define SKIP_WITHOUT_AVX2()                                                                    \
  if (!avx2::available()) GTEST_SKIP() << "this CPU (or NMPC_DISABLE_AVX2) has no AVX2 + FMA: " \
                                          "the portable path is the only one"

TEST(Avx2Kernels, GemmMatchesPlainLoopsAtEveryEdge) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(7);
  int cases = 0;
  for (Index m : {1, 3, 4, 5, 7, 8, 9, 12, 13, 16, 21, 28}) {
    for (Index n : {1, 2, 3, 4, 5, 8, 21}) {
      for (Index k : {0, 1, 3, 21}) {
        for (const bool transposed_b : {false, true}) {
          for (const double sign : {1.0, -1.0}) {
            for (const bool lower : {false, true}) {
              if (lower && m != n) continue;
              const Index lda = m + 2, ldb = transposed_b ? n + 1 : k + 3, ldc = m + 1;
              const std::vector<double> A = random_values(rng, lda * std::max<Index>(k, 1));
              const std::vector<double> B = random_values(rng, ldb * (transposed_b ? std::max<Index>(k, 1) : n));
              std::vector<double> C = random_values(rng, ldc * n);
              const std::vector<double> C0 = C;
              const Index rs = transposed_b ? ldb : 1, cs = transposed_b ? 1 : ldb;
              avx2::gemm(m, n, k, sign, A.data(), lda, B.data(), rs, cs, C.data(), ldc, lower);
              SCOPED_TRACE("m " + std::to_string(m) + " n " + std::to_string(n) + " k " +
                           std::to_string(k) + (transposed_b ? " B'" : " B") + (lower ? " lower" : ""));
              for (Index j = 0; j < n; ++j) {
                for (Index i = 0; i < ldc; ++i) {
                  const auto e = static_cast<std::size_t>(i + j * ldc);
                  if (i >= m || (lower && i < j)) {
                    ASSERT_EQ(C[e], C0[e]) << "entry (" << i << ", " << j << ") outside the update";
                    continue;
                  }
                  double s = 0.0, scale = 0.0;
                  for (Index l = 0; l < k; ++l) {
                    const double p = A[static_cast<std::size_t>(i + l * lda)] * B[static_cast<std::size_t>(l * rs + j * cs)];
                    s += p;
                    scale += std::abs(p);
                  }
                  ASSERT_NEAR(C[e], C0[e] + sign * s, 1e-14 * (1.0 + scale)) << "entry (" << i << ", " << j << ")";
                }
              }
              ++cases;
            }
          }
        }
      }
    }
  }
  EXPECT_GT(cases, 1000);
}

TEST(Avx2Kernels, GemmSetDoesNotReadItsDestination) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(12);
  for (Index m : {1, 4, 7, 9, 21, 28}) {
    for (Index n : {1, 3, 4, 21}) {
      const Index k = 21, lda = m + 1, ldb = k, ldc = m + 2;
      const std::vector<double> A = random_values(rng, lda * k), B = random_values(rng, ldb * n);
      std::vector<double> C(static_cast<std::size_t>(ldc * n), std::numeric_limits<double>::quiet_NaN());
      avx2::gemm_set(m, n, k, A.data(), lda, B.data(), 1, ldb, C.data(), ldc);
      for (Index j = 0; j < n; ++j) {
        for (Index i = 0; i < ldc; ++i) {
          const double got = C[static_cast<std::size_t>(i + j * ldc)];
          if (i >= m) {
            EXPECT_TRUE(std::isnan(got)) << "row " << i << " past m = " << m << " was written";
            continue;
          }
          double s = 0.0;
          for (Index l = 0; l < k; ++l) s += A[static_cast<std::size_t>(i + l * lda)] * B[static_cast<std::size_t>(l + j * ldb)];
          EXPECT_NEAR(got, s, 1e-13) << m << " x " << n << " (" << i << ", " << j << ")";
        }
      }
    }
  }
}

// The condensing's small products (M, K in 4..6): every instantiated size, tight and padded
// leading dimensions, rows of C past M left alone.
template <int M, int K>
void check_small_set(std::mt19937& rng) {
  for (Index n : {0, 1, 2, 5, 17}) {
    for (const Index pad : {0, 3}) {
      const Index lda = M + pad, ldb = K + pad, ldc = M + pad;
      const std::vector<double> A = random_values(rng, lda * K), B = random_values(rng, ldb * std::max<Index>(n, 1));
      std::vector<double> C(static_cast<std::size_t>(ldc * std::max<Index>(n, 1)), std::numeric_limits<double>::quiet_NaN());
      avx2::gemm_small_set<M, K>(n, A.data(), lda, B.data(), ldb, C.data(), ldc);
      for (Index j = 0; j < n; ++j) {
        for (Index i = 0; i < ldc; ++i) {
          const double got = C[static_cast<std::size_t>(i + j * ldc)];
          if (i >= M) {
            EXPECT_TRUE(std::isnan(got)) << "row " << i << " past M = " << M << " was written";
            continue;
          }
          double s = 0.0;
          for (Index l = 0; l < K; ++l) s += A[static_cast<std::size_t>(i + l * lda)] * B[static_cast<std::size_t>(l + j * ldb)];
          EXPECT_NEAR(got, s, 1e-14 * K) << M << " x " << K << " n " << n << " (" << i << ", " << j << ")";
        }
      }
    }
  }
}

TEST(Avx2Kernels, SmallSetMatchesPlainLoopsAtTheCondensingSizes) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(31);
  check_small_set<4, 4>(rng);
  check_small_set<4, 5>(rng);
  check_small_set<4, 6>(rng);
  check_small_set<5, 4>(rng);
  check_small_set<5, 5>(rng);
  check_small_set<5, 6>(rng);
  check_small_set<6, 4>(rng);
  check_small_set<6, 5>(rng);
  check_small_set<6, 6>(rng);
}

TEST(Avx2Kernels, InverseLowerRowsIsTheTransposedInverse) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(33);
  for (Index n : {1, 2, 3, 4, 5, 8, 9, 30, 41}) {
    // A well-conditioned lower triangle: unit-size diagonal, small entries below it.
    std::vector<double> L(static_cast<std::size_t>(n * n), 0.0), dinv(static_cast<std::size_t>(n));
    std::uniform_real_distribution<double> off(-0.3, 0.3), diag(1.0, 2.0);
    for (Index j = 0; j < n; ++j) {
      L[static_cast<std::size_t>(j + j * n)] = diag(rng);
      dinv[static_cast<std::size_t>(j)] = 1.0 / L[static_cast<std::size_t>(j + j * n)];
      for (Index i = j + 1; i < n; ++i) L[static_cast<std::size_t>(i + j * n)] = off(rng);
    }
    std::vector<double> J(static_cast<std::size_t>(n * n), std::numeric_limits<double>::quiet_NaN());
    avx2::inverse_lower_rows(n, L.data(), dinv.data(), J.data());
    // J = L^{-T}: L' J = I, and J upper triangular (J(r, c) = 0 for r > c).
    for (Index c = 0; c < n; ++c) {
      for (Index r = 0; r < n; ++r) {
        if (r > c) {
          EXPECT_EQ(J[static_cast<std::size_t>(r + c * n)], 0.0) << "n " << n << " (" << r << ", " << c << ")";
        }
        double s = 0.0;
        for (Index l = 0; l < n; ++l) s += L[static_cast<std::size_t>(l + r * n)] * J[static_cast<std::size_t>(l + c * n)];
        EXPECT_NEAR(s, r == c ? 1.0 : 0.0, 1e-13) << "n " << n << " (L' J)(" << r << ", " << c << ")";
      }
    }
  }
}

TEST(Avx2Kernels, GemvMatchesPlainLoops) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(8);
  for (Index m : {1, 3, 4, 5, 8, 11, 21, 40}) {
    for (Index n : {1, 3, 4, 5, 7, 8, 21}) {
      const Index lda = m + 3;
      const std::vector<double> A = random_values(rng, lda * n);
      const std::vector<double> xn = random_values(rng, n), xt = random_values(rng, m);
      std::vector<double> yn = random_values(rng, m), yt = random_values(rng, n);
      const std::vector<double> yn0 = yn, yt0 = yt;
      avx2::gemv_n(m, n, 0.7, A.data(), lda, xn.data(), yn.data());
      avx2::gemv_t(m, n, -1.3, A.data(), lda, xt.data(), yt.data());
      for (Index i = 0; i < m; ++i) {
        double s = 0.0;
        for (Index j = 0; j < n; ++j) s += A[static_cast<std::size_t>(i + j * lda)] * xn[static_cast<std::size_t>(j)];
        EXPECT_NEAR(yn[static_cast<std::size_t>(i)], yn0[static_cast<std::size_t>(i)] + 0.7 * s, 1e-14 * static_cast<double>(1 + n)) << m << " x " << n;
      }
      for (Index j = 0; j < n; ++j) {
        double s = 0.0;
        for (Index i = 0; i < m; ++i) s += A[static_cast<std::size_t>(i + j * lda)] * xt[static_cast<std::size_t>(i)];
        EXPECT_NEAR(yt[static_cast<std::size_t>(j)], yt0[static_cast<std::size_t>(j)] - 1.3 * s, 1e-14 * static_cast<double>(1 + m)) << m << " x " << n;
      }
    }
  }
}

// A random symmetric positive definite n x n matrix (lower triangle and all), leading dimension ld.
std::vector<double> random_spd(std::mt19937& rng, Index n, Index ld) {
  const std::vector<double> G = random_values(rng, n * n);
  std::vector<double> S(static_cast<std::size_t>(ld * n), 0.0);
  for (Index j = 0; j < n; ++j) {
    for (Index i = 0; i < n; ++i) {
      double s = i == j ? 0.5 * static_cast<double>(n) : 0.0;
      for (Index l = 0; l < n; ++l) s += G[static_cast<std::size_t>(i + l * n)] * G[static_cast<std::size_t>(j + l * n)];
      S[static_cast<std::size_t>(i + j * ld)] = s;
    }
  }
  return S;
}

TEST(Avx2Kernels, PartialCholeskyMatchesThePortableOne) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(9);
  for (Index n : {1, 2, 5, 8, 9, 13, 24, 28}) {
    for (Index nc : {Index{0}, Index{1}, Index{3}, Index{7}, n}) {
      if (nc > n) continue;
      const Index ld = n + 1;
      const std::vector<double> S = random_spd(rng, n, ld);
      std::vector<double> fast = S, plain = S;
      ASSERT_TRUE(avx2::potrf_lower(n, nc, fast.data(), ld));
      ASSERT_TRUE(detail::small::potrf_lower(n, nc, plain.data(), ld));
      for (Index j = 0; j < n; ++j) {
        for (Index i = 0; i < ld; ++i) {
          const auto e = static_cast<std::size_t>(i + j * ld);
          if (i < j || i >= n) {
            EXPECT_EQ(fast[e], S[e]) << "n " << n << " nc " << nc << ": (" << i << ", " << j << ") is not in the lower triangle";
          } else {
            EXPECT_NEAR(fast[e], plain[e], 1e-12 * (1.0 + std::abs(plain[e]))) << "n " << n << " nc " << nc << " (" << i << ", " << j << ")";
          }
        }
      }
    }
  }
}

TEST(Avx2Kernels, PartialCholeskyRefusesWhereThePortableOneDoes) {
  SKIP_WITHOUT_AVX2();
  std::mt19937 rng(10);
  const Index n = 12, ld = 12;
  for (Index bad = 0; bad < 5; ++bad) {
    std::vector<double> S = random_spd(rng, n, ld);
    // Make the leading (bad + 1) x (bad + 1) block indefinite: its last pivot turns negative.
    S[static_cast<std::size_t>(bad + bad * ld)] = -1.0 - static_cast<double>(bad);
    for (Index l = 0; l < bad; ++l) {
      S[static_cast<std::size_t>(bad + l * ld)] = 0.0;
    }
    std::vector<double> fast = S, plain = S;
    EXPECT_FALSE(avx2::potrf_lower(n, 5, fast.data(), ld)) << bad;
    EXPECT_FALSE(detail::small::potrf_lower(n, 5, plain.data(), ld)) << bad;
    // With only the first `bad` columns factored, the bad pivot lies in the Schur complement,
    // which is not tested.
    std::vector<double> early = S;
    EXPECT_TRUE(avx2::potrf_lower(n, bad, early.data(), ld)) << bad;
  }
}

// RiccatiIpm on stages past the small sizes (the general kernel, which takes these kernels)
// gives the same answer with them and without them, and both satisfy the KKT conditions.
TEST(Avx2Kernels, RiccatiIpmGivesTheSameAnswerWithAndWithoutThem) {
  SKIP_WITHOUT_AVX2();
  KernelsOn restore;
  std::mt19937 rng(11);
  int compared = 0;
  for (int n = 0; n < 40; ++n) {
    test::RandomQpSpec sp;
    sp.N = test::uniform_index(rng, 2, 15);
    sp.nx_min = test::uniform_index(rng, 8, 22);
    sp.nx_max = sp.nx_min + (n % 3 == 0 ? test::uniform_index(rng, 1, 3) : 0);
    sp.nu_min = test::uniform_index(rng, 1, 4);
    sp.nu_max = sp.nu_min + test::uniform_index(rng, 0, 4);
    sp.ng_max = test::uniform_index(rng, 0, 6);
    sp.x0_fixed = n % 2 == 0;
    const OcpQp qp = test::random_feasible_qp(rng, sp);
    SCOPED_TRACE("instance " + std::to_string(n));
    RiccatiIpm with, without;
    with.setup(qp.dims);
    without.setup(qp.dims);
    OcpQpSolution a(qp.dims), b(qp.dims);
    ASSERT_TRUE(avx2::set_enabled(true));
    const RiccatiIpmResult ra = with.solve(qp, a);
    ASSERT_FALSE(avx2::set_enabled(false));
    const RiccatiIpmResult rb = without.solve(qp, b);
    avx2::set_enabled(true);
    ASSERT_EQ(ra.status, SolveStatus::Solved) << ra.message;
    ASSERT_EQ(rb.status, SolveStatus::Solved) << rb.message;
    expect_kkt(qp, a);
    expect_kkt(qp, b);
    EXPECT_NEAR(ra.objective, rb.objective, 1e-8 * (1.0 + std::abs(rb.objective)));
    for (Index k = 0; k <= qp.dims.N; ++k) {
      const auto ku = static_cast<std::size_t>(k);
      EXPECT_LE((a.x[ku] - b.x[ku]).lpNorm<Eigen::Infinity>(), 1e-6 * (1.0 + b.x[ku].lpNorm<Eigen::Infinity>())) << k;
      EXPECT_LE((a.u[ku] - b.u[ku]).lpNorm<Eigen::Infinity>(), 1e-6 * (1.0 + b.u[ku].lpNorm<Eigen::Infinity>())) << k;
    }
    ++compared;
  }
  EXPECT_EQ(compared, 40);
}

// detail::all_finite, both paths: every length to past two vectors, one infinity or NaN at
// every position (and huge finite values, whose x - x is still 0), against std::isfinite.
TEST(Avx2Kernels, AllFiniteFindsEveryInfinityAndNan) {
  KernelsOn restore;
  std::mt19937 rng(31);
  const double specials[] = {std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
                             std::numeric_limits<double>::quiet_NaN()};
  int checked = 0;
  for (const bool avx : {true, false}) {
    if (avx2::set_enabled(avx) != avx) continue;  // no AVX2 here: the portable path only
    for (Index n = 0; n <= 21; ++n) {
      std::vector<double> x = random_values(rng, n);
      for (double& v : x) v *= std::numeric_limits<double>::max();
      EXPECT_TRUE(detail::all_finite(x.data(), n)) << n;
      for (Index at = 0; at < n; ++at) {
        for (const double special : specials) {
          std::vector<double> y = x;
          y[static_cast<std::size_t>(at)] = special;
          EXPECT_FALSE(detail::all_finite(y.data(), n)) << n << " " << at << " " << special << " avx2 " << avx;
          ++checked;
        }
      }
    }
  }
  EXPECT_GE(checked, 693);  // 3 x (0 + 1 + ... + 21) per path
}

}  // namespace
}  // namespace nmpc
