#include "polygon.hpp"

#include <algorithm>
#include <cmath>

namespace srtc::geometry::detail {

double polygon_area(const Polygon& poly) {
  double twice = 0.0;
  const std::size_t n = poly.size();
  for (std::size_t i = 0; i < n; ++i) {
    const auto& a = poly[i];
    const auto& b = poly[(i + 1) % n];
    twice += a.x() * b.y() - b.x() * a.y();
  }
  return 0.5 * twice;
}

Polygon clip_halfplane(const Polygon& poly, const Eigen::Vector2d& n, double c) {
  Polygon out;
  const std::size_t m = poly.size();
  if (m == 0) return out;
  out.reserve(m + 2);
  for (std::size_t i = 0; i < m; ++i) {
    const Eigen::Vector2d& a = poly[i];
    const Eigen::Vector2d& b = poly[(i + 1) % m];
    const double da = n.dot(a) - c;  // <= 0 inside
    const double db = n.dot(b) - c;
    if (da <= 0) out.push_back(a);
    if ((da < 0 && db > 0) || (da > 0 && db < 0)) out.push_back(a + (b - a) * (da / (da - db)));
  }
  return out;
}

namespace {
// Outward normal and offset of edge a->b of a counter-clockwise polygon: inside is n.x <= c.
inline void edge_halfplane(const Eigen::Vector2d& a, const Eigen::Vector2d& b, Eigen::Vector2d& n, double& c) {
  const Eigen::Vector2d e = b - a;
  n = Eigen::Vector2d(e.y(), -e.x());
  c = n.dot(a);
}
}  // namespace

Polygon clip_convex(const Polygon& poly, const Polygon& clip) {
  Polygon out = poly;
  const std::size_t m = clip.size();
  for (std::size_t i = 0; i < m && !out.empty(); ++i) {
    Eigen::Vector2d n;
    double c;
    edge_halfplane(clip[i], clip[(i + 1) % m], n, c);
    out = clip_halfplane(out, n, c);
  }
  return out;
}

Polygon inset_convex(const Polygon& poly, double d) {
  const std::size_t m = poly.size();
  if (d == 0.0) return poly;
  // Offset line of edge i: u_i . x = c_i - d, u_i the outward unit normal.
  std::vector<Eigen::Vector2d> u(m);
  std::vector<double> c(m);
  for (std::size_t i = 0; i < m; ++i) {
    Eigen::Vector2d n;
    double ci;
    edge_halfplane(poly[i], poly[(i + 1) % m], n, ci);
    const double len = n.norm();
    u[i] = n / len;
    c[i] = ci / len - d;
  }
  // Vertex i is the intersection of edges i-1 and i.
  Polygon out(m);
  for (std::size_t i = 0; i < m; ++i) {
    const std::size_t j = (i + m - 1) % m;
    // Solve [u_j^T; u_i^T] x = [c_j; c_i] by Cramer's rule.
    const double det = u[j].x() * u[i].y() - u[j].y() * u[i].x();
    out[i] = Eigen::Vector2d((c[j] * u[i].y() - u[j].y() * c[i]) / det, (u[j].x() * c[i] - c[j] * u[i].x()) / det);
  }
  return out;
}

Polygon arm_rectangle(double angle_rad, double width_m, double length_m) {
  const Eigen::Vector2d u(std::cos(angle_rad), std::sin(angle_rad));
  const Eigen::Vector2d v(-u.y(), u.x());
  const double h = 0.5 * width_m;
  return {-h * v, length_m * u - h * v, length_m * u + h * v, h * v};
}

bool contains(const Polygon& poly, const Eigen::Vector2d& q) {
  const std::size_t m = poly.size();
  for (std::size_t i = 0; i < m; ++i) {
    Eigen::Vector2d n;
    double c;
    edge_halfplane(poly[i], poly[(i + 1) % m], n, c);
    if (n.dot(q) > c) return false;
  }
  return m > 0;
}

void add_coverage(const Polygon& poly, const SquareGrid& grid, double weight, Map& map) {
  if (poly.size() < 3) return;
  // Pixel coordinates: pixel (ix, iy) is the unit square [ix, ix+1] x [iy, iy+1].
  const double offset = 0.5 * grid.n;  // x_m(ix) - pixel/2 = (ix - n/2) pixel_m
  const double inv = 1.0 / grid.pixel_m;
  const std::size_t m = poly.size();
  Polygon q(m);
  double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
  for (std::size_t i = 0; i < m; ++i) {
    q[i] = poly[i] * inv + Eigen::Vector2d(offset, offset);
    umin = std::min(umin, q[i].x());
    umax = std::max(umax, q[i].x());
    vmin = std::min(vmin, q[i].y());
    vmax = std::max(vmax, q[i].y());
  }
  const int ix0 = std::max(0, static_cast<int>(std::floor(umin)));
  const int ix1 = std::min(grid.n - 1, static_cast<int>(std::floor(umax)));
  const int iy0 = std::max(0, static_cast<int>(std::floor(vmin)));
  const int iy1 = std::min(grid.n - 1, static_cast<int>(std::floor(vmax)));
  if (ix0 > ix1 || iy0 > iy1) return;
  std::vector<Eigen::Vector2d> n(m);
  std::vector<double> c(m);
  for (std::size_t i = 0; i < m; ++i) edge_halfplane(q[i], q[(i + 1) % m], n[i], c[i]);
  Polygon square(4);
  for (int ix = ix0; ix <= ix1; ++ix) {
    for (int iy = iy0; iy <= iy1; ++iy) {
      square[0] = {double(ix), double(iy)};
      square[1] = {ix + 1.0, double(iy)};
      square[2] = {ix + 1.0, iy + 1.0};
      square[3] = {double(ix), iy + 1.0};
      // Fast paths: pixel entirely inside, or entirely outside one edge.
      bool inside = true, outside = false;
      for (std::size_t e = 0; e < m && !outside; ++e) {
        int n_out = 0;
        for (const auto& s : square) n_out += n[e].dot(s) > c[e];
        if (n_out == 4) outside = true;
        if (n_out > 0) inside = false;
      }
      if (outside) continue;
      if (inside) {
        map(iy, ix) += weight;
        continue;
      }
      Polygon piece = square;
      for (std::size_t e = 0; e < m && !piece.empty(); ++e) piece = clip_halfplane(piece, n[e], c[e]);
      map(iy, ix) += weight * polygon_area(piece);
    }
  }
}

}  // namespace srtc::geometry::detail
