#pragma once
// 2-D complex FFTs through FFTW (hidden behind this header): planned once (FFTW_MEASURE by
// default), threaded, in place, on batches of contiguous n x n arrays. Unnormalised: a forward
// then backward transform multiplies by n^2. FFTW_MEASURE picks the plan by timing, so two runs
// may round differently (a closed loop then drifts apart at the 1e-3 level); the environment
// variable SRTC_FFT_PLANNING=estimate forces FFTW_ESTIMATE everywhere for bit-reproducible runs.
#include <Eigen/Core>
#include <complex>
#include <memory>

namespace srtc::linalg {

enum class FftDirection { kForward, kBackward };
enum class FftPlanning { kEstimate, kMeasure };

/// Single precision, n x n, `batch` arrays stored one after the other (column-major each).
class Fft2f {
 public:
  Fft2f(int n, int batch = 1, FftDirection direction = FftDirection::kForward,
        FftPlanning planning = FftPlanning::kMeasure, int n_threads = 0);
  ~Fft2f();
  Fft2f(Fft2f&&) noexcept;
  Fft2f& operator=(Fft2f&&) noexcept;
  int n() const { return n_; }
  int batch() const { return batch_; }
  /// Transforms data in place; data must hold n*n*batch values, 64-byte aligned (use buffer()).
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

/// Swaps quadrants so that the zero frequency moves to the centre (n even) or back.
template <class Derived>
void fftshift_in_place(Eigen::DenseBase<Derived>& a) {
  const Eigen::Index r = a.rows(), c = a.cols();
  auto copy = a.eval();
  for (Eigen::Index j = 0; j < c; ++j)
    for (Eigen::Index i = 0; i < r; ++i) a((i + r / 2) % r, (j + c / 2) % c) = copy(i, j);
}

}  // namespace srtc::linalg
