// Tests of linalg/dense_solvers.hpp: LAPACKE factorisations against Eigen's own.
#include "srtc/linalg/dense_solvers.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <limits>
#include <random>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();

Eigen::MatrixXd random_matrix(Eigen::Index r, Eigen::Index c, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g;
  Eigen::MatrixXd m(r, c);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = g(rng);
  return m;
}

/// A = G G^T / n + I: symmetric positive definite with eigenvalues in [1, ~5] (Marchenko-Pastur).
Eigen::MatrixXd random_spd(Eigen::Index n, unsigned seed) {
  const Eigen::MatrixXd g = random_matrix(n, n, seed);
  return g * g.transpose() / static_cast<double>(n) + Eigen::MatrixXd::Identity(n, n);
}

class DenseSizeTest : public ::testing::TestWithParam<int> {};

TEST_P(DenseSizeTest, CholeskyMatchesEigenLlt) {
  const int n = GetParam();
  const Eigen::MatrixXd a = random_spd(n, 1);
  DenseCholesky chol;
  ASSERT_EQ(chol.compute(a), Status::kSuccess);
  const Eigen::MatrixXd& l = chol.factor();
  // Backward stability of Cholesky: ||L L^T - A|| <= c n eps ||A|| (Higham Thm 10.3).
  const double scale = a.cwiseAbs().maxCoeff();
  EXPECT_LE((l * l.transpose() - a).cwiseAbs().maxCoeff(), 4 * n * kEps * scale);
  const Eigen::MatrixXd l_eigen = a.llt().matrixL();
  EXPECT_LE((l - l_eigen).cwiseAbs().maxCoeff(), 4 * n * kEps * scale);

  const Eigen::MatrixXd b = random_matrix(n, 3, 2);
  const Eigen::MatrixXd x = chol.solve(b);
  // Forward error <= cond(A) * backward error; cond(A) <= ~6 for this family.
  const Eigen::MatrixXd x_eigen = a.llt().solve(b);
  EXPECT_LE((x - x_eigen).cwiseAbs().maxCoeff(), 40 * n * kEps * x_eigen.cwiseAbs().maxCoeff());

  // From the right: X A^-1 = (A^-1 X^T)^T (A symmetric), double and float.
  const Eigen::MatrixXd xr = random_matrix(4, n, 3);
  Eigen::MatrixXd yr = xr;
  chol.solve_right_in_place(yr);
  const Eigen::MatrixXd yr_ref = a.llt().solve(xr.transpose()).transpose();
  EXPECT_LE((yr - yr_ref).cwiseAbs().maxCoeff(), 40 * n * kEps * yr_ref.cwiseAbs().maxCoeff());
  Eigen::MatrixXf yf = xr.cast<float>();
  chol.solve_right_in_place(yf);
  EXPECT_LE((yf.cast<double>() - yr_ref).cwiseAbs().maxCoeff(), 40 * n * 6e-8 * yr_ref.cwiseAbs().maxCoeff());

  const Eigen::MatrixXd inv = chol.inverse();
  EXPECT_LE((inv * a - Eigen::MatrixXd::Identity(n, n)).cwiseAbs().maxCoeff(), 40 * n * kEps);
  EXPECT_EQ((inv - inv.transpose()).cwiseAbs().maxCoeff(), 0.0);

  // dpocon estimates ||A^-1||_1 from below, so rcond_est >= the exact rcond; Hager's estimator
  // is exact or within a small factor in practice.
  const double exact = 1.0 / (a.cwiseAbs().colwise().sum().maxCoeff() * inv.cwiseAbs().colwise().sum().maxCoeff());
  EXPECT_GE(chol.rcond(), exact * (1 - 1e-8));
  EXPECT_LE(chol.rcond(), 10 * exact);
}

TEST_P(DenseSizeTest, SymmetricEigenMatchesEigenSolver) {
  const int n = GetParam();
  const Eigen::MatrixXd g = random_matrix(n, n, 3);
  const Eigen::MatrixXd a = (g + g.transpose()) / 2;
  const SymmetricEigen e = symmetric_eigen(a);
  ASSERT_EQ(e.status, Status::kSuccess);
  ASSERT_EQ(e.values.size(), n);
  for (int i = 1; i < n; ++i) EXPECT_GE(e.values(i - 1), e.values(i));
  const double norm = a.norm();
  // Eigenvalues are perfectly conditioned: |dw| <= ||dA||_2 ~ n eps ||A||.
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> ref(a);
  EXPECT_LE((e.values - ref.eigenvalues().reverse()).cwiseAbs().maxCoeff(), 4 * n * kEps * norm);
  EXPECT_LE((a * e.vectors - e.vectors * e.values.asDiagonal()).cwiseAbs().maxCoeff(), 4 * n * kEps * norm);
  EXPECT_LE((e.vectors.transpose() * e.vectors - Eigen::MatrixXd::Identity(n, n)).cwiseAbs().maxCoeff(),
            4 * n * kEps);
}

