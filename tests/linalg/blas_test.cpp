// Tests of linalg/blas.hpp: OpenBLAS products against Eigen's own products.
#include "srtc/linalg/blas.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <limits>
#include <random>
#include <tuple>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

template <class T>
Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic> random_matrix(Eigen::Index r, Eigen::Index c, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic> m(r, c);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<T>(u(rng));
  return m;
}

/// Forward error bound of a dot product of length k with entries in [-1, 1] (Higham 3.1),
/// evaluated twice (BLAS and Eigen): 2 k eps, with a factor 2 margin for the scaling by alpha.
template <class T>
double product_tolerance(Eigen::Index k) {
  return 4.0 * static_cast<double>(k) * std::numeric_limits<T>::epsilon();
}

TEST(Blas, VerifyKernelPassesAndIsRecorded) {
  EXPECT_TRUE(verify_kernel());
  const BlasInfo info = blas_info();
  EXPECT_TRUE(info.verified);
  EXPECT_FALSE(info.kernel.empty());
  EXPECT_NE(info.library.find("OpenBLAS"), std::string::npos);
  EXPECT_GE(info.n_threads, 1);
}

// (transpose_a, transpose_b) combinations, float and double.
class GemmTest : public ::testing::TestWithParam<std::tuple<bool, bool>> {};

template <class T>
void check_gemm(bool ta, bool tb) {
  const Eigen::Index m = 37, k = 53, n = 29;  // odd sizes exercise the edge kernels
  auto a = random_matrix<T>(ta ? k : m, ta ? m : k, 1);
  auto b = random_matrix<T>(tb ? n : k, tb ? k : n, 2);
  auto c = random_matrix<T>(m, n, 3);
  const T alpha = T(0.75), beta = T(-0.5);
  Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic> opa = a, opb = b;
  if (ta) opa = a.transpose();
  if (tb) opb = b.transpose();
  Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic> expected = alpha * opa * opb + beta * c;
  gemm(alpha, a, ta, b, tb, beta, c);
  EXPECT_LE((c - expected).cwiseAbs().maxCoeff(), product_tolerance<T>(k));
}

TEST_P(GemmTest, FloatMatchesEigen) { check_gemm<float>(std::get<0>(GetParam()), std::get<1>(GetParam())); }
TEST_P(GemmTest, DoubleMatchesEigen) { check_gemm<double>(std::get<0>(GetParam()), std::get<1>(GetParam())); }

INSTANTIATE_TEST_SUITE_P(Transposes, GemmTest, ::testing::Combine(::testing::Bool(), ::testing::Bool()));

TEST(Blas, GemmOnBlocksUsesTheirStride) {
  auto big = random_matrix<double>(40, 40, 4);
  auto b = random_matrix<double>(10, 6, 5);
  Eigen::MatrixXd c(8, 6);
  c.setZero();
  gemm(1.0, big.block(3, 5, 8, 10), false, b, false, 0.0, c);
  const Eigen::MatrixXd expected = big.block(3, 5, 8, 10) * b;
  EXPECT_LE((c - expected).cwiseAbs().maxCoeff(), product_tolerance<double>(10));
}

TEST(Blas, GemmShapeErrorsThrowDimensionMismatch) {
  Eigen::MatrixXd a(4, 3), b(5, 2), c(4, 2);
  EXPECT_THROW(gemm(1.0, a, false, b, false, 0.0, c), DimensionMismatch);  // k: 3 vs 5
  Eigen::MatrixXd b2(3, 2), c_bad(3, 2);
  EXPECT_THROW(gemm(1.0, a, false, b2, false, 0.0, c_bad), DimensionMismatch);  // C rows
  Eigen::MatrixXf af(4, 3), bf(4, 2), cf(3, 3);
  EXPECT_THROW(gemm(1.0f, af, true, bf, false, 0.0f, cf), DimensionMismatch);  // C cols
  EXPECT_THROW(multiply(a, b), DimensionMismatch);
}

TEST(Blas, SyrkTransposedMatchesAtA) {
  auto a = random_matrix<double>(45, 17, 6);
  Eigen::MatrixXd c = random_matrix<double>(17, 17, 7);
  c = (c + c.transpose()).eval();
  Eigen::MatrixXd expected = 2.0 * a.transpose() * a + 0.5 * c;
  syrk_transposed(2.0, a, 0.5, c);
  EXPECT_LE((c - expected).cwiseAbs().maxCoeff(), 4 * product_tolerance<double>(45));
  EXPECT_EQ((c - c.transpose()).cwiseAbs().maxCoeff(), 0.0);

  auto af = random_matrix<float>(45, 17, 8);
  Eigen::MatrixXf cf(17, 17);
  cf.setZero();
  syrk_transposed(1.0f, af, 0.0f, cf);
  const Eigen::MatrixXf expected_f = af.transpose() * af;
  EXPECT_LE((cf - expected_f).cwiseAbs().maxCoeff(), product_tolerance<float>(45));
  Eigen::MatrixXd wrong(3, 3);
  EXPECT_THROW(syrk_transposed(1.0, a, 0.0, wrong), DimensionMismatch);
}

TEST(Blas, MultiplyAndGemvMatchEigen) {
  auto a = random_matrix<float>(23, 31, 9);
  auto b = random_matrix<float>(23, 12, 10);
  const Eigen::MatrixXf expected = a.transpose() * b;
  EXPECT_LE((multiply(a, b, true, false) - expected).cwiseAbs().maxCoeff(), product_tolerance<float>(23));
  Eigen::VectorXf x = random_matrix<float>(31, 1, 11);
  Eigen::VectorXf y(23);
  gemv(a, x, y);
  EXPECT_LE((y - a * x).cwiseAbs().maxCoeff(), product_tolerance<float>(31));
}

}  // namespace
}  // namespace srtc::linalg
