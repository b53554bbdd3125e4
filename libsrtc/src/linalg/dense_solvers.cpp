// Dense factorisations through LAPACKE (see linalg/dense_solvers.hpp).
#include "srtc/linalg/dense_solvers.hpp"

#include <cblas.h>
#include <lapacke.h>

#include <limits>
#include <string>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

lapack_int to_lapack(Eigen::Index n) { return static_cast<lapack_int>(n); }
lapack_int ld(Eigen::Index rows) { return static_cast<lapack_int>(rows > 1 ? rows : 1); }

void check_square(const char* what, Eigen::Index rows, Eigen::Index cols) {
  if (rows != cols)
    throw DimensionMismatch(expected_got(what, "a square matrix", std::to_string(rows) + "x" + std::to_string(cols)));
}

}  // namespace

Status DenseCholesky::compute(const Eigen::Ref<const Eigen::MatrixXd>& a) {
  check_square("DenseCholesky::compute", a.rows(), a.cols());
  const Eigen::Index n = a.rows();
  factor_ = a;
  rcond_ = 0.0;
  if (n == 0) return status_ = Status::kSuccess;
  if (!factor_.template triangularView<Eigen::Lower>().toDenseMatrix().allFinite())
    return status_ = Status::kNumericalIssue;
  // ||A||_1 of the symmetric matrix from its lower triangle, needed by dpocon.
  const double anorm = LAPACKE_dlansy(LAPACK_COL_MAJOR, '1', 'L', to_lapack(n), factor_.data(), ld(n));
  const lapack_int info = LAPACKE_dpotrf(LAPACK_COL_MAJOR, 'L', to_lapack(n), factor_.data(), ld(n));
  factor_.template triangularView<Eigen::StrictlyUpper>().setZero();
  if (info != 0) return status_ = Status::kNumericalIssue;  // info > 0: leading minor not positive definite
  double rcond = 0.0;
  if (LAPACKE_dpocon(LAPACK_COL_MAJOR, 'L', to_lapack(n), factor_.data(), ld(n), anorm, &rcond) != 0)
    return status_ = Status::kNumericalIssue;
  rcond_ = rcond;
  // Ill-conditioned when cond_1(A) >= 1 / (n eps): a solve then loses all digits (Higham 10.1).
  const double limit = static_cast<double>(n) * std::numeric_limits<double>::epsilon();
  status_ = rcond_ < limit ? Status::kIllConditioned : Status::kSuccess;
  return status_;
}

namespace {
/// Both solves: a valid factorisation and right-hand sides of its size.
void check_solvable(Status status, Eigen::Index factor_rows, Eigen::Index rhs_rows) {
  if (status != Status::kSuccess && status != Status::kIllConditioned)
    throw NumericalError("DenseCholesky::solve: no valid factorisation (status " + std::string(to_string(status)) +
                         "); call compute() on a symmetric positive-definite matrix first");
  if (rhs_rows != factor_rows)
    throw DimensionMismatch(expected_got("DenseCholesky::solve right-hand side rows", std::to_string(factor_rows),
                                         std::to_string(rhs_rows)));
}
}  // namespace

void DenseCholesky::solve_in_place(Eigen::Ref<Eigen::MatrixXd> b) const {
  check_solvable(status_, factor_.rows(), b.rows());
  if (b.rows() == 0 || b.cols() == 0) return;
  const lapack_int info = LAPACKE_dpotrs(LAPACK_COL_MAJOR, 'L', to_lapack(factor_.rows()), to_lapack(b.cols()),
                                         factor_.data(), ld(factor_.rows()), b.data(), ld(b.outerStride()));
  if (info != 0) throw NumericalError("LAPACKE_dpotrs failed, info = " + std::to_string(info));
}

Eigen::MatrixXd DenseCholesky::solve(const Eigen::Ref<const Eigen::MatrixXd>& b) const {
  Eigen::MatrixXd x = b;
  solve_in_place(x);
  return x;
}

void DenseCholesky::solve_in_place(Eigen::Ref<Eigen::MatrixXf> b) const {
  check_solvable(status_, factor_.rows(), b.rows());
  if (b.rows() == 0 || b.cols() == 0) return;
  Eigen::MatrixXf lf = factor_.triangularView<Eigen::Lower>().toDenseMatrix().cast<float>();
  const lapack_int info = LAPACKE_spotrs(LAPACK_COL_MAJOR, 'L', to_lapack(lf.rows()), to_lapack(b.cols()), lf.data(),
                                         ld(lf.rows()), b.data(), ld(b.outerStride()));
  if (info != 0) throw NumericalError("LAPACKE_spotrs failed, info = " + std::to_string(info));
}

void DenseCholesky::solve_right_in_place(Eigen::Ref<Eigen::MatrixXd> x) const {
  check_solvable(status_, factor_.rows(), x.cols());
  if (x.rows() == 0 || x.cols() == 0) return;
  const int k = static_cast<int>(x.rows()), n = static_cast<int>(factor_.rows());
  const int ldx = static_cast<int>(x.outerStride()), ldl = static_cast<int>(factor_.outerStride());
  cblas_dtrsm(CblasColMajor, CblasRight, CblasLower, CblasTrans, CblasNonUnit, k, n, 1.0, factor_.data(), ldl, x.data(), ldx);
  cblas_dtrsm(CblasColMajor, CblasRight, CblasLower, CblasNoTrans, CblasNonUnit, k, n, 1.0, factor_.data(), ldl, x.data(),
              ldx);
}

