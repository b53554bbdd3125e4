#pragma once
// Von Karman phase screens of unbounded length ("infinite" screens, Assemat et al. 2006, Opt.
// Express 14, 988): the screen is a strip of `width` columns; new rows are drawn from the
// Gaussian distribution of a row conditioned on a stencil of earlier rows,
//
//   x = A z + B g,   A = C_xz C_zz^-1,   B B^T = C_xx - C_xz C_zz^-1 C_zx,   g ~ N(0, I),
//
// with C the von Karman phase covariance (von_karman.hpp) between the points. The stencil holds
// the last `full_rows` rows entirely and, further back, rows at offsets full_rows * 2^k sampled
// every 2^k columns (plus the last column) up to `max_depth_px`, so the large scales (up to L0)
// are conditioned too. The strip never wraps around: there is no periodicity. The first rows
// come from an FFT screen (period >= 1.5 x the strip width and >= its length) with 3 levels of
// subharmonics (Lane et al. 1992) so that the strip starts with von Karman statistics.
// Phases are radians at the wavelength of r0. Derivation: libsrtc/doc/atmosphere.md.
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <random>
#include <vector>

namespace srtc::atmos {

/// The conditional model A, B of one strip geometry, for r0 = 1 m (covariances scale as
/// r0^(-5/3): A does not depend on r0, B scales as r0^(-5/6)). Shared by every layer with the
/// same width, pixel and L0. Set-up cost O(n_stencil^3).
class ScreenExtension {
 public:
  struct Point {
    int row_offset;  ///< >= 1: rows back from the new row.
    int col;
  };
  ScreenExtension(int width_px, double pixel_m, double L0_m, int full_rows = 2, int max_depth_px = 64);

  int width() const { return width_; }
  double pixel_m() const { return pixel_m_; }
  double L0_m() const { return L0_m_; }
  /// Largest row offset of the stencil (rows of history a screen must keep).
  int depth() const { return depth_; }
  const std::vector<Point>& stencil() const { return stencil_; }
  const Eigen::MatrixXd& a() const { return a_; }  ///< width x n_stencil
  const Eigen::MatrixXd& b() const { return b_; }  ///< width x width, lower triangular (r0 = 1 m) [rad]

 private:
  int width_;
  double pixel_m_, L0_m_;
  int depth_ = 0;
  std::vector<Point> stencil_;
  Eigen::MatrixXd a_, b_;
};

/// One strip screen: a ring buffer of `n_rows` rows of `width` columns; row k sits at u = k pixel
/// (u along the strip), column j at w = (j - (width-1)/2) pixel. Rows are added at the low end
/// (k_min - 1), overwriting the highest row. Allocation-free after construction.
class InfinitePhaseScreen {
 public:
  /// n_rows >= model->depth() + 1. The rows k = 0 .. n_rows-1 are filled at construction.
  InfinitePhaseScreen(std::shared_ptr<const ScreenExtension> model, int n_rows, double r0_m, std::uint64_t seed);

  int width() const { return model_->width(); }
  int n_rows() const { return n_rows_; }
  double r0_m() const { return r0_m_; }
  /// Lowest row index held (rows first_row() .. first_row() + n_rows() - 1 are valid).
  long first_row() const { return k_min_; }
  /// Draws row first_row() - 1 given the stencil. noexcept, no allocation.
  void add_row() noexcept;
  /// Phase [rad] of row k (first_row() <= k < first_row() + n_rows()), column j.
  double operator()(long k, int j) const noexcept { return buf_(j, slot(k)); }
  /// Pointer to the `width` contiguous values of row k.
  const double* row(long k) const noexcept { return buf_.col(slot(k)).data(); }

 private:
  Eigen::Index slot(long k) const noexcept {
    const long m = k % n_rows_;
    return static_cast<Eigen::Index>(m < 0 ? m + n_rows_ : m);
  }
  std::shared_ptr<const ScreenExtension> model_;
  int n_rows_;
  double r0_m_, scale_;
  long k_min_ = 0;
  Eigen::ArrayXXd buf_;  // width x n_rows
  Eigen::VectorXd z_, g_, x_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_;
};

/// A periodic FFT von Karman screen of n x n pixels with `subharmonic_levels` levels of
/// subharmonics added (the low-frequency compensation); both the real and imaginary parts of
/// the complex screen are returned (two independent screens) [rad at r0's wavelength].
void fft_phase_screen_pair(int n, double pixel_m, double r0_m, double L0_m, int subharmonic_levels,
                           std::mt19937_64& rng, Eigen::ArrayXXd& screen_a, Eigen::ArrayXXd& screen_b);

}  // namespace srtc::atmos
