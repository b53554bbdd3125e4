#pragma once
// Mis-registration of M4 relative to the PWFS / virtual-DM grid (DESIGN.md section 1).
//
// Applied to M4 actuator positions p already expressed in the PWFS frame (after the telescope
// pupil rotation), in this order: magnify, rotate, shift:
//   p' = [shift_x_m, shift_y_m] + R(rotation_deg) * diag(magnification_x, magnification_y) * p
#include <Eigen/Core>
#include <string>

#include "srtc/core/problems.hpp"

namespace srtc::geometry {

struct Misregistration {
  double shift_x_m = 0.0;       ///< Shift along the PWFS x axis, metres in the pupil (M1) plane.
  double shift_y_m = 0.0;       ///< Shift along the PWFS y axis [m].
  double rotation_deg = 0.0;    ///< Counter-clockwise rotation of M4 about the pupil centre [deg].
  double magnification_x = 1.0; ///< Anamorphic magnification along x (1 = none).
  double magnification_y = 1.0; ///< Anamorphic magnification along y (1 = none).

  template <class V>
  void visit_fields(V& v) {
    v.field("shift_x_m", shift_x_m, "M4 shift along x relative to the PWFS grid [m on M1].");
    v.field("shift_y_m", shift_y_m, "M4 shift along y relative to the PWFS grid [m on M1].");
    v.field("rotation_deg", rotation_deg, "M4 rotation relative to the PWFS grid, counter-clockwise [deg].");
    v.field("magnification_x", magnification_x, "M4 magnification along x (1 = nominal).");
    v.field("magnification_y", magnification_y, "M4 magnification along y (1 = nominal).");
  }
  void validate(Problems& problems, const std::string& path) const;

  /// p' = shift + R(rotation) diag(mag) p, for a point p in metres.
  Eigen::Vector2d apply(const Eigen::Vector2d& p) const;
  /// The inverse map: p = diag(mag)^-1 R(-rotation) (q - shift).
  Eigen::Vector2d invert(const Eigen::Vector2d& q) const;
  bool is_identity() const {
    return shift_x_m == 0 && shift_y_m == 0 && rotation_deg == 0 && magnification_x == 1 && magnification_y == 1;
  }
};

}  // namespace srtc::geometry
