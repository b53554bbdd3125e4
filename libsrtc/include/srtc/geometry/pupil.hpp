#pragma once
// The ELT pupil: 798 hexagonal M1 segments, gaps, central obstruction (from the segment ring),
// spiders, missing segments, rotation; sampled with fractional (anti-aliased) coverage on any
// square grid; the six petals labelled as fragments. See DESIGN.md sections 2 and 3.1.
#include <Eigen/Core>
#include <algorithm>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/geometry/grid.hpp"

namespace srtc::geometry {

struct PupilOptions {
  /// Segment pitch, flat to flat (= centre to centre) [m]. 1.2447 m with the bowl correction,
  /// 1.2273 m without it (DESIGN.md section 2).
  double segment_pitch_m = 1.2447;
  /// Inter-segment gap [m] (full gap: each hexagon edge moves in by gap_m / 2).
  double gap_m = 0.004;
  /// Apply the M1 bowl correction to corner radii, r' = R atan(r / R).
  bool bowl_correction = true;
  double bowl_radius_m = 95.7853;
  /// Lattice selection: centres with inner < |c| / pitch < outer (798 segments by default).
  double ring_inner_pitches = 4.1;
  double ring_outer_pitches = 15.4;
  /// Spider arm angles from the centre outwards, counter-clockwise from +x [deg].
  std::vector<double> spider_angles_deg = {30, 90, 150, 210, 270, 330};
  /// Width of each arm [m]; one value applies to all arms.
  std::vector<double> spider_widths_m = {0.54};
  /// Missing segments by index (0-based, in the order of segments()).
  std::vector<int> missing_segments = {};
  /// Missing "flowers": each index removes that segment and its (up to 6) neighbours.
  std::vector<int> missing_flowers = {};
  /// Rotation of the whole telescope pupil, counter-clockwise [deg].
  double rotation_deg = 0.0;
  /// Nominal diameter used for lambda/D [m].
  double nominal_diameter_m = 38.542;

  template <class V>
  void visit_fields(V& v) {
    v.field("segment_pitch_m", segment_pitch_m, "Segment pitch flat to flat [m] (1.2447 with bowl correction, 1.2273 without).");
    v.field("gap_m", gap_m, "Inter-segment gap [m].");
    v.field("bowl_correction", bowl_correction, "Apply the M1 bowl correction r' = R atan(r/R) to segment corners.");
    v.field("bowl_radius_m", bowl_radius_m, "Radius R of the bowl correction [m].");
    v.field("ring_inner_pitches", ring_inner_pitches, "Keep lattice centres with |c| > this many pitches.");
    v.field("ring_outer_pitches", ring_outer_pitches, "Keep lattice centres with |c| < this many pitches.");
    v.field("spider_angles_deg", spider_angles_deg, "Spider arm angles, counter-clockwise from +x [deg].");
    v.field("spider_widths_m", spider_widths_m, "Spider arm widths [m]: one value for all arms, or one per arm.");
    v.field("missing_segments", missing_segments, "Indices of missing segments.");
    v.field("missing_flowers", missing_flowers, "Indices of segments removed with their neighbours (a flower).");
    v.field("rotation_deg", rotation_deg, "Telescope pupil rotation, counter-clockwise [deg].");
    v.field("nominal_diameter_m", nominal_diameter_m, "Nominal diameter used for lambda/D [m].");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// One hexagonal segment, in metres, after bowl correction and rotation.
///
/// Ordering (libsrtc/doc/pupil_model.md): segments are numbered 0..797 over the full ring (missing
/// ones keep their number) by petal (1..n_petals), then by increasing lattice radius
/// i^2 + i j + j^2 (exact integers), then by increasing angle counter-clockwise from the petal's
/// first spider. The lattice centre is pitch * (i + j/2, j sqrt(3)/2) before bowl correction and
/// rotation; lattice neighbours differ by (+-1, 0), (0, +-1), (+1, -1), (-1, +1).
struct Segment {
  int index = 0;                          ///< Number in the full ring (see above).
  int lattice_i = 0;                      ///< Hexagonal lattice coordinates of the centre.
  int lattice_j = 0;
  Eigen::Vector2d centre_m;
  Eigen::Matrix<double, 2, 6> corners_m;       ///< Reflective polygon (edges moved in by gap/2), counter-clockwise.
  Eigen::Matrix<double, 2, 6> cell_corners_m;  ///< Lattice cell without gap (tiles the ring), counter-clockwise.
  int petal = 0;                          ///< 1..n_petals, the sector (between spiders) of the segment centre.
};

class ElPupil {
 public:
  explicit ElPupil(const PupilOptions& options);

  const PupilOptions& options() const { return options_; }
  /// The same pupil rotated by an extra rotation_deg (cheap).
  ElPupil rotated(double rotation_deg) const;

  /// Present segments (missing ones removed).
  const std::vector<Segment>& segments() const { return segments_; }
  int n_segments() const { return static_cast<int>(segments_.size()); }
  int n_petals() const { return std::max(1, static_cast<int>(options_.spider_angles_deg.size())); }
  /// Every segment of the ring, missing ones included (index = position in this vector).
  const std::vector<Segment>& all_segments() const { return all_segments_; }
  /// Indices (into all_segments()) of the lattice neighbours of segment `index` (up to 6).
  std::vector<int> neighbours(int index) const;
  /// Petal (1..n_petals) of a direction given in the pupil frame (rotation included) [rad].
  int petal_of_angle(double angle_rad) const;

  /// Transmission in [0, 1] on the grid: fractional coverage by the segments (gaps included)
  /// minus the spiders.
  Map sample(const SquareGrid& grid) const;
  /// The pupil envelope: outer edge and central obstruction of the segment ring, no gaps, no
  /// spiders, no missing segments (the rotation-invariant calibration pupil).
  Map sample_envelope(const SquareGrid& grid) const;
  /// Petal label per pixel: 0 outside the pupil (transmission below min_transmission), else 1..n_petals.
  Eigen::ArrayXXi petal_labels(const SquareGrid& grid, double min_transmission = 0.5) const;

  /// Analytic area: segment polygons (with gaps) minus the spider strips over them [m^2].
  double area_m2() const;
  /// Analytic area of each petal (index 0 = petal 1) [m^2].
  std::vector<double> petal_areas_m2() const;
  /// Twice the largest corner radius of the present segments (= the corner-to-corner extent
  /// through the centre for the centrally symmetric ring; 39.146 m for the default) [m].
  double outer_diameter_m() const;
  /// Radius of the largest circle centred on the origin that contains no segment [m].
  double central_obstruction_diameter_m() const;

 private:
  PupilOptions options_;
  std::vector<Segment> all_segments_;
  std::vector<Segment> segments_;
  std::vector<int> lattice_lookup_;  // (i + L) + (2L+1) (j + L) -> index, -1 when none
};

}  // namespace srtc::geometry
