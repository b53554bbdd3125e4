#pragma once
// 2-D complex FFTs through FFTW (hidden behind this header): planned once (FFTW_MEASURE by
// default), threaded, in place, on batches of contiguous n x n arrays. Unnormalised: a forward
// then backward transform multiplies by n^2. FFTW_MEASURE picks the plan by timing, so two runs
// may round differently (a closed loop then drifts apart at the 1e-3 level); the environment
// variable SRTC_FFT_PLANNING=estimate forces FFTW_ESTIMATE everywhere for bit-reproducible runs.
#include <Eigen/Core>
#include <complex>
#include <memory>
#include <vector>

namespace srtc::linalg {

enum class FftDirection { kForward, kBackward };
enum class FftPlanning { kEstimate, kMeasure };
/// Whether execute() may allocate. FFTW's buffered algorithms (which it often picks for the
/// strided dimension of a 2-D transform) malloc a scratch buffer inside every execution;
/// kNone plans without them (FFTW_NO_BUFFERING), so that execute() allocates nothing on the
/// calling thread (real-time paths: the closed loop's PWFS frame). The unbuffered plan is
/// searched with FFTW_PATIENT when planning is kMeasure (FFTW_MEASURE alone finds slow
/// unbuffered plans: 1.3 instead of 0.84 ms for 384^2 on 2 threads of the development VM, the
/// buffered plan 0.75 ms; libsrtc/doc/performance.md).
enum class FftAllocation { kAllowed, kNone };

/// Single precision, n x n, `batch` arrays stored one after the other (column-major each).
class Fft2f {
 public:
  Fft2f(int n, int batch = 1, FftDirection direction = FftDirection::kForward,
        FftPlanning planning = FftPlanning::kMeasure, int n_threads = 0,
        FftAllocation allocation = FftAllocation::kAllowed);
  ~Fft2f();
  Fft2f(Fft2f&&) noexcept;
  Fft2f& operator=(Fft2f&&) noexcept;
  int n() const { return n_; }
  int batch() const { return batch_; }
  /// Transforms data in place; data must hold n*n*batch values, 64-byte aligned (use buffer()).
  /// Thread safe (FFTW's new-array execute): one plan may run on several buffers at once.
  /// Allocation-free on the calling thread with FftAllocation::kNone (FFTW's worker threads,
  /// with n_threads > 1, may still start a worker when its pool is busy).
  void execute(std::complex<float>* data) const noexcept;
  /// A buffer of the right size and alignment, zero-filled.
  static std::complex<float>* allocate(std::size_t count);
  static void release(std::complex<float>* p) noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int n_ = 0, batch_ = 1;
};

/// Double precision, n x n, in place on an Eigen array (column-major).
class Fft2d {
 public:
  Fft2d(int n, FftDirection direction = FftDirection::kForward, FftPlanning planning = FftPlanning::kEstimate,
        int n_threads = 0);
  ~Fft2d();
  Fft2d(Fft2d&&) noexcept;
  Fft2d& operator=(Fft2d&&) noexcept;
  int n() const { return n_; }
  void execute(Eigen::ArrayXXcd& data) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int n_ = 0;
};

/// One-off 1-D complex transform of data in place (double, FFTW_ESTIMATE, one thread; for set-up
/// code, not the real-time path): forward X_j = sum_k x_k exp(-2 pi i j k / n), backward with
/// exp(+2 pi i j k / n); no normalisation. InvalidArgument for an empty vector.
void fft1d(std::vector<std::complex<double>>& data, FftDirection direction);

/// Forward 2-D transform of a zero-padded n x n array (column-major) whose non-zero entries all
/// lie in the columns [first_col, first_col + n_cols) (a pupil embedded in a larger PSF array):
///   E(u, v) = sum_y sum_x e(y, x) exp(-2 pi i (u y + v x) / n)
/// computed as n_cols 1-D transforms of the non-zero columns (along y), then n 1-D transforms
/// of the rows (along x): (n_cols + n) / (2 n) of the full row-column work, the same transform
/// up to round-off. The object owns its buffer (64-byte aligned, the layout the plans were made
/// on): zero() it, fill the block of data(), execute() (in place; the whole array is overwritten,
/// so zero() again before the next fill). Planned once: FFTW_MEASURE unless planning is kEstimate
/// or SRTC_FFT_PLANNING=estimate. T = float or double.
template <class T>
class PaddedFft2 {
 public:
  /// allocation kNone: FFTW_NO_BUFFERING on both passes (execute() then allocates nothing on
  /// the calling thread; no patient search: the unbuffered 1-D passes are the natural ones).
  PaddedFft2(int n, int first_col, int n_cols, FftPlanning planning = FftPlanning::kMeasure, int n_threads = 1,
             FftAllocation allocation = FftAllocation::kAllowed);
  ~PaddedFft2();
  PaddedFft2(PaddedFft2&&) noexcept;
  PaddedFft2& operator=(PaddedFft2&&) noexcept;
  int n() const { return n_; }
  std::complex<T>* data() { return data_; }
  const std::complex<T>* data() const { return data_; }
  void zero() noexcept;
  void execute() noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::complex<T>* data_ = nullptr;
  int n_ = 0;
};
extern template class PaddedFft2<float>;
extern template class PaddedFft2<double>;

/// Swaps quadrants so that the zero frequency moves to the centre (n even) or back.
template <class Derived>
void fftshift_in_place(Eigen::DenseBase<Derived>& a) {
  const Eigen::Index r = a.rows(), c = a.cols();
  auto copy = a.eval();
  for (Eigen::Index j = 0; j < c; ++j)
    for (Eigen::Index i = 0; i < r; ++i) a((i + r / 2) % r, (j + c / 2) % c) = copy(i, j);
}

}  // namespace srtc::linalg
