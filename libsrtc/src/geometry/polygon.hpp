#pragma once
// Convex polygons in the plane and their exact coverage of square pixels (private to geometry).
//
// Coverage of pixel (ix, iy) by a convex polygon P is area(P intersect pixel) / pixel_m^2, computed
// exactly by clipping the pixel square against the half-planes of P's edges (Sutherland-Hodgman).
#include <Eigen/Core>
#include <vector>

#include "srtc/geometry/grid.hpp"

namespace srtc::geometry::detail {

using Polygon = std::vector<Eigen::Vector2d>;  ///< Vertices, counter-clockwise.

/// Signed area (shoelace formula), positive for counter-clockwise vertices [m^2].
double polygon_area(const Polygon& poly);
/// Keeps the part of poly with n . x <= c (Sutherland-Hodgman step).
Polygon clip_halfplane(const Polygon& poly, const Eigen::Vector2d& n, double c);
/// Intersection of poly with the convex counter-clockwise polygon clip.
Polygon clip_convex(const Polygon& poly, const Polygon& clip);
/// Convex polygon with every edge moved inwards by d (d >= 0), by intersecting the offset edge lines.
Polygon inset_convex(const Polygon& poly, double d);
/// Half-strip from the origin along the unit direction (cos a, sin a), of full width width_m and
/// length length_m (a spider arm), as a counter-clockwise rectangle.
Polygon arm_rectangle(double angle_rad, double width_m, double length_m);
/// True when point q lies inside or on the convex counter-clockwise polygon.
bool contains(const Polygon& poly, const Eigen::Vector2d& q);

/// map(iy, ix) += weight * area(poly intersect pixel) / pixel_m^2 for every pixel of grid.
void add_coverage(const Polygon& poly, const SquareGrid& grid, double weight, Map& map);

}  // namespace srtc::geometry::detail
