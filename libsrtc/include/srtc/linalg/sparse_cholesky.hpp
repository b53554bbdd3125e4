#pragma once
// Sparse Cholesky through CHOLMOD (hidden behind this header). The symbolic analysis is kept so
// that a matrix with the same pattern and new values (a mis-registration update) only refactors.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>

#include "srtc/core/status.hpp"

namespace srtc::linalg {

class SparseCholesky {
 public:
  SparseCholesky();
  ~SparseCholesky();
  SparseCholesky(const SparseCholesky&) = delete;
  SparseCholesky& operator=(const SparseCholesky&) = delete;
  SparseCholesky(SparseCholesky&&) noexcept;
  SparseCholesky& operator=(SparseCholesky&&) noexcept;

  /// Symbolic analysis of the pattern of a symmetric matrix (the lower triangle is read).
  void analyze_pattern(const Eigen::SparseMatrix<double>& a);
  /// Numeric factorisation; reuses the symbolic analysis when the pattern is unchanged.
  Status factorize(const Eigen::SparseMatrix<double>& a);
  /// analyze_pattern + factorize.
  Status compute(const Eigen::SparseMatrix<double>& a);
  Eigen::MatrixXd solve(const Eigen::Ref<const Eigen::MatrixXd>& b) const;
  Status info() const;
  /// Number of numeric factorisations since the last analysis (for tests of reuse).
  int n_factorizations() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace srtc::linalg
