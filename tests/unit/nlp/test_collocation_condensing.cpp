// The SQP's collocation elimination kernels (src/nlp/detail/collocation_condensing.hpp) against
// the dense products they replace: T' H T, T' (g + H t), T z + t and (g + H dy)_c, with T and t
// built explicitly. Both the AVX2 path and the portable one, at the paper's sizes (VdP: nx 2,
// nc 6, nv 1; CSTR: 3, 9, 2), with slacks, and past kWideCollocation's neighbourhood.
#include "nlp/detail/collocation_condensing.hpp"
#include "qp/detail/avx2_kernels.hpp"
#include "unit/qp/qp_test_problems.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <random>

namespace nmpc {
namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

struct Sizes {
  Index nx, nc, nv;
};

struct KernelsOn {
  ~KernelsOn() { detail::avx2::set_enabled(true); }
};

// T = [I 0; Ec; 0 I] and t = (0, e_c, 0) from E = [Ec | e_c].
void substitution(const Sizes& s, const Mat& E, Mat& T, Vec& t) {
  const Index ns = s.nx + s.nc + s.nv, nz = s.nx + s.nv;
  T = Mat::Zero(ns, nz);
  T.topLeftCorner(s.nx, s.nx).setIdentity();
  T.bottomRightCorner(s.nv, s.nv).setIdentity();
  T.middleRows(s.nx, s.nc) = E.leftCols(nz);
  t = Vec::Zero(ns);
  t.segment(s.nx, s.nc) = E.col(nz);
}

void check_sizes(const Sizes& s, std::mt19937& rng) {
  const Index ns = s.nx + s.nc + s.nv, nz = s.nx + s.nv;
  const Mat A = test::random_matrix(rng, ns, ns);
  const Mat H = A + A.transpose();  // symmetric, indefinite: the kernels do not need definiteness
  const Vec g = test::random_vector(rng, ns);
  // E inside a taller buffer (the SQP's E_ has the dx_{k+1} rows below the collocation rows).
  const Mat Ebuf = test::random_matrix(rng, s.nc + s.nx, nz + 1);
  const Mat E = Ebuf.topRows(s.nc);
  Mat T;
  Vec t;
  substitution(s, E, T, t);

  Mat Hz(nz, nz), Z(s.nc, nz + 1);
  Vec gz(nz);
  detail::condense_collocation_cost(s.nx, s.nc, s.nv, H.data(), Ebuf.data(), Ebuf.rows(), g.data(), Hz.data(),
                                    gz.data(), Z.data());
  const Mat Hz_ref = T.transpose() * H * T;
  const Vec gz_ref = T.transpose() * (g + H * t);
  const double scale = static_cast<double>(ns);  // rounding grows with the sums' lengths
  EXPECT_LE((Hz - Hz_ref).cwiseAbs().maxCoeff(), 1e-14 * scale * scale) << s.nx << " " << s.nc << " " << s.nv;
  EXPECT_LE((gz - gz_ref).cwiseAbs().maxCoeff(), 1e-14 * scale * scale) << s.nx << " " << s.nc << " " << s.nv;
  EXPECT_EQ((Hz - Hz.transpose()).cwiseAbs().maxCoeff(), 0.0);  // exactly symmetric

  const Vec z = test::random_vector(rng, nz);
  Vec dy(ns), gc(s.nc);
  detail::expand_collocation_step(s.nx, s.nc, s.nv, T.data(), t.data(), z.data(), H.data(), g.data(), dy.data(),
                                  gc.data());
  const Vec dy_ref = T * z + t;
  const Vec gc_ref = (g + H * dy_ref).segment(s.nx, s.nc);
  EXPECT_LE((dy - dy_ref).cwiseAbs().maxCoeff(), 1e-14 * scale);
  EXPECT_LE((gc - gc_ref).cwiseAbs().maxCoeff(), 1e-14 * scale * scale);
}

const Sizes kSizes[] = {{2, 6, 1}, {3, 9, 2}, {3, 9, 5}, {1, 1, 1}, {4, 4, 0}, {0, 5, 2}, {5, 31, 3}, {6, 32, 2},
                        {18, 72, 3}};

TEST(CollocationCondensing, MatchesTheDenseProducts) {
  std::mt19937 rng(20261225);
  for (const Sizes& s : kSizes) check_sizes(s, rng);
}

TEST(CollocationCondensing, PortablePathMatchesTheDenseProducts) {
  KernelsOn restore;
  detail::avx2::set_enabled(false);
  ASSERT_FALSE(detail::avx2::available());
  std::mt19937 rng(1225);
  for (const Sizes& s : kSizes) check_sizes(s, rng);
}

}  // namespace
}  // namespace nmpc
