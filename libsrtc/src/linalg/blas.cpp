// Dense products through OpenBLAS and the deliberate choice of its kernel (DESIGN.md section 5).
#include "srtc/linalg/blas.hpp"

#include <cblas.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdlib>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

bool g_verified = false;

/// Environment variable that records that srtc itself chose the kernel (avoids exec loops).
constexpr const char* kSelectedMarker = "SRTC_KERNEL_SELECTED";

std::string cpu_features() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl"))
    return "avx512";
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return "avx2";
  return "sse";
}

/// The OpenBLAS core name that runs the fastest kernels this CPU supports, as OpenBLAS 0.3.21
/// spells it for OPENBLAS_CORETYPE.
std::string best_core_for(const std::string& cpu) {
  if (cpu == "avx512") return "SkylakeX";
  if (cpu == "avx2") return "Haswell";
  return "";
}

/// Kernels OpenBLAS may pick that are slower than the CPU supports.
bool is_generic_core(const std::string& core, const std::string& cpu) {
  if (cpu == "avx512") return core != "SkylakeX" && core != "Cooperlake" && core != "SapphireRapids";
  if (cpu == "avx2") return core == "Prescott" || core == "Core2" || core == "Nehalem" || core == "Sandybridge";
  return false;
}

template <class T>
double reference_check() {
  // Odd sizes exercise the edge kernels; 131 x 77 x 93.
  const int m = 131, k = 77, n = 93;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic> a(m, k), b(k, n), c(m, n), ref(m, n);
  for (Eigen::Index i = 0; i < a.size(); ++i) a.data()[i] = static_cast<T>(u(rng));
  for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = static_cast<T>(u(rng));
  c.setZero();
  gemm(T(1), a, false, b, false, T(0), c);
  // Reference in long double, naive triple loop.
  double max_err = 0, max_ref = 0;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) {
      long double s = 0;
      for (int l = 0; l < k; ++l) s += static_cast<long double>(a(i, l)) * b(l, j);
      max_err = std::max(max_err, std::abs(static_cast<double>(s - c(i, j))));
      max_ref = std::max(max_ref, std::abs(static_cast<double>(s)));
    }
  return max_err / max_ref;
}

}  // namespace

void select_fast_kernel(int argc, char** argv) {
  (void)argc;
  if (std::getenv("SRTC_NO_KERNEL_SELECTION") || std::getenv("OPENBLAS_CORETYPE") || std::getenv(kSelectedMarker))
    return;
  const std::string cpu = cpu_features();
  const std::string core = openblas_get_corename();
  if (!is_generic_core(core, cpu)) return;
  const std::string best = best_core_for(cpu);
  if (best.empty()) return;
  setenv("OPENBLAS_CORETYPE", best.c_str(), 1);
  setenv(kSelectedMarker, "1", 1);
  // The kernel is chosen when libopenblas is loaded: start the program again with the variable set.
  execv("/proc/self/exe", argv);
  // execv failed: carry on with the generic kernel (correct, only slower).
}

bool verify_kernel() {
  const double es = reference_check<float>();
  const double ed = reference_check<double>();
  // Tolerance: a few units of rounding per accumulated term (k = 77).
  const double tol_f = 77 * 4 * std::numeric_limits<float>::epsilon();
  const double tol_d = 77 * 4 * std::numeric_limits<double>::epsilon();
  g_verified = es < tol_f && ed < tol_d;
  return g_verified;
}

BlasInfo blas_info() {
  BlasInfo info;
  info.library = openblas_get_config();
  info.kernel = openblas_get_corename();
  info.cpu = cpu_features();
  info.n_threads = openblas_get_num_threads();
  info.kernel_forced = std::getenv("OPENBLAS_CORETYPE") != nullptr;
  info.verified = g_verified;
  return info;
}

void set_threads(int n_threads) {
  if (n_threads <= 0) n_threads = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  openblas_set_num_threads(n_threads);
}
int threads() { return openblas_get_num_threads(); }

namespace {
void check_gemm_shapes(Eigen::Index ar, Eigen::Index ac, bool ta, Eigen::Index br, Eigen::Index bc, bool tb,
                       Eigen::Index cr, Eigen::Index cc) {
  const Eigen::Index m = ta ? ac : ar, k = ta ? ar : ac;
  const Eigen::Index kb = tb ? bc : br, n = tb ? br : bc;
  if (k != kb || cr != m || cc != n)
    throw DimensionMismatch(expected_got("gemm", "op(A) m x k, op(B) k x n, C m x n",
                                         "op(A) " + std::to_string(m) + "x" + std::to_string(k) + ", op(B) " +
                                             std::to_string(kb) + "x" + std::to_string(n) + ", C " +
                                             std::to_string(cr) + "x" + std::to_string(cc)));
}
}  // namespace