void DenseCholesky::solve_right_in_place(Eigen::Ref<Eigen::MatrixXf> x) const {
  check_solvable(status_, factor_.rows(), x.cols());
  if (x.rows() == 0 || x.cols() == 0) return;
  const Eigen::MatrixXf lf = factor_.triangularView<Eigen::Lower>().toDenseMatrix().cast<float>();
  const int k = static_cast<int>(x.rows()), n = static_cast<int>(lf.rows());
  const int ldx = static_cast<int>(x.outerStride()), ldl = static_cast<int>(lf.outerStride());
  cblas_strsm(CblasColMajor, CblasRight, CblasLower, CblasTrans, CblasNonUnit, k, n, 1.0f, lf.data(), ldl, x.data(), ldx);
  cblas_strsm(CblasColMajor, CblasRight, CblasLower, CblasNoTrans, CblasNonUnit, k, n, 1.0f, lf.data(), ldl, x.data(), ldx);
}

Eigen::MatrixXd DenseCholesky::inverse() const {
  if (status_ != Status::kSuccess && status_ != Status::kIllConditioned)
    throw NumericalError("DenseCholesky::inverse: no valid factorisation (status " +
                         std::string(to_string(status_)) + ")");
  Eigen::MatrixXd inv = factor_;
  const Eigen::Index n = inv.rows();
  if (n == 0) return inv;
  const lapack_int info = LAPACKE_dpotri(LAPACK_COL_MAJOR, 'L', to_lapack(n), inv.data(), ld(n));
  if (info != 0) throw NumericalError("LAPACKE_dpotri failed, info = " + std::to_string(info));
  inv.template triangularView<Eigen::StrictlyUpper>() = inv.transpose();
  return inv;
}

SymmetricEigen symmetric_eigen(const Eigen::Ref<const Eigen::MatrixXd>& a) {
  check_square("symmetric_eigen", a.rows(), a.cols());
  SymmetricEigen out;
  const Eigen::Index n = a.rows();
  Eigen::MatrixXd v = a;
  Eigen::VectorXd w(n);
  if (n > 0) {
    if (!v.template triangularView<Eigen::Lower>().toDenseMatrix().allFinite()) {
      out.status = Status::kNumericalIssue;
      return out;
    }
    const lapack_int info = LAPACKE_dsyevd(LAPACK_COL_MAJOR, 'V', 'L', to_lapack(n), v.data(), ld(n), w.data());
    if (info < 0) throw NumericalError("LAPACKE_dsyevd: invalid argument " + std::to_string(-info));
    if (info > 0) {
      out.status = Status::kNoConvergence;
      return out;
    }
  }
  // dsyevd returns ascending eigenvalues: reverse to decreasing order.
  out.values = w.reverse();
  out.vectors = v.rowwise().reverse();
  out.status = Status::kSuccess;
  return out;
}

Svd svd(const Eigen::Ref<const Eigen::MatrixXd>& a) {
  const Eigen::Index m = a.rows(), n = a.cols(), k = std::min(m, n);
  Svd out;
  Eigen::MatrixXd work = a;
  out.u.resize(m, k);
  out.s.resize(k);
  Eigen::MatrixXd vt(k, n);
  if (k > 0) {
    if (!work.allFinite()) {
      out.status = Status::kNumericalIssue;
      return out;
    }
    const lapack_int info = LAPACKE_dgesdd(LAPACK_COL_MAJOR, 'S', to_lapack(m), to_lapack(n), work.data(), ld(m),
                                           out.s.data(), out.u.data(), ld(m), vt.data(), ld(k));
    if (info < 0) throw NumericalError("LAPACKE_dgesdd: invalid argument " + std::to_string(-info));
    if (info > 0) {
      out.status = Status::kNoConvergence;
      return out;
    }
  }
  out.v = vt.transpose();
  out.status = Status::kSuccess;
  return out;
}

Eigen::MatrixXd solve_spd(const Eigen::Ref<const Eigen::MatrixXd>& a, const Eigen::Ref<const Eigen::MatrixXd>& b) {
  check_square("solve_spd", a.rows(), a.cols());
  if (b.rows() != a.rows())
    throw DimensionMismatch(expected_got("solve_spd right-hand side rows", std::to_string(a.rows()),
                                         std::to_string(b.rows())));
  Eigen::MatrixXd f = a;
  Eigen::MatrixXd x = b;
  const Eigen::Index n = a.rows();
  if (n == 0 || b.cols() == 0) return x;
  const lapack_int info = LAPACKE_dposv(LAPACK_COL_MAJOR, 'L', to_lapack(n), to_lapack(b.cols()), f.data(), ld(n),
                                        x.data(), ld(n));
  if (info > 0)
    throw NumericalError(expected_got("solve_spd", "a symmetric positive-definite matrix",
                                      "leading minor " + std::to_string(info) + " not positive definite",
                                      "regularise the system (add a multiple of the identity)"));
  if (info < 0) throw NumericalError("LAPACKE_dposv: invalid argument " + std::to_string(-info));
  return x;
}

}  // namespace srtc::linalg
