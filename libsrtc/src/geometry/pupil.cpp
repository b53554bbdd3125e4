// ELT pupil: hexagonal segment ring, gaps, spiders, missing segments and flowers, exact
// anti-aliased sampling by polygon/pixel clipping. Model: libsrtc/doc/pupil_model.md.
#include "srtc/geometry/pupil.hpp"

#include <cmath>
#include <limits>
#include <numbers>
#include <set>
#include <tuple>

#include "polygon.hpp"
#include "srtc/core/error.hpp"

namespace srtc::geometry {
namespace {

using detail::Polygon;
constexpr double kDegToRad = std::numbers::pi / 180.0;
/// Lattice half-extent searched for ring centres, in pitches beyond ring_outer_pitches.
constexpr int kLatticeMargin = 2;
/// Angular tolerance when a segment centre lies exactly on a spider line [deg]; such a
/// centre is given to the petal counter-clockwise of the spider.
constexpr double kAngleTieDeg = 1e-7;
/// Spider arms are drawn this many outer radii long (they must cross the whole ring).
constexpr double kArmLengthFactor = 2.0;
/// Lattice neighbour offsets (di, dj) of the hexagonal lattice c = p (i + j/2, j sqrt(3)/2).
constexpr int kNeighbour[6][2] = {{1, 0}, {0, 1}, {-1, 1}, {-1, 0}, {0, -1}, {1, -1}};

Eigen::Vector2d rotate(const Eigen::Vector2d& p, double angle_rad) {
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  return {c * p.x() - s * p.y(), s * p.x() + c * p.y()};
}

Polygon to_polygon(const Eigen::Matrix<double, 2, 6>& m) {
  Polygon p(6);
  for (int k = 0; k < 6; ++k) p[k] = m.col(k);
  return p;
}

double wrap_deg(double a) {
  a = std::fmod(a, 360.0);
  return a < 0 ? a + 360.0 : a;
}

std::vector<double> sorted_spiders(const PupilOptions& o) {
  std::vector<double> a;
  for (double d : o.spider_angles_deg) a.push_back(wrap_deg(d));
  std::sort(a.begin(), a.end());
  return a;
}

// Petal (1..m) of a direction theta (degrees, pupil frame before rotation). Petal 1 is the
// sector containing +x (theta = 0), then counter-clockwise.
int sector_of(const std::vector<double>& a, double theta_deg) {
  const int m = static_cast<int>(a.size());
  if (m <= 1) return 1;
  const auto count_le = [&a](double t) { return static_cast<int>(std::upper_bound(a.begin(), a.end(), t) - a.begin()); };
  const int c = count_le(wrap_deg(theta_deg + kAngleTieDeg)) % m;
  const int c0 = count_le(0.0) % m;
  return ((c - c0) % m + m) % m + 1;
}

// Sub-wedges (each <= 90 deg, convex triangles reaching radius_m) covering petal k's sector.
std::vector<Polygon> petal_wedges(const std::vector<double>& a, int petal, double rotation_deg, double radius_m) {
  const int m = static_cast<int>(a.size());
  double lo = 0, hi = 360;
  if (m >= 2) {
    const int c0 = static_cast<int>(std::upper_bound(a.begin(), a.end(), 0.0) - a.begin()) % m;
    const int c = (c0 + petal - 1) % m;  // sector c spans [a[c-1], a[c]) cyclically
    lo = a[(c + m - 1) % m];
    hi = a[c];
    if (hi <= lo) hi += 360;
  }
  const int n_sub = std::max(1, static_cast<int>(std::ceil((hi - lo) / 90.0)));
  const double step = (hi - lo) / n_sub;
  const double reach = radius_m / std::cos(0.5 * step * kDegToRad);
  std::vector<Polygon> out;
  for (int s = 0; s < n_sub; ++s) {
    const double t0 = (lo + s * step + rotation_deg) * kDegToRad, t1 = (lo + (s + 1) * step + rotation_deg) * kDegToRad;
    out.push_back({Eigen::Vector2d::Zero(), reach * Eigen::Vector2d(std::cos(t0), std::sin(t0)),
                   reach * Eigen::Vector2d(std::cos(t1), std::sin(t1))});
  }
  return out;
}

struct Arm {
  Polygon rect;
  Eigen::Vector2d u;  // unit direction
  double half_width;
};

std::vector<Arm> make_arms(const PupilOptions& o, double length_m) {
  std::vector<Arm> arms;
  for (std::size_t k = 0; k < o.spider_angles_deg.size(); ++k) {
    const double w = o.spider_widths_m.size() == 1 ? o.spider_widths_m[0] : o.spider_widths_m[k];
    if (w <= 0) continue;
    const double t = (o.spider_angles_deg[k] + o.rotation_deg) * kDegToRad;
    arms.push_back({detail::arm_rectangle(t, w, length_m), {std::cos(t), std::sin(t)}, 0.5 * w});
  }
  return arms;
}

// Can arm a touch a polygon of centre c and circumradius r?
bool may_touch(const Arm& a, const Eigen::Vector2d& c, double r) {
  const double across = std::abs(a.u.x() * c.y() - a.u.y() * c.x());
  return across <= a.half_width + r && a.u.dot(c) >= -r;
}

double circumradius(const Polygon& p, const Eigen::Vector2d& c) {
  double r = 0;
  for (const auto& q : p) r = std::max(r, (q - c).norm());
  return r;
}

// Area of poly minus the spider arms over it.
double clear_area(const Polygon& poly, const Eigen::Vector2d& centre, const std::vector<Arm>& arms) {
  double area = detail::polygon_area(poly);
  const double r = circumradius(poly, centre);
  for (const auto& a : arms)
    if (may_touch(a, centre, r)) area -= detail::polygon_area(detail::clip_convex(poly, a.rect));
  return area;
}

}  // namespace

void PupilOptions::validate(Problems& problems, const std::string& path) const {
  check_greater(problems, join_path(path, "segment_pitch_m"), segment_pitch_m, 0.0);
  check_range(problems, join_path(path, "gap_m"), gap_m, 0.0, 0.5 * segment_pitch_m);
  check_greater(problems, join_path(path, "bowl_radius_m"), bowl_radius_m, 0.0);
  check_min(problems, join_path(path, "ring_inner_pitches"), ring_inner_pitches, 0.0);
  check_greater(problems, join_path(path, "ring_outer_pitches"), ring_outer_pitches, ring_inner_pitches);
  if (ring_outer_pitches > 200)
    problems.add(join_path(path, "ring_outer_pitches"), value_text(ring_outer_pitches), "must be <= 200");
  if (spider_widths_m.empty() || (spider_widths_m.size() != 1 && spider_widths_m.size() != spider_angles_deg.size()))
    problems.add(join_path(path, "spider_widths_m"), std::to_string(spider_widths_m.size()) + " values",
                 "must hold 1 value or one per spider arm (" + std::to_string(spider_angles_deg.size()) + ")");
  for (std::size_t k = 0; k < spider_widths_m.size(); ++k)
    check_min(problems, join_path(path, "spider_widths_m[" + std::to_string(k) + "]"), spider_widths_m[k], 0.0);
  // Segment indices run over the ring's segments (ElPupil numbers them 0..n-1): count them as the
  // constructor does, when the ring itself is valid.
  int n_ring = -1;
  if (ring_inner_pitches >= 0 && ring_outer_pitches > ring_inner_pitches && ring_outer_pitches <= 200) {
    const int half = static_cast<int>(std::ceil(ring_outer_pitches * 2.0 / std::sqrt(3.0))) + kLatticeMargin;
    n_ring = 0;
    for (int j = -half; j <= half; ++j)
      for (int i = -half; i <= half; ++i) {
        const double r = std::sqrt(double(long(i) * i + long(i) * j + long(j) * j));
        if (r > ring_inner_pitches && r < ring_outer_pitches) ++n_ring;
      }
  }
  const auto check_indices = [&](const char* key, const std::vector<int>& list) {
    for (std::size_t k = 0; k < list.size(); ++k) {
      const std::string at = join_path(path, std::string(key) + "[" + std::to_string(k) + "]");
      if (n_ring >= 0)
        check_range(problems, at, list[k], 0, std::max(0, n_ring - 1));
      else
        check_min(problems, at, list[k], 0);
    }
  };
  check_indices("missing_segments", missing_segments);
  check_indices("missing_flowers", missing_flowers);
  if (!(segment_pitch_m <= kMaxSizeM))
    problems.add(join_path(path, "segment_pitch_m"), value_text(segment_pitch_m), "must be <= " + value_text(kMaxSizeM) + " m");
  for (std::size_t k = 0; k < spider_angles_deg.size(); ++k)
    check_range(problems, join_path(path, "spider_angles_deg[" + std::to_string(k) + "]"), spider_angles_deg[k], -360.0, 360.0);
  if (spider_angles_deg.size() > 64)
    problems.add(join_path(path, "spider_angles_deg"), std::to_string(spider_angles_deg.size()) + " values", "must hold at most 64 arms");
  check_greater(problems, join_path(path, "nominal_diameter_m"), nominal_diameter_m, 0.0);
  if (!(nominal_diameter_m <= kMaxSizeM))
    problems.add(join_path(path, "nominal_diameter_m"), value_text(nominal_diameter_m), "must be <= " + value_text(kMaxSizeM) + " m");
}

ElPupil::ElPupil(const PupilOptions& options) : options_(options) {
  Problems problems;
  options_.validate(problems, "pupil");
  problems.throw_if_any("pupil options");
  const double p = options_.segment_pitch_m;
  const double sqrt3 = std::sqrt(3.0);
  const auto spiders = sorted_spiders(options_);
  const int half = static_cast<int>(std::ceil(options_.ring_outer_pitches * 2.0 / sqrt3)) + kLatticeMargin;
  const int side = 2 * half + 1;
  const double rot = options_.rotation_deg * kDegToRad;
  const double corner_radius = p / sqrt3;  // hexagon circumradius for flat-to-flat p
  const auto bowl = [this](const Eigen::Vector2d& q) -> Eigen::Vector2d {
    if (!options_.bowl_correction) return q;
    const double r = q.norm();
    if (r == 0) return q;
    const double big_r = options_.bowl_radius_m;
    return q * (big_r * std::atan(r / big_r) / r);  // r' = R atan(r / R)
  };

  struct Key {
    int petal;
    long radius2;
    double angle;
    int i, j;
  };
  std::vector<Key> keys;
  for (int j = -half; j <= half; ++j) {
    for (int i = -half; i <= half; ++i) {
      const long r2 = long(i) * i + long(i) * j + long(j) * j;  // |c|^2 / p^2
      const double r = std::sqrt(double(r2));
      if (!(r > options_.ring_inner_pitches && r < options_.ring_outer_pitches)) continue;
      const double theta = std::atan2(j * sqrt3 / 2, i + 0.5 * j) / kDegToRad;
      const int petal = sector_of(spiders, theta);
      double start = 0;
      // Angle counted counter-clockwise from the petal's first spider (or from +x without spiders).
      if (spiders.size() >= 2) {
        const int m = static_cast<int>(spiders.size());
        const int c0 = static_cast<int>(std::upper_bound(spiders.begin(), spiders.end(), 0.0) - spiders.begin()) % m;
        start = spiders[(c0 + petal - 2 + m) % m];
      }
      keys.push_back({petal, r2, wrap_deg(theta - start + kAngleTieDeg), i, j});
    }
  }
  std::sort(keys.begin(), keys.end(), [](const Key& a, const Key& b) {
    return std::tie(a.petal, a.radius2, a.angle) < std::tie(b.petal, b.radius2, b.angle);
  });

  lattice_lookup_.assign(std::size_t(side) * side, -1);
  all_segments_.reserve(keys.size());
  for (const auto& k : keys) {
    Segment s;
    s.index = static_cast<int>(all_segments_.size());
    s.lattice_i = k.i;
    s.lattice_j = k.j;
    s.petal = k.petal;
    const Eigen::Vector2d c(p * (k.i + 0.5 * k.j), p * k.j * sqrt3 / 2);
    Polygon cell(6);
    for (int v = 0; v < 6; ++v) {
      const double a = (30.0 + 60.0 * v) * kDegToRad;  // Voronoi vertices of this lattice
      cell[v] = rotate(bowl(c + corner_radius * Eigen::Vector2d(std::cos(a), std::sin(a))), rot);
    }
    const Polygon reflective = detail::inset_convex(cell, 0.5 * options_.gap_m);
    s.centre_m = rotate(bowl(c), rot);
    for (int v = 0; v < 6; ++v) {
      s.cell_corners_m.col(v) = cell[v];
      s.corners_m.col(v) = reflective[v];
    }
    lattice_lookup_[std::size_t(k.i + half) + std::size_t(side) * (k.j + half)] = s.index;
    all_segments_.push_back(s);
  }

  const int n_all = static_cast<int>(all_segments_.size());
  std::set<int> missing;
  const auto check_index = [n_all](int idx, const char* key) {
    if (idx < 0 || idx >= n_all)
      throw InvalidArgument(expected_got(std::string("pupil.") + key, "an index in [0, " + std::to_string(n_all) + ")",
                                         std::to_string(idx), "segments are numbered as in libsrtc/doc/pupil_model.md"));
  };
  for (int idx : options_.missing_segments) {
    check_index(idx, "missing_segments");
    missing.insert(idx);
  }
  for (int idx : options_.missing_flowers) {
    check_index(idx, "missing_flowers");
    missing.insert(idx);
    for (int nb : neighbours(idx)) missing.insert(nb);
  }
  for (const auto& s : all_segments_)
    if (!missing.count(s.index)) segments_.push_back(s);
}

std::vector<int> ElPupil::neighbours(int index) const {
  if (index < 0 || index >= static_cast<int>(all_segments_.size()))
    throw InvalidArgument(expected_got("segment index", "[0, " + std::to_string(all_segments_.size()) + ")",
                                       std::to_string(index)));
  const int side = static_cast<int>(std::lround(std::sqrt(double(lattice_lookup_.size()))));
  const int half = (side - 1) / 2;
  const auto& s = all_segments_[index];
  std::vector<int> out;
  for (const auto& d : kNeighbour) {
    const int i = s.lattice_i + d[0] + half, j = s.lattice_j + d[1] + half;
    if (i < 0 || j < 0 || i >= side || j >= side) continue;
    const int nb = lattice_lookup_[std::size_t(i) + std::size_t(side) * j];
    if (nb >= 0) out.push_back(nb);
  }
  return out;
}

int ElPupil::petal_of_angle(double angle_rad) const {
  return sector_of(sorted_spiders(options_), angle_rad / kDegToRad - options_.rotation_deg);
}

ElPupil ElPupil::rotated(double rotation_deg) const {
  PupilOptions o = options_;
  o.rotation_deg += rotation_deg;
  return ElPupil(o);
}

Map ElPupil::sample(const SquareGrid& grid) const {
  Map map = Map::Zero(grid.n, grid.n);
  const auto arms = make_arms(options_, kArmLengthFactor * outer_diameter_m());
  for (const auto& s : segments_) {
    const Polygon poly = to_polygon(s.corners_m);
    detail::add_coverage(poly, grid, 1.0, map);
    const double r = circumradius(poly, s.centre_m);
    for (const auto& a : arms) {
      if (!may_touch(a, s.centre_m, r)) continue;
      const Polygon piece = detail::clip_convex(poly, a.rect);
      detail::add_coverage(piece, grid, -1.0, map);
    }
  }
  return map.max(0.0).min(1.0);  // clip round-off
}

Map ElPupil::sample_envelope(const SquareGrid& grid) const {
  Map map = Map::Zero(grid.n, grid.n);
  for (const auto& s : all_segments_) detail::add_coverage(to_polygon(s.cell_corners_m), grid, 1.0, map);
  return map.max(0.0).min(1.0);
}

Eigen::ArrayXXi ElPupil::petal_labels(const SquareGrid& grid, double min_transmission) const {
  const Map t = sample(grid);
  Eigen::ArrayXXi labels = Eigen::ArrayXXi::Zero(grid.n, grid.n);
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy)
      if (t(iy, ix) > 0 && t(iy, ix) >= min_transmission) labels(iy, ix) = petal_of_angle(std::atan2(grid.y_m(iy), grid.x_m(ix)));
  return labels;
}

