#include "srtc/geometry/misregistration.hpp"

#include <cmath>
#include <numbers>

namespace srtc::geometry {

void Misregistration::validate(Problems& problems, const std::string& path) const {
  check_greater(problems, join_path(path, "magnification_x"), magnification_x, 0.0);
  check_greater(problems, join_path(path, "magnification_y"), magnification_y, 0.0);
}

Eigen::Vector2d Misregistration::apply(const Eigen::Vector2d& p) const {
  // p' = shift + R(rotation) diag(mag_x, mag_y) p: magnify, then rotate, then shift.
  const double a = rotation_deg * std::numbers::pi / 180.0;
  const double c = std::cos(a), s = std::sin(a);
  const double mx = magnification_x * p.x(), my = magnification_y * p.y();
  return {shift_x_m + c * mx - s * my, shift_y_m + s * mx + c * my};
}

Eigen::Vector2d Misregistration::invert(const Eigen::Vector2d& q) const {
  const double a = rotation_deg * std::numbers::pi / 180.0;
  const double c = std::cos(a), s = std::sin(a);
  const double dx = q.x() - shift_x_m, dy = q.y() - shift_y_m;
  return {(c * dx + s * dy) / magnification_x, (-s * dx + c * dy) / magnification_y};
}

}  // namespace srtc::geometry
