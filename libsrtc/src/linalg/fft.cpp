// 2-D complex FFTs through FFTW (see linalg/fft.hpp).
//
// FFTW's planner is not thread safe (only fftw_execute is): every plan creation and destruction
// in srtc goes through planner_mutex(). Plans are made on a scratch buffer of the same alignment
// as the buffers they later run on, so that FFTW_MEASURE never overwrites the caller's data.
#include "srtc/linalg/fft.hpp"

#include <fftw3.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <string>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

/// Alignment of srtc FFT buffers: one AVX-512 register / cache line.
constexpr std::size_t kAlignment = 64;

std::mutex& planner_mutex() {
  static std::mutex m;
  return m;
}

/// fftw(f)_init_threads once per process (call with planner_mutex held).
void init_threads_locked() {
  static bool done = false;
  if (done) return;
  if (fftwf_init_threads() == 0 || fftw_init_threads() == 0)
    throw NumericalError("FFTW: fftw_init_threads failed (expected a threaded FFTW build)");
  done = true;
}

int resolve_threads(int n_threads) {
  if (n_threads > 0) return n_threads;
  const long n = sysconf(_SC_NPROCESSORS_ONLN);
  return n > 0 ? static_cast<int>(n) : 1;
}

/// SRTC_FFT_PLANNING=estimate makes every plan FFTW_ESTIMATE: the plan, hence the rounding of
/// every transform, no longer depends on timings, so two runs are bit-for-bit equal (slower FFTs).
bool estimate_forced() {
  static const bool forced = [] {
    const char* v = std::getenv("SRTC_FFT_PLANNING");
    if (!v || !*v) return false;
    const std::string s(v);
    if (s == "estimate") return true;
    if (s == "measure") return false;
    throw InvalidArgument(expected_got("environment variable SRTC_FFT_PLANNING", "estimate or measure", "'" + s + "'"));
  }();
  return forced;
}

unsigned planner_flags(FftPlanning planning) {
  return planning == FftPlanning::kMeasure && !estimate_forced() ? FFTW_MEASURE : FFTW_ESTIMATE;
}

void check_size(int n, int batch) {
  if (n < 1) throw InvalidArgument(expected_got("FFT size n", ">= 1", std::to_string(n)));
  if (batch < 1) throw InvalidArgument(expected_got("FFT batch", ">= 1", std::to_string(batch)));
}

}  // namespace

struct Fft2f::Impl {
  fftwf_plan plan = nullptr;
  ~Impl() {
    std::lock_guard<std::mutex> lock(planner_mutex());
    if (plan) fftwf_destroy_plan(plan);
  }
};

Fft2f::Fft2f(int n, int batch, FftDirection direction, FftPlanning planning, int n_threads)
    : impl_(std::make_unique<Impl>()), n_(n), batch_(batch) {
  check_size(n, batch);
  const std::size_t count = static_cast<std::size_t>(n) * n * batch;
  std::complex<float>* scratch = allocate(count);
  {
    std::lock_guard<std::mutex> lock(planner_mutex());
    init_threads_locked();
    fftwf_plan_with_nthreads(resolve_threads(n_threads));
    const int dims[2] = {n, n};
    const int dist = n * n;  // one n x n array after the other
    auto* p = reinterpret_cast<fftwf_complex*>(scratch);
    impl_->plan = fftwf_plan_many_dft(2, dims, batch, p, nullptr, 1, dist, p, nullptr, 1, dist,
                                      direction == FftDirection::kForward ? FFTW_FORWARD : FFTW_BACKWARD,
                                      planner_flags(planning));
  }
  release(scratch);
  if (!impl_->plan)
    throw NumericalError(expected_got("fftwf_plan_many_dft", "a plan", "null", "n = " + std::to_string(n)));
}

Fft2f::~Fft2f() = default;
Fft2f::Fft2f(Fft2f&&) noexcept = default;
Fft2f& Fft2f::operator=(Fft2f&&) noexcept = default;

void Fft2f::execute(std::complex<float>* data) const noexcept {
  auto* p = reinterpret_cast<fftwf_complex*>(data);
  fftwf_execute_dft(impl_->plan, p, p);
}

std::complex<float>* Fft2f::allocate(std::size_t count) {
  const std::size_t bytes = ((count * sizeof(std::complex<float>) + kAlignment - 1) / kAlignment) * kAlignment;
  void* p = std::aligned_alloc(kAlignment, bytes == 0 ? kAlignment : bytes);
  if (!p) throw std::bad_alloc();
  std::memset(p, 0, bytes);
  return static_cast<std::complex<float>*>(p);
}

void Fft2f::release(std::complex<float>* p) noexcept { std::free(p); }

struct Fft2d::Impl {
  fftw_plan plan = nullptr;
  ~Impl() {
    std::lock_guard<std::mutex> lock(planner_mutex());
    if (plan) fftw_destroy_plan(plan);
  }
};

Fft2d::Fft2d(int n, FftDirection direction, FftPlanning planning, int n_threads)
    : impl_(std::make_unique<Impl>()), n_(n) {
  check_size(n, 1);
  // Eigen arrays are not guaranteed to share one alignment: plan FFTW_UNALIGNED so that the plan
  // runs on any array (the cost is small for 2-D transforms).
  Eigen::ArrayXXcd scratch(n, n);
  {
    std::lock_guard<std::mutex> lock(planner_mutex());
    init_threads_locked();
    fftw_plan_with_nthreads(resolve_threads(n_threads));
    auto* p = reinterpret_cast<fftw_complex*>(scratch.data());
    impl_->plan = fftw_plan_dft_2d(n, n, p, p, direction == FftDirection::kForward ? FFTW_FORWARD : FFTW_BACKWARD,
                                   planner_flags(planning) | FFTW_UNALIGNED);
  }
  if (!impl_->plan)
    throw NumericalError(expected_got("fftw_plan_dft_2d", "a plan", "null", "n = " + std::to_string(n)));
}

Fft2d::~Fft2d() = default;
Fft2d::Fft2d(Fft2d&&) noexcept = default;
Fft2d& Fft2d::operator=(Fft2d&&) noexcept = default;

void Fft2d::execute(Eigen::ArrayXXcd& data) const {
  if (data.rows() != n_ || data.cols() != n_)
    throw DimensionMismatch(expected_got("Fft2d::execute data", std::to_string(n_) + "x" + std::to_string(n_),
                                         std::to_string(data.rows()) + "x" + std::to_string(data.cols())));
  auto* p = reinterpret_cast<fftw_complex*>(data.data());
  fftw_execute_dft(impl_->plan, p, p);
}

}  // namespace srtc::linalg
