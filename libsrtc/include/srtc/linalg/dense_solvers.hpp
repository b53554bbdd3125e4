#pragma once
// Dense factorisations through LAPACKE (hidden behind this header), Eigen-style lifecycle:
// compute() then solve(), outcome in info()/report(). Symmetric eigen-decomposition and SVD for
// the modal basis.
#include <Eigen/Core>
#include <memory>

#include "srtc/core/status.hpp"

namespace srtc::linalg {

/// Cholesky A = L L^T of a symmetric positive-definite matrix (dpotrf), with a reciprocal
/// condition-number estimate (dpocon).
class DenseCholesky {
 public:
  /// Factorises a copy of a (only the lower triangle is read). Returns the outcome.
  Status compute(const Eigen::Ref<const Eigen::MatrixXd>& a);
  /// Solves A X = B in place (B: n x k).
  void solve_in_place(Eigen::Ref<Eigen::MatrixXd> b) const;
  Eigen::MatrixXd solve(const Eigen::Ref<const Eigen::MatrixXd>& b) const;
  /// Solves A X = B in place in single precision (spotrs with the double factor rounded to
  /// float): half the time and memory traffic of the double solve for many right-hand sides;
  /// relative accuracy ~ cond(L) x 6e-8 (L the Cholesky factor), so for well-regularised A only.
  void solve_in_place(Eigen::Ref<Eigen::MatrixXf> b) const;
  /// X = X A^-1 in place (X: k x n), i.e. A^-1 applied from the right: X L^-T L^-1 by two
  /// triangular solves (trsm, side right). The float form rounds the factor to float, as above.
  void solve_right_in_place(Eigen::Ref<Eigen::MatrixXd> x) const;
  void solve_right_in_place(Eigen::Ref<Eigen::MatrixXf> x) const;
  /// A^-1 (dpotri), symmetric.
  Eigen::MatrixXd inverse() const;
  Status info() const { return status_; }
  /// Reciprocal 1-norm condition number estimate (0 when not computed).
  double rcond() const { return rcond_; }
  Eigen::Index rows() const { return factor_.rows(); }
  const Eigen::MatrixXd& factor() const { return factor_; }  ///< Lower triangle holds L.

 private:
  Eigen::MatrixXd factor_;
  Status status_ = Status::kNotRun;  // until compute()
  double rcond_ = 0.0;
};

/// Symmetric eigen-decomposition A = V diag(w) V^T (dsyevd), eigenvalues in decreasing order.
struct SymmetricEigen {
  Eigen::VectorXd values;   ///< Decreasing.
  Eigen::MatrixXd vectors;  ///< Columns, orthonormal.
  Status status = Status::kNotRun;  ///< kSuccess once computed.
};
SymmetricEigen symmetric_eigen(const Eigen::Ref<const Eigen::MatrixXd>& a);

/// Thin SVD A = U diag(s) V^T (dgesdd), singular values decreasing.
struct Svd {
  Eigen::MatrixXd u;
  Eigen::VectorXd s;
  Eigen::MatrixXd v;
  Status status = Status::kNotRun;  ///< kSuccess once computed.
};
Svd svd(const Eigen::Ref<const Eigen::MatrixXd>& a);

/// Solves the symmetric positive-definite system A X = B (dposv); throws NumericalError if A is
/// not positive definite.
Eigen::MatrixXd solve_spd(const Eigen::Ref<const Eigen::MatrixXd>& a, const Eigen::Ref<const Eigen::MatrixXd>& b);

}  // namespace srtc::linalg
