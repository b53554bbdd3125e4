// Tests of linalg/sparse_cholesky.hpp: CHOLMOD against Eigen's SimplicialLLT.
#include "srtc/linalg/sparse_cholesky.hpp"

#include <gtest/gtest.h>

#include <Eigen/SparseCholesky>
#include <limits>
#include <random>
#include <vector>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();

/// Shifted 5-point Laplacian on an m x m grid, A = L + shift I (SPD for shift > 0), both
/// triangles stored. Condition number ~ (8 + shift) / shift.
Eigen::SparseMatrix<double> laplacian(int m, double shift) {
  std::vector<Eigen::Triplet<double>> t;
  auto id = [m](int i, int j) { return i + m * j; };
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < m; ++i) {
      t.emplace_back(id(i, j), id(i, j), 4.0 + shift);
      if (i + 1 < m) t.emplace_back(id(i, j), id(i + 1, j), -1.0), t.emplace_back(id(i + 1, j), id(i, j), -1.0);
      if (j + 1 < m) t.emplace_back(id(i, j), id(i, j + 1), -1.0), t.emplace_back(id(i, j + 1), id(i, j), -1.0);
    }
  Eigen::SparseMatrix<double> a(m * m, m * m);
  a.setFromTriplets(t.begin(), t.end());
  return a;
}

Eigen::MatrixXd rhs(Eigen::Index n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g;
  Eigen::MatrixXd b(n, 2);
  for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = g(rng);
  return b;
}

/// Forward-error tolerance: cond(A) * c n eps with cond = (8 + shift) / shift.
double tolerance(Eigen::Index n, double shift) { return (8 + shift) / shift * 10 * n * kEps; }

TEST(SparseCholesky, MatchesSimplicialLlt) {
  const double shift = 0.1;
  const auto a = laplacian(20, shift);
  SparseCholesky chol;
  ASSERT_EQ(chol.compute(a), Status::kSuccess);
  EXPECT_EQ(chol.n_factorizations(), 1);
  const Eigen::MatrixXd b = rhs(a.rows(), 1);
  const Eigen::MatrixXd x = chol.solve(b);
  Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> ref(a);
  ASSERT_EQ(ref.info(), Eigen::Success);
  const Eigen::MatrixXd x_ref = ref.solve(b);
  EXPECT_LE((x - x_ref).cwiseAbs().maxCoeff(), tolerance(a.rows(), shift) * x_ref.cwiseAbs().maxCoeff());
  EXPECT_LE((a * x - b).cwiseAbs().maxCoeff(), 10 * a.rows() * kEps * 9 * x.cwiseAbs().maxCoeff());
}

TEST(SparseCholesky, OnlyTheLowerTriangleIsRead) {
  const auto full = laplacian(8, 1.0);
  Eigen::SparseMatrix<double> lower = full.triangularView<Eigen::Lower>();
  SparseCholesky a, b;
  ASSERT_EQ(a.compute(full), Status::kSuccess);
  ASSERT_EQ(b.compute(lower), Status::kSuccess);
  const Eigen::MatrixXd r = rhs(full.rows(), 2);
  EXPECT_LE((a.solve(r) - b.solve(r)).cwiseAbs().maxCoeff(), tolerance(full.rows(), 1.0));
}

TEST(SparseCholesky, RefactorisationReusesTheSymbolicAnalysis) {
  SparseCholesky chol;
  chol.analyze_pattern(laplacian(15, 0.5));
  EXPECT_EQ(chol.n_factorizations(), 0);
  ASSERT_EQ(chol.factorize(laplacian(15, 0.5)), Status::kSuccess);
  // Same pattern, new values: no new analysis, the counter keeps counting.
  const double shift = 2.0;
  const auto a2 = laplacian(15, shift);
  ASSERT_EQ(chol.factorize(a2), Status::kSuccess);
  EXPECT_EQ(chol.n_factorizations(), 2);
  const Eigen::MatrixXd b = rhs(a2.rows(), 3);
  Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> ref(a2);
  EXPECT_LE((chol.solve(b) - ref.solve(b)).cwiseAbs().maxCoeff(), tolerance(a2.rows(), shift));
  // A different pattern forces a new analysis (counter restarts) and still solves correctly.
  const auto a3 = laplacian(12, shift);
  ASSERT_EQ(chol.factorize(a3), Status::kSuccess);
  EXPECT_EQ(chol.n_factorizations(), 1);
  const Eigen::MatrixXd b3 = rhs(a3.rows(), 4);
  Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> ref3(a3);
  EXPECT_LE((chol.solve(b3) - ref3.solve(b3)).cwiseAbs().maxCoeff(), tolerance(a3.rows(), shift));
}

TEST(SparseCholesky, NonSpdGivesNumericalIssue) {
  const double shift = -1.0;  // L has eigenvalues down to ~0: L - I is indefinite
  auto a = laplacian(10, shift);
  SparseCholesky chol;
  EXPECT_EQ(chol.compute(a), Status::kNumericalIssue);
  EXPECT_EQ(chol.info(), Status::kNumericalIssue);
  EXPECT_THROW(chol.solve(rhs(a.rows(), 5)), NumericalError);
}

TEST(SparseCholesky, ShapeErrorsThrow) {
  SparseCholesky chol;
  EXPECT_THROW(chol.compute(Eigen::SparseMatrix<double>(3, 4)), DimensionMismatch);
  ASSERT_EQ(chol.compute(laplacian(4, 1.0)), Status::kSuccess);
  EXPECT_THROW(chol.solve(Eigen::MatrixXd::Ones(5, 1)), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::linalg
