#pragma once
// Per-frame statistics of a residual OPD map q over a pupil with transmission weights w (n x n),
// computed once per frame by the closed loop and shared by everything that reports them (the
// validation's time series, the metrics accumulator, the warm-up divergence check):
//   piston      p     = sum(w q) / sum(w)                                      [m]
//   variance    s^2   = max(0, sum(w (q - p)^2) / sum(w))    (piston removed)  [m^2]
//   rms         s     = sqrt(s^2)                                               [m]
//   plane       (c, t_x, t_y) = N^-1 (sum w q, sum w x q, sum w y q),
//               N = [sum w, sum w x, sum w y; sum w x, sum w x^2, sum w x y; sum w y, sum w x y, sum w y^2]
//               the weighted least-squares plane q ~ c + t_x x + t_y y (x, y the pixel centres
//               of the grid [m]); t_x, t_y [m/m] are the tip and tilt angles of the wavefront [rad].
// The Strehl of the Marechal approximation at a wavelength L is exp(-(2 pi / L)^2 s^2)
// (wavefront_strehl()), one exp per frame and wavelength from the shared variance.
// compute() is noexcept and allocation-free (real-time safe); the sums are Eigen's reductions
// over the whole map in one fixed order, so two calls on the same map give the same bits.
#include <Eigen/Core>

#include "srtc/geometry/grid.hpp"

namespace srtc::metrics {

struct ResidualStatistics {
  double piston_m = 0.0;
  double variance_m2 = 0.0;
  double rms_m = 0.0;
  double tip_rad = 0.0;   ///< t_x: slope of the plane along x.
  double tilt_rad = 0.0;  ///< t_y: slope along y.
  double plane_c_m = 0.0; ///< c: the plane's value at x = y = 0 [m].
};

/// Exp(-(2 pi / wavelength)^2 variance): the wavefront (Marechal) Strehl of a residual.
double wavefront_strehl(double variance_m2, double wavelength_m) noexcept;

/// The fixed part (weights, coordinates, the plane's normal matrix inverse) of the statistics of
/// one pupil; immutable after construction, so one instance may serve several threads.
class ResidualStatisticsModel {
 public:
  ResidualStatisticsModel() = default;
  /// weight: the pupil transmission (n x n, >= 0) on `grid`. Throws DimensionMismatch when the
  /// sizes differ, InvalidArgument when every weight is zero.
  ResidualStatisticsModel(const geometry::SquareGrid& grid, const geometry::Map& weight);

  /// The statistics of q (n x n) [m]. Real-time safe: noexcept, no allocation. A map of another
  /// size gives NaN everywhere (sizes are checked at set-up, not per frame).
  ResidualStatistics compute(const geometry::Map& q) const noexcept;
  /// Only the piston-removed rms sqrt(max(0, sum(w (q - p)^2) / sum(w))) [m] (no plane fit).
  double rms(const geometry::Map& q) const noexcept;

  const geometry::Map& weight() const { return w_; }
  double weight_sum() const { return sw_; }

 private:
  geometry::Map w_, x_, y_;
  double sw_ = 0.0;
  Eigen::Matrix3d plane_inverse_ = Eigen::Matrix3d::Zero();
};

}  // namespace srtc::metrics
