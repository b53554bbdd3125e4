#pragma once
// Dense products at the machine's speed through OpenBLAS (hidden behind this header), and the
// choice of the OpenBLAS kernel (DESIGN.md section 5).
//
// Debian's OpenBLAS 0.3.21 does not recognise recent Intel CPUs (Sapphire Rapids) and falls back
// to generic kernels at a fifth of the speed. select_fast_kernel() picks the right kernel
// deliberately: the kernel is fixed when libopenblas is loaded, so it re-executes the process with
// OPENBLAS_CORETYPE set, then verify_kernel() checks products against a reference.
#include <Eigen/Core>
#include <cstddef>
#include <string>

namespace srtc::linalg {

struct BlasInfo {
  std::string library;     ///< "OpenBLAS 0.3.21 ..." (openblas_get_config).
  std::string kernel;      ///< openblas_get_corename(), e.g. "SkylakeX" or "Prescott".
  std::string cpu;         ///< What the CPU supports ("avx512", "avx2", "sse").
  int n_threads = 1;
  bool kernel_forced = false;  ///< OPENBLAS_CORETYPE was set (by srtc or the user).
  bool verified = false;       ///< verify_kernel() passed in this process.
};

/// Call first in main(): when OPENBLAS_CORETYPE is unset and OpenBLAS runs a kernel slower than
/// the CPU supports, sets OPENBLAS_CORETYPE and re-executes argv (never returns then). Set
/// SRTC_NO_KERNEL_SELECTION=1 to disable. Safe to call when the environment is already set.
void select_fast_kernel(int argc, char** argv);
/// Checks sgemm/dgemm of the running kernel against a plain reference product; returns true when
/// the relative error is within a few epsilons times the dimension. Records the result in blas_info().
bool verify_kernel();
BlasInfo blas_info();
/// Threads used by BLAS (and FFTW through linalg/fft.hpp). 0 = all cores.
void set_threads(int n_threads);
int threads();

/// C = alpha op(A) op(B) + beta C (sgemm). C must be sized rows(op(A)) x cols(op(B)).
void gemm(float alpha, const Eigen::Ref<const Eigen::MatrixXf>& a, bool transpose_a,
          const Eigen::Ref<const Eigen::MatrixXf>& b, bool transpose_b, float beta,
          Eigen::Ref<Eigen::MatrixXf> c);
/// C = alpha op(A) op(B) + beta C (dgemm).
void gemm(double alpha, const Eigen::Ref<const Eigen::MatrixXd>& a, bool transpose_a,
          const Eigen::Ref<const Eigen::MatrixXd>& b, bool transpose_b, double beta,
          Eigen::Ref<Eigen::MatrixXd> c);
/// C = alpha A^T A + beta C (lower and upper filled), dsyrk / ssyrk.
void syrk_transposed(double alpha, const Eigen::Ref<const Eigen::MatrixXd>& a, double beta,
                     Eigen::Ref<Eigen::MatrixXd> c);
void syrk_transposed(float alpha, const Eigen::Ref<const Eigen::MatrixXf>& a, float beta,
                     Eigen::Ref<Eigen::MatrixXf> c);
/// Convenience: returns op(A) op(B).
Eigen::MatrixXf multiply(const Eigen::Ref<const Eigen::MatrixXf>& a, const Eigen::Ref<const Eigen::MatrixXf>& b,
                         bool transpose_a = false, bool transpose_b = false);
Eigen::MatrixXd multiply(const Eigen::Ref<const Eigen::MatrixXd>& a, const Eigen::Ref<const Eigen::MatrixXd>& b,
                         bool transpose_a = false, bool transpose_b = false);
/// Asks the kernel to back [data, data + bytes) with transparent huge pages (madvise
/// MADV_HUGEPAGE on the 2 MB-aligned part), before the memory is first touched: a freshly allocated
/// CM of 200+ MB otherwise takes ~50,000 page faults inside the GEMM that first writes it (the
/// likely cause of the update's GEMM being 11 % slower than a bare one in issue 9's EPYC figures;
/// not measured here without this call). A no-op where THP is off or the range holds no aligned
/// 2 MB page; never fails.
void prefer_huge_pages(void* data, std::size_t bytes) noexcept;

/// y = A x (sgemv), for the real-time path: noexcept, no allocation.
void gemv(const Eigen::Ref<const Eigen::MatrixXf>& a, const Eigen::Ref<const Eigen::VectorXf>& x,
          Eigen::Ref<Eigen::VectorXf> y) noexcept;

}  // namespace srtc::linalg