TEST_P(DenseSizeTest, SvdMatchesJacobiSvdTallAndWide) {
  const int n = GetParam();
  for (const auto& [m, k] : {std::pair<int, int>{n + 5, n}, std::pair<int, int>{n, n + 5}}) {
    const Eigen::MatrixXd a = random_matrix(m, k, 4);
    const Svd s = svd(a);
    ASSERT_EQ(s.status, Status::kSuccess);
    const int r = std::min(m, k);
    ASSERT_EQ(s.s.size(), r);
    ASSERT_EQ(s.u.rows(), m);
    ASSERT_EQ(s.u.cols(), r);
    ASSERT_EQ(s.v.rows(), k);
    ASSERT_EQ(s.v.cols(), r);
    for (int i = 1; i < r; ++i) EXPECT_GE(s.s(i - 1), s.s(i));
    const double norm = s.s(0);
    Eigen::JacobiSVD<Eigen::MatrixXd> ref(a);
    EXPECT_LE((s.s - ref.singularValues()).cwiseAbs().maxCoeff(), 4 * std::max(m, k) * kEps * norm);
    EXPECT_LE((s.u * s.s.asDiagonal() * s.v.transpose() - a).cwiseAbs().maxCoeff(), 4 * std::max(m, k) * kEps * norm);
    EXPECT_LE((s.u.transpose() * s.u - Eigen::MatrixXd::Identity(r, r)).cwiseAbs().maxCoeff(), 4 * m * kEps);
    EXPECT_LE((s.v.transpose() * s.v - Eigen::MatrixXd::Identity(r, r)).cwiseAbs().maxCoeff(), 4 * k * kEps);
  }
}

TEST_P(DenseSizeTest, SolveSpdMatchesEigen) {
  const int n = GetParam();
  const Eigen::MatrixXd a = random_spd(n, 5);
  const Eigen::MatrixXd b = random_matrix(n, 2, 6);
  const Eigen::MatrixXd x = solve_spd(a, b);
  const Eigen::MatrixXd x_eigen = a.llt().solve(b);
  EXPECT_LE((x - x_eigen).cwiseAbs().maxCoeff(), 40 * n * kEps * x_eigen.cwiseAbs().maxCoeff());
}

INSTANTIATE_TEST_SUITE_P(Sizes, DenseSizeTest, ::testing::Values(1, 7, 64, 150));

TEST(DenseCholesky, NonSpdGivesNumericalIssue) {
  Eigen::MatrixXd a = random_spd(20, 7);
  a(13, 13) = -50.0;  // a negative diagonal element: not positive definite
  DenseCholesky chol;
  EXPECT_EQ(chol.compute(a), Status::kNumericalIssue);
  EXPECT_EQ(chol.info(), Status::kNumericalIssue);
  EXPECT_THROW(chol.solve(Eigen::MatrixXd::Ones(20, 1)), NumericalError);
  EXPECT_THROW(chol.inverse(), NumericalError);
  EXPECT_THROW(solve_spd(a, Eigen::MatrixXd::Ones(20, 1)), NumericalError);
  Eigen::MatrixXd nan = random_spd(5, 8);
  nan(2, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(chol.compute(nan), Status::kNumericalIssue);
}

TEST(DenseCholesky, NearlySingularIsIllConditioned) {
  const int n = 4;
  Eigen::VectorXd d(n);
  d << 1.0, 1.0, 1.0, 0.1 * kEps;  // cond = 10 / eps > 1 / (n eps)
  DenseCholesky chol;
  EXPECT_EQ(chol.compute(d.asDiagonal().toDenseMatrix()), Status::kIllConditioned);
  EXPECT_NEAR(chol.rcond(), 0.1 * kEps, 1e-3 * kEps);
}

TEST(DenseSolvers, ShapeErrorsThrow) {
  DenseCholesky chol;
  EXPECT_THROW(chol.compute(Eigen::MatrixXd::Ones(3, 4)), DimensionMismatch);
  ASSERT_EQ(chol.compute(random_spd(3, 9)), Status::kSuccess);
  EXPECT_THROW(chol.solve(Eigen::MatrixXd::Ones(4, 1)), DimensionMismatch);
  EXPECT_THROW(symmetric_eigen(Eigen::MatrixXd::Ones(2, 3)), DimensionMismatch);
  EXPECT_THROW(solve_spd(random_spd(3, 9), Eigen::MatrixXd::Ones(2, 1)), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::linalg
