// Sparse Cholesky through CHOLMOD (see linalg/sparse_cholesky.hpp).
//
// The lower triangle of A is copied once per call into a compressed column matrix that CHOLMOD
// reads through a non-owning cholmod_sparse view (stype = -1: lower triangle stored). The
// symbolic factor (fill-reducing ordering, elimination tree, supernodes) is computed by
// analyze_pattern() and kept; factorize() compares the pattern with the analysed one and only
// re-analyses when it changed.
#include "srtc/linalg/sparse_cholesky.hpp"

#include <cholmod.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "srtc/core/error.hpp"

namespace srtc::linalg {

struct SparseCholesky::Impl {
  cholmod_common common;
  cholmod_factor* factor = nullptr;
  Eigen::Index n = -1;
  std::vector<int> outer, inner;  ///< Pattern of the analysed lower triangle.
  Status status = Status::kNotRun;  // nothing factorised yet
  int n_factorizations = 0;

  Impl() {
    cholmod_start(&common);
    common.print = 0;  // no messages on stdout; outcomes are reported through Status
    // Always the supernodal L L^T (LAPACK dpotrf on the supernodes): a simplicial LDL^T would
    // "succeed" on indefinite matrices, and srtc needs non-SPD input reported.
    common.supernodal = CHOLMOD_SUPERNODAL;
  }
  ~Impl() {
    if (factor) cholmod_free_factor(&factor, &common);
    cholmod_finish(&common);
  }
};

namespace {

using SparseCol = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

SparseCol lower_of(const Eigen::SparseMatrix<double>& a) {
  if (a.rows() != a.cols())
    throw DimensionMismatch(expected_got("SparseCholesky matrix", "square",
                                         std::to_string(a.rows()) + "x" + std::to_string(a.cols())));
  SparseCol lower = a.triangularView<Eigen::Lower>();
  lower.makeCompressed();
  return lower;
}

/// Non-owning CHOLMOD view of a compressed column matrix holding the lower triangle.
cholmod_sparse view_of(SparseCol& a) {
  cholmod_sparse s{};
  s.nrow = static_cast<size_t>(a.rows());
  s.ncol = static_cast<size_t>(a.cols());
  s.nzmax = static_cast<size_t>(a.nonZeros());
  s.p = a.outerIndexPtr();
  s.i = a.innerIndexPtr();
  s.x = a.valuePtr();
  s.stype = -1;
  s.itype = CHOLMOD_INT;
  s.xtype = CHOLMOD_REAL;
  s.dtype = CHOLMOD_DOUBLE;
  s.sorted = 1;
  s.packed = 1;
  return s;
}

bool same_pattern(const SparseCol& a, const std::vector<int>& outer, const std::vector<int>& inner) {
  const auto nnz = static_cast<std::size_t>(a.nonZeros());
  if (static_cast<std::size_t>(a.cols() + 1) != outer.size() || nnz != inner.size()) return false;
  return std::equal(outer.begin(), outer.end(), a.outerIndexPtr()) &&
         std::equal(inner.begin(), inner.end(), a.innerIndexPtr());
}

}  // namespace

SparseCholesky::SparseCholesky() : impl_(std::make_unique<Impl>()) {}
SparseCholesky::~SparseCholesky() = default;
SparseCholesky::SparseCholesky(SparseCholesky&&) noexcept = default;
SparseCholesky& SparseCholesky::operator=(SparseCholesky&&) noexcept = default;

void SparseCholesky::analyze_pattern(const Eigen::SparseMatrix<double>& a) {
  SparseCol lower = lower_of(a);
  cholmod_sparse view = view_of(lower);
  if (impl_->factor) cholmod_free_factor(&impl_->factor, &impl_->common);
  impl_->factor = cholmod_analyze(&view, &impl_->common);
  if (!impl_->factor || impl_->common.status < CHOLMOD_OK)
    throw NumericalError("cholmod_analyze failed (status " + std::to_string(impl_->common.status) + ")");
  impl_->n = a.rows();
  impl_->outer.assign(lower.outerIndexPtr(), lower.outerIndexPtr() + lower.cols() + 1);
  impl_->inner.assign(lower.innerIndexPtr(), lower.innerIndexPtr() + lower.nonZeros());
  impl_->n_factorizations = 0;
  impl_->status = Status::kNotRun;  // analysed, not factorised
}

Status SparseCholesky::factorize(const Eigen::SparseMatrix<double>& a) {
  SparseCol lower = lower_of(a);
  if (!impl_->factor || !same_pattern(lower, impl_->outer, impl_->inner)) analyze_pattern(a);
  for (Eigen::Index k = 0; k < lower.nonZeros(); ++k)
    if (!std::isfinite(lower.valuePtr()[k])) return impl_->status = Status::kNumericalIssue;
  cholmod_sparse view = view_of(lower);
  const int ok = cholmod_factorize(&view, impl_->factor, &impl_->common);
  ++impl_->n_factorizations;
  if (!ok || impl_->common.status < CHOLMOD_OK)
    throw NumericalError("cholmod_factorize failed (status " + std::to_string(impl_->common.status) + ")");
  // CHOLMOD_NOT_POSDEF is a warning: the factorisation stopped at column factor->minor < n.
  if (impl_->common.status == CHOLMOD_NOT_POSDEF || impl_->factor->minor < impl_->factor->n)
    return impl_->status = Status::kNumericalIssue;
  return impl_->status = Status::kSuccess;
}

Status SparseCholesky::compute(const Eigen::SparseMatrix<double>& a) {
  analyze_pattern(a);
  return factorize(a);
}

Eigen::MatrixXd SparseCholesky::solve(const Eigen::Ref<const Eigen::MatrixXd>& b) const {
  if (impl_->status != Status::kSuccess)
    throw NumericalError("SparseCholesky::solve: no valid factorisation (status " +
                         std::string(to_string(impl_->status)) + "); call compute() first");
  if (b.rows() != impl_->n)
    throw DimensionMismatch(expected_got("SparseCholesky::solve right-hand side rows", std::to_string(impl_->n),
                                         std::to_string(b.rows())));
  Eigen::MatrixXd rhs = b;  // contiguous copy for the dense view
  cholmod_dense view{};
  view.nrow = static_cast<size_t>(rhs.rows());
  view.ncol = static_cast<size_t>(rhs.cols());
  view.nzmax = static_cast<size_t>(rhs.size());
  view.d = static_cast<size_t>(rhs.rows());
  view.x = rhs.data();
  view.xtype = CHOLMOD_REAL;
  view.dtype = CHOLMOD_DOUBLE;
  cholmod_dense* x = cholmod_solve(CHOLMOD_A, impl_->factor, &view, &impl_->common);
  if (!x) throw NumericalError("cholmod_solve failed (status " + std::to_string(impl_->common.status) + ")");
  Eigen::MatrixXd out = Eigen::Map<const Eigen::MatrixXd>(static_cast<const double*>(x->x), rhs.rows(), rhs.cols());
  cholmod_free_dense(&x, &impl_->common);
  return out;
}

Status SparseCholesky::info() const { return impl_->status; }
int SparseCholesky::n_factorizations() const { return impl_->n_factorizations; }

}  // namespace srtc::linalg
