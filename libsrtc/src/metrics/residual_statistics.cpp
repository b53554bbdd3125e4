// Per-frame residual statistics (formulas in residual_statistics.hpp).
#include "srtc/metrics/residual_statistics.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"

namespace srtc::metrics {

double wavefront_strehl(double variance_m2, double wavelength_m) noexcept {
  const double phase = 2.0 * units::kPi / wavelength_m;
  return std::exp(-phase * phase * variance_m2);
}

ResidualStatisticsModel::ResidualStatisticsModel(const geometry::SquareGrid& grid, const geometry::Map& weight)
    : w_(weight) {
  const int n = grid.n;
  if (weight.rows() != n || weight.cols() != n)
    throw DimensionMismatch(expected_got("ResidualStatisticsModel weight", std::to_string(n) + "x" + std::to_string(n),
                                         std::to_string(weight.rows()) + "x" + std::to_string(weight.cols()),
                                         "sample the pupil on the grid of the residuals"));
  sw_ = w_.sum();
  if (!(sw_ > 0.0))
    throw InvalidArgument(expected_got("ResidualStatisticsModel weight", "a pupil with some transmission", "zero everywhere"));
  x_.resize(n, n);
  y_.resize(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      x_(iy, ix) = grid.x_m(ix);
      y_(iy, ix) = grid.y_m(iy);
    }
  const auto& w = w_;
  Eigen::Matrix3d m;
  m << w.sum(), (w * x_).sum(), (w * y_).sum(), (w * x_).sum(), (w * x_ * x_).sum(), (w * x_ * y_).sum(),
      (w * y_).sum(), (w * x_ * y_).sum(), (w * y_ * y_).sum();
  plane_inverse_ = m.inverse();
}

double ResidualStatisticsModel::rms(const geometry::Map& q) const noexcept {
  if (q.rows() != w_.rows() || q.cols() != w_.cols()) return std::numeric_limits<double>::quiet_NaN();
  const double mean = (w_ * q).sum() / sw_;
  return std::sqrt(std::max(0.0, (w_ * (q - mean).square()).sum() / sw_));
}

ResidualStatistics ResidualStatisticsModel::compute(const geometry::Map& q) const noexcept {
  ResidualStatistics s;
  if (q.rows() != w_.rows() || q.cols() != w_.cols()) {
    s.piston_m = s.variance_m2 = s.rms_m = s.tip_rad = s.tilt_rad = s.plane_c_m = std::numeric_limits<double>::quiet_NaN();
    return s;
  }
  const double wq = (w_ * q).sum();
  s.piston_m = wq / sw_;
  s.variance_m2 = std::max(0.0, (w_ * (q - s.piston_m).square()).sum() / sw_);
  s.rms_m = std::sqrt(s.variance_m2);
  const Eigen::Vector3d b(wq, (w_ * x_ * q).sum(), (w_ * y_ * q).sum());
  const Eigen::Vector3d c = plane_inverse_ * b;
  s.plane_c_m = c[0];
  s.tip_rad = c[1];
  s.tilt_rad = c[2];
  return s;
}

}  // namespace srtc::metrics