void gemm(float alpha, const Eigen::Ref<const Eigen::MatrixXf>& a, bool ta, const Eigen::Ref<const Eigen::MatrixXf>& b,
          bool tb, float beta, Eigen::Ref<Eigen::MatrixXf> c) {
  check_gemm_shapes(a.rows(), a.cols(), ta, b.rows(), b.cols(), tb, c.rows(), c.cols());
  const int m = static_cast<int>(c.rows()), n = static_cast<int>(c.cols());
  const int k = static_cast<int>(ta ? a.rows() : a.cols());
  if (m == 0 || n == 0) return;
  cblas_sgemm(CblasColMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans, m, n, k, alpha,
              a.data(), static_cast<int>(std::max<Eigen::Index>(1, a.outerStride())), b.data(),
              static_cast<int>(std::max<Eigen::Index>(1, b.outerStride())), beta, c.data(),
              static_cast<int>(std::max<Eigen::Index>(1, c.outerStride())));
}

void gemm(double alpha, const Eigen::Ref<const Eigen::MatrixXd>& a, bool ta,
          const Eigen::Ref<const Eigen::MatrixXd>& b, bool tb, double beta, Eigen::Ref<Eigen::MatrixXd> c) {
  check_gemm_shapes(a.rows(), a.cols(), ta, b.rows(), b.cols(), tb, c.rows(), c.cols());
  const int m = static_cast<int>(c.rows()), n = static_cast<int>(c.cols());
  const int k = static_cast<int>(ta ? a.rows() : a.cols());
  if (m == 0 || n == 0) return;
  cblas_dgemm(CblasColMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans, m, n, k, alpha,
              a.data(), static_cast<int>(std::max<Eigen::Index>(1, a.outerStride())), b.data(),
              static_cast<int>(std::max<Eigen::Index>(1, b.outerStride())), beta, c.data(),
              static_cast<int>(std::max<Eigen::Index>(1, c.outerStride())));
}

void syrk_transposed(double alpha, const Eigen::Ref<const Eigen::MatrixXd>& a, double beta,
                     Eigen::Ref<Eigen::MatrixXd> c) {
  const int n = static_cast<int>(a.cols()), k = static_cast<int>(a.rows());
  if (c.rows() != n || c.cols() != n)
    throw DimensionMismatch(expected_got("syrk_transposed C", std::to_string(n) + "x" + std::to_string(n),
                                         std::to_string(c.rows()) + "x" + std::to_string(c.cols())));
  if (n == 0) return;
  cblas_dsyrk(CblasColMajor, CblasLower, CblasTrans, n, k, alpha, a.data(),
              static_cast<int>(std::max<Eigen::Index>(1, a.outerStride())), beta, c.data(),
              static_cast<int>(std::max<Eigen::Index>(1, c.outerStride())));
  c.template triangularView<Eigen::StrictlyUpper>() = c.transpose();
}

void syrk_transposed(float alpha, const Eigen::Ref<const Eigen::MatrixXf>& a, float beta,
                     Eigen::Ref<Eigen::MatrixXf> c) {
  const int n = static_cast<int>(a.cols()), k = static_cast<int>(a.rows());
  if (c.rows() != n || c.cols() != n)
    throw DimensionMismatch(expected_got("syrk_transposed C", std::to_string(n) + "x" + std::to_string(n),
                                         std::to_string(c.rows()) + "x" + std::to_string(c.cols())));
  if (n == 0) return;
  cblas_ssyrk(CblasColMajor, CblasLower, CblasTrans, n, k, alpha, a.data(),
              static_cast<int>(std::max<Eigen::Index>(1, a.outerStride())), beta, c.data(),
              static_cast<int>(std::max<Eigen::Index>(1, c.outerStride())));
  c.template triangularView<Eigen::StrictlyUpper>() = c.transpose();
}

Eigen::MatrixXf multiply(const Eigen::Ref<const Eigen::MatrixXf>& a, const Eigen::Ref<const Eigen::MatrixXf>& b,
                         bool ta, bool tb) {
  Eigen::MatrixXf c(ta ? a.cols() : a.rows(), tb ? b.rows() : b.cols());
  c.setZero();
  gemm(1.0f, a, ta, b, tb, 0.0f, c);
  return c;
}

Eigen::MatrixXd multiply(const Eigen::Ref<const Eigen::MatrixXd>& a, const Eigen::Ref<const Eigen::MatrixXd>& b,
                         bool ta, bool tb) {
  Eigen::MatrixXd c(ta ? a.cols() : a.rows(), tb ? b.rows() : b.cols());
  c.setZero();
  gemm(1.0, a, ta, b, tb, 0.0, c);
  return c;
}

void gemv(const Eigen::Ref<const Eigen::MatrixXf>& a, const Eigen::Ref<const Eigen::VectorXf>& x,
          Eigen::Ref<Eigen::VectorXf> y) noexcept {
  cblas_sgemv(CblasColMajor, CblasNoTrans, static_cast<int>(a.rows()), static_cast<int>(a.cols()), 1.0f, a.data(),
              static_cast<int>(std::max<Eigen::Index>(1, a.outerStride())), x.data(), 1, 0.0f, y.data(), 1);
}

void prefer_huge_pages(void* data, std::size_t bytes) noexcept {
#ifdef MADV_HUGEPAGE
  constexpr std::uintptr_t kHuge = std::uintptr_t(1) << 21;
  const auto begin = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t lo = (begin + kHuge - 1) & ~(kHuge - 1), hi = (begin + bytes) & ~(kHuge - 1);
  if (hi > lo) (void)madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
#else
  (void)data;
  (void)bytes;
#endif
}

}  // namespace srtc::linalg