double ElPupil::area_m2() const {
  const auto arms = make_arms(options_, kArmLengthFactor * outer_diameter_m());
  double area = 0;
  for (const auto& s : segments_) area += clear_area(to_polygon(s.corners_m), s.centre_m, arms);
  return area;
}

std::vector<double> ElPupil::petal_areas_m2() const {
  const auto arms = make_arms(options_, kArmLengthFactor * outer_diameter_m());
  const auto spiders = sorted_spiders(options_);
  const double reach = outer_diameter_m();
  std::vector<double> out(n_petals(), 0.0);
  for (int k = 1; k <= n_petals(); ++k) {
    for (const auto& w : petal_wedges(spiders, k, options_.rotation_deg, reach)) {
      for (const auto& s : segments_) {
        const Polygon piece = detail::clip_convex(to_polygon(s.corners_m), w);
        if (piece.size() >= 3) out[k - 1] += clear_area(piece, s.centre_m, arms);
      }
    }
  }
  return out;
}

double ElPupil::outer_diameter_m() const {
  double r = 0;
  for (const auto& s : segments_) r = std::max(r, s.corners_m.colwise().norm().maxCoeff());
  return 2 * r;
}

double ElPupil::central_obstruction_diameter_m() const {
  double d = std::numeric_limits<double>::infinity();
  for (const auto& s : segments_) {
    for (int v = 0; v < 6; ++v) {
      const Eigen::Vector2d a = s.corners_m.col(v), b = s.corners_m.col((v + 1) % 6);
      const Eigen::Vector2d e = b - a;
      const double t = std::clamp(-a.dot(e) / e.squaredNorm(), 0.0, 1.0);
      d = std::min(d, (a + t * e).norm());
    }
  }
  return segments_.empty() ? 0.0 : 2 * d;
}

}  // namespace srtc::geometry
