// 2-D complex FFTs through FFTW (see linalg/fft.hpp).
//
// FFTW's planner is not thread safe (only fftw_execute is): every plan creation and destruction
// in srtc goes through planner_mutex(). Plans are made on a scratch buffer of the same alignment
// as the buffers they later run on, so that FFTW_MEASURE never overwrites the caller's data.
#include "srtc/linalg/fft.hpp"

#include <fftw3.h>

#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/threads.hpp"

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

/// The flags of a plan whose execution must not allocate (FftAllocation::kNone): no buffered
/// solvers, and a patient search among the others when measuring.
unsigned planner_flags(FftPlanning planning, FftAllocation allocation) {
  const unsigned flags = planner_flags(planning);
  if (allocation == FftAllocation::kAllowed) return flags;
  return (flags == FFTW_MEASURE ? FFTW_PATIENT : flags) | FFTW_NO_BUFFERING;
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

Fft2f::Fft2f(int n, int batch, FftDirection direction, FftPlanning planning, int n_threads, FftAllocation allocation)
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
                                      planner_flags(planning, allocation));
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

void fft1d(std::vector<std::complex<double>>& data, FftDirection direction) {
  if (data.empty()) throw InvalidArgument("fft1d: an empty vector");
  auto* p = reinterpret_cast<fftw_complex*>(data.data());
  fftw_plan plan = nullptr;
  {
    std::lock_guard<std::mutex> lock(planner_mutex());
    init_threads_locked();
    fftw_plan_with_nthreads(1);
    // FFTW_ESTIMATE does not touch the data while planning.
    plan = fftw_plan_dft_1d(static_cast<int>(data.size()), p, p,
                            direction == FftDirection::kForward ? FFTW_FORWARD : FFTW_BACKWARD, FFTW_ESTIMATE);
  }
  if (!plan)
    throw NumericalError(expected_got("fftw_plan_dft_1d", "a plan", "null", "n = " + std::to_string(data.size())));
  fftw_execute(plan);
  std::lock_guard<std::mutex> lock(planner_mutex());
  fftw_destroy_plan(plan);
}

}  // namespace srtc::linalg

namespace srtc::linalg {
namespace {
template <class T>
struct Fftw;
template <>
struct Fftw<float> {
  using plan = fftwf_plan;
  using cplx = fftwf_complex;
  static plan many(int n, int howmany, cplx* p, int stride, int dist, unsigned flags) {
    return fftwf_plan_many_dft(1, &n, howmany, p, nullptr, stride, dist, p, nullptr, stride, dist, FFTW_FORWARD, flags);
  }
  static void execute(plan pl, cplx* p) { fftwf_execute_dft(pl, p, p); }
  static void destroy(plan pl) { fftwf_destroy_plan(pl); }
  static void threads(int n) { fftwf_plan_with_nthreads(n); }
};
template <>
struct Fftw<double> {
  using plan = fftw_plan;
  using cplx = fftw_complex;
  static plan many(int n, int howmany, cplx* p, int stride, int dist, unsigned flags) {
    return fftw_plan_many_dft(1, &n, howmany, p, nullptr, stride, dist, p, nullptr, stride, dist, FFTW_FORWARD, flags);
  }
  static void execute(plan pl, cplx* p) { fftw_execute_dft(pl, p, p); }
  static void destroy(plan pl) { fftw_destroy_plan(pl); }
  static void threads(int n) { fftw_plan_with_nthreads(n); }
};
}  // namespace

template <class T>
struct PaddedFft2<T>::Impl {
  typename Fftw<T>::plan columns = nullptr, rows = nullptr;
  std::complex<T>* buffer = nullptr;
  std::size_t count = 0;
  std::complex<T>* block = nullptr;  // first non-zero column
  ~Impl() {
    {
      std::lock_guard<std::mutex> lock(planner_mutex());
      if (columns) Fftw<T>::destroy(columns);
      if (rows) Fftw<T>::destroy(rows);
    }
    std::free(buffer);
  }
};

template <class T>
PaddedFft2<T>::PaddedFft2(int n, int first_col, int n_cols, FftPlanning planning, int n_threads, FftAllocation allocation)
    : impl_(std::make_unique<Impl>()), n_(n) {
  check_size(n, 1);
  if (first_col < 0 || n_cols < 1 || first_col + n_cols > n)
    throw InvalidArgument(expected_got("PaddedFft2 column block", "0 <= first_col, 1 <= n_cols, first_col + n_cols <= n = " + std::to_string(n),
                                       "first_col = " + std::to_string(first_col) + ", n_cols = " + std::to_string(n_cols)));
  auto& m = *impl_;
  m.count = static_cast<std::size_t>(n) * n;
  const std::size_t bytes = ((m.count * sizeof(std::complex<T>) + kAlignment - 1) / kAlignment) * kAlignment;
  m.buffer = static_cast<std::complex<T>*>(std::aligned_alloc(kAlignment, bytes));
  if (!m.buffer) throw std::bad_alloc();
  data_ = m.buffer;
  m.block = m.buffer + static_cast<std::size_t>(first_col) * n;
  {
    std::lock_guard<std::mutex> lock(planner_mutex());
    init_threads_locked();
    Fftw<T>::threads(resolve_threads(n_threads));
    const unsigned flags = planner_flags(planning) | (allocation == FftAllocation::kNone ? FFTW_NO_BUFFERING : 0u);
    // Pass 1: the block's columns (contiguous, one after the other); pass 2: every row
    // (stride n, rows one element apart). Planned on the buffer itself (MEASURE overwrites it).
    m.columns = Fftw<T>::many(n, n_cols, reinterpret_cast<typename Fftw<T>::cplx*>(m.block), 1, n, flags);
    m.rows = Fftw<T>::many(n, n, reinterpret_cast<typename Fftw<T>::cplx*>(m.buffer), n, 1, flags);
  }
  if (!m.columns || !m.rows)
    throw NumericalError(expected_got("fftw(f)_plan_many_dft (PaddedFft2)", "two plans", "null", "n = " + std::to_string(n)));
  zero();
}

template <class T>
PaddedFft2<T>::~PaddedFft2() = default;
template <class T>
PaddedFft2<T>::PaddedFft2(PaddedFft2&&) noexcept = default;
template <class T>
PaddedFft2<T>& PaddedFft2<T>::operator=(PaddedFft2&&) noexcept = default;

template <class T>
void PaddedFft2<T>::zero() noexcept {
  std::memset(static_cast<void*>(impl_->buffer), 0, impl_->count * sizeof(std::complex<T>));
}

template <class T>
void PaddedFft2<T>::execute() noexcept {
  Fftw<T>::execute(impl_->columns, reinterpret_cast<typename Fftw<T>::cplx*>(impl_->block));
  Fftw<T>::execute(impl_->rows, reinterpret_cast<typename Fftw<T>::cplx*>(impl_->buffer));
}

template class PaddedFft2<float>;
template class PaddedFft2<double>;

}  // namespace srtc::linalg
