#include "srtc/geometry/pupil.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <set>

#include "srtc/core/error.hpp"
#include "srtc/geometry/fragments.hpp"

namespace srtc::geometry {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kDeg = std::numbers::pi / 180.0;

// A grid that holds the whole pupil (39.15 m) with pixel_m.
SquareGrid covering_grid(double pixel_m) { return {static_cast<int>(std::ceil(40.0 / pixel_m)), pixel_m}; }

// Independent point-in-polygon test (crossing number), used as a second path to the area.
bool inside_hexagon(const Eigen::Matrix<double, 2, 6>& c, const Eigen::Vector2d& q) {
  bool in = false;
  for (int i = 0, j = 5; i < 6; j = i++) {
    const double yi = c(1, i), yj = c(1, j), xi = c(0, i), xj = c(0, j);
    if ((yi > q.y()) != (yj > q.y()) && q.x() < (xj - xi) * (q.y() - yi) / (yj - yi) + xi) in = !in;
  }
  return in;
}

TEST(ElPupil, DefaultHas798SegmentsInSixPetalsOf133) {
  const ElPupil pupil(PupilOptions{});
  EXPECT_EQ(pupil.n_segments(), 798);
  EXPECT_EQ(pupil.n_petals(), 6);
  std::vector<int> per(6, 0);
  for (const auto& s : pupil.segments()) per.at(s.petal - 1)++;
  for (int k = 0; k < 6; ++k) EXPECT_EQ(per[k], 133) << "petal " << k + 1;
  for (int i = 0; i < pupil.n_segments(); ++i) EXPECT_EQ(pupil.segments()[i].index, i);
}

TEST(ElPupil, OuterDiameterAndObstructionMatchPublishedGeometry) {
  // 39.146 m corner to corner (physics.md section 1: HCIPy 39.14634 m, COMPASS lattice 39.1459 m);
  // the gap moves the corners in by (gap/2) / cos(30 deg).
  const ElPupil pupil(PupilOptions{});
  const double gap_corner = 0.5 * 0.004 / std::cos(30 * kDeg);
  EXPECT_NEAR(pupil.outer_diameter_m(), 39.1464 - 2 * gap_corner, 2e-3);
  // Inner edge of the segment ring: 9.41 m (HCIPy 9.4136 m, COMPASS 9.417 m).
  EXPECT_NEAR(pupil.central_obstruction_diameter_m(), 9.41, 0.02);
}

TEST(ElPupil, AreaWithoutSpidersGapsOrBowlIsTheHexagonFormula) {
  PupilOptions o;
  o.bowl_correction = false;
  o.segment_pitch_m = 1.2273;
  o.gap_m = 0.0;
  o.spider_widths_m = {0.0};
  const ElPupil pupil(o);
  const double hex = std::sqrt(3.0) / 2 * o.segment_pitch_m * o.segment_pitch_m;  // flat-to-flat f: (sqrt 3 / 2) f^2
  EXPECT_NEAR(pupil.area_m2(), 798 * hex, 1e-10 * 798 * hex);
  for (double pixel : {0.2, 0.07}) {
    const SquareGrid g = covering_grid(pixel);
    EXPECT_NEAR(pupil.sample(g).sum() * pixel * pixel, 798 * hex, 1e-9 * 798 * hex) << "pixel " << pixel;
  }
}

TEST(ElPupil, SampledAreaMatchesPolygonAreaMinusSpidersAndGapsAtTwoDensities) {
  const ElPupil pupil(PupilOptions{});
  const double area = pupil.area_m2();
  double hex_sum = 0;  // gapped polygons without spiders
  for (const auto& s : pupil.segments()) {
    double a2 = 0;
    for (int i = 0; i < 6; ++i) a2 += s.corners_m(0, i) * s.corners_m(1, (i + 1) % 6) - s.corners_m(0, (i + 1) % 6) * s.corners_m(1, i);
    hex_sum += 0.5 * a2;
  }
  // Spiders remove about 6 arms x 0.54 m x 14.6 m of ring (radius 4.7 .. 19.6 m).
  EXPECT_GT(hex_sum - area, 0.8 * 6 * 0.54 * 14.6);
  EXPECT_LT(hex_sum - area, 1.2 * 6 * 0.54 * 14.6);
  for (double pixel : {40.0 / 180, 40.0 / 360}) {  // METIS p = 2 and p = 4
    const SquareGrid g = covering_grid(pixel);
    const Map t = pupil.sample(g);
    EXPECT_GE(t.minCoeff(), 0.0);
    EXPECT_LE(t.maxCoeff(), 1.0);
    // Exact clipping: only round-off separates the sampled and analytic areas.
    EXPECT_NEAR(t.sum() * pixel * pixel, area, 1e-9 * area) << "pixel " << pixel;
  }
  // Second, independent path: point sampling (crossing-number test) on a rotated fine lattice
  // minus points on the spiders. Its error is O(h) per edge, far below the 1 % criterion.
  const double h = 0.03, rot = 7.3 * kDeg;
  const Eigen::Vector2d ex(std::cos(rot), std::sin(rot)), ey(-ex.y(), ex.x());
  const int n = static_cast<int>(40.0 / h);
  double count = 0;
  std::vector<Eigen::Vector2d> arm_dir;
  for (double a : pupil.options().spider_angles_deg) arm_dir.push_back({std::cos(a * kDeg), std::sin(a * kDeg)});
  for (const auto& s : pupil.segments()) {
    // Lattice points near this segment only.
    const double r = 0.75;
    const int i0 = static_cast<int>(std::floor((s.centre_m.dot(ex) - r) / h)), i1 = static_cast<int>(std::ceil((s.centre_m.dot(ex) + r) / h));
    const int j0 = static_cast<int>(std::floor((s.centre_m.dot(ey) - r) / h)), j1 = static_cast<int>(std::ceil((s.centre_m.dot(ey) + r) / h));
    for (int i = i0; i <= i1; ++i)
      for (int j = j0; j <= j1; ++j) {
        const Eigen::Vector2d q = (i + 0.5) * h * ex + (j + 0.5) * h * ey;
        if (!inside_hexagon(s.corners_m, q)) continue;
        bool on_spider = false;
        for (const auto& u : arm_dir) on_spider |= u.dot(q) >= 0 && std::abs(u.x() * q.y() - u.y() * q.x()) <= 0.27;
        if (!on_spider) count += 1;
      }
  }
  (void)n;
  EXPECT_NEAR(count * h * h, area, 0.01 * area);
}

TEST(ElPupil, SixFoldSymmetryMapsSegmentIToSegmentIPlus133) {
  const ElPupil pupil(PupilOptions{});
  const ElPupil turned = pupil.rotated(60.0);
  const double tol = 1e-12 * 20.0;
  for (int i = 0; i < pupil.n_segments(); ++i) {
    const auto& a = turned.segments()[i];
    const auto& b = pupil.segments()[(i + 133) % 798];
    ASSERT_LT((a.centre_m - b.centre_m).norm(), tol) << i;
    for (int v = 0; v < 6; ++v) ASSERT_LT((a.corners_m.col(v) - b.corners_m.col((v + 1) % 6)).norm(), tol) << i;
    EXPECT_EQ(b.petal, a.petal % 6 + 1);
  }
  // On a square grid: 180 degrees (a multiple of 60) is a symmetry of the sampled map too.
  const SquareGrid g = covering_grid(40.0 / 180);
  const Map t = pupil.sample(g);
  EXPECT_LT((t - t.reverse()).abs().maxCoeff(), 1e-9);
  EXPECT_NEAR(turned.sample(g).sum(), t.sum(), 1e-9 * t.sum());
}

TEST(ElPupil, SixPetalsHaveEqualAreaAnalyticallyAndSampled) {
  const ElPupil pupil(PupilOptions{});
  const auto areas = pupil.petal_areas_m2();
  ASSERT_EQ(areas.size(), 6u);
  double sum = 0;
  for (double a : areas) sum += a;
  EXPECT_NEAR(sum, pupil.area_m2(), 1e-10 * sum);
  for (double a : areas) EXPECT_NEAR(a, sum / 6, 1e-10 * sum);
  // Sampled with pixels smaller than the spider width, each lit pixel lies in one petal.
  const SquareGrid g = covering_grid(0.1);
  const Map t = pupil.sample(g);
  const Eigen::ArrayXXi labels = pupil.petal_labels(g, 0.0);
  for (int k = 1; k <= 6; ++k) {
    const double sampled = (labels == k).select(t, 0.0).sum() * g.pixel_m * g.pixel_m;
    EXPECT_NEAR(sampled, areas[k - 1], 1e-9 * sum) << "petal " << k;
  }
}

TEST(ElPupil, PetalsAreTheFourConnectedFragments) {
  const ElPupil pupil(PupilOptions{});
  for (double pixel : {40.0 / 180, 40.0 / 360}) {
    const SquareGrid g = covering_grid(pixel);
    const Map t = pupil.sample(g);
    int n_frag = 0;
    const Eigen::ArrayXXi frag = label_fragments(t, 0.5, &n_frag);
    EXPECT_EQ(n_frag, 6) << "pixel " << pixel;
    const Eigen::ArrayXXi labels = pupil.petal_labels(g, 0.5);
    // One petal label per fragment, all six used.
    std::set<std::pair<int, int>> pairs;
    for (Eigen::Index i = 0; i < t.size(); ++i)
      if (frag(i) > 0) pairs.insert({frag(i), labels(i)});
    EXPECT_EQ(pairs.size(), 6u);
    std::set<int> used;
    for (const auto& p : pairs) used.insert(p.second);
    EXPECT_EQ(used.size(), 6u);
  }
}

TEST(ElPupil, RotateThenUnrotateRestoresTheMap) {
  const ElPupil pupil(PupilOptions{});
  const SquareGrid g = covering_grid(40.0 / 180);
  const Map a = pupil.sample(g);
  const Map b = pupil.rotated(17.3).rotated(-17.3).sample(g);
  EXPECT_LT((a - b).abs().maxCoeff(), 1e-9);
  // ... and a non-symmetric rotation does change it.
  EXPECT_GT((pupil.rotated(17.3).sample(g) - a).abs().maxCoeff(), 0.5);
}

TEST(ElPupil, MissingFlowerRemovesExactlyTheSegmentAndItsNeighbours) {
  const ElPupil full(PupilOptions{});
  // Brute-force neighbours (independent of the lattice bookkeeping): centres within 1.01 pitch.
  const auto brute = [&full](int idx) {
    std::set<int> out;
    for (const auto& s : full.all_segments())
      if (s.index != idx && (s.centre_m - full.all_segments()[idx].centre_m).norm() < 1.01 * full.options().segment_pitch_m)
        out.insert(s.index);
    return out;
  };
  for (int idx : {200, 0, 797}) {  // interior and edge segments
    const auto nb = full.neighbours(idx);
    EXPECT_EQ(std::set<int>(nb.begin(), nb.end()), brute(idx)) << idx;
  }
  EXPECT_EQ(full.neighbours(200).size(), 6u);

  // Three interior flowers (6 neighbours each) far enough apart not to share segments.
  PupilOptions o;
  for (int idx = 0; idx < 798 && o.missing_flowers.size() < 3; idx += 37) {
    if (brute(idx).size() != 6) continue;
    bool apart = true;
    for (int f : o.missing_flowers)
      apart &= (full.all_segments()[f].centre_m - full.all_segments()[idx].centre_m).norm() > 3 * o.segment_pitch_m;
    if (apart) o.missing_flowers.push_back(idx);
  }
  ASSERT_EQ(o.missing_flowers.size(), 3u);
  const ElPupil holed(o);
  std::set<int> removed;
  for (int f : o.missing_flowers) {
    removed.insert(f);
    for (int nb : brute(f)) removed.insert(nb);
  }
  ASSERT_EQ(removed.size(), 21u);  // three disjoint flowers of 7
  EXPECT_EQ(holed.n_segments(), 798 - 21);
  for (const auto& s : holed.segments()) EXPECT_FALSE(removed.count(s.index)) << s.index;
  // The same holes by index list give the same map; the map lost exactly those segments' area.
  PupilOptions by_index;
  by_index.missing_segments.assign(removed.begin(), removed.end());
  const SquareGrid g = covering_grid(40.0 / 180);
  const Map t_holed = holed.sample(g);
  EXPECT_LT((ElPupil(by_index).sample(g) - t_holed).abs().maxCoeff(), 1e-12);
  EXPECT_NEAR((full.sample(g) - t_holed).sum() * g.pixel_m * g.pixel_m, full.area_m2() - holed.area_m2(), 1e-9 * full.area_m2());
  EXPECT_GT(full.area_m2() - holed.area_m2(), 21 * 0.9 * 1.34);  // ~21 segment areas (some under spiders)
}

TEST(ElPupil, EnvelopeIgnoresGapsSpidersAndMissingSegments) {
  PupilOptions o;
  o.missing_flowers = {300};
  const ElPupil pupil(o);
  const SquareGrid g = covering_grid(40.0 / 180);
  const Map env = pupil.sample_envelope(g);
  const Map t = pupil.sample(g);
  EXPECT_TRUE((env >= t - 1e-12).all());
  double cells = 0;
  for (const auto& s : pupil.all_segments()) {
    double a2 = 0;
    for (int i = 0; i < 6; ++i)
      a2 += s.cell_corners_m(0, i) * s.cell_corners_m(1, (i + 1) % 6) - s.cell_corners_m(0, (i + 1) % 6) * s.cell_corners_m(1, i);
    cells += 0.5 * a2;
  }
  EXPECT_NEAR(env.sum() * g.pixel_m * g.pixel_m, cells, 1e-9 * cells);
  EXPECT_TRUE((env == ElPupil(PupilOptions{}).sample_envelope(g)).all());
}

TEST(ElPupil, RejectsBadOptionsAndIndices) {
  PupilOptions o;
  o.segment_pitch_m = -1;
  o.spider_widths_m = {0.5, 0.5};
  Problems p;
  o.validate(p, "pupil");
  EXPECT_EQ(p.size(), 3u);  // pitch, widths count, gap > pitch/2
  // A segment index beyond the ring (798 segments: 0..797) is a range problem of the options
  // themselves (issue 11: checked by `srtc config`, not first when the pupil is built).
  PupilOptions bad;
  bad.missing_segments = {798};
  Problems q;
  bad.validate(q, "pupil");
  ASSERT_EQ(q.size(), 1u);
  EXPECT_EQ(q.items()[0].to_string(), "pupil.missing_segments[0]: 798 (must be in [0, 797])");
  EXPECT_THROW(ElPupil{bad}, ConfigError);
  bad.missing_segments = {797};
  EXPECT_NO_THROW(ElPupil{bad});
}

TEST(ElPupil, PerArmSpiderWidths) {
  PupilOptions o;
  o.spider_widths_m = {0.54, 0.3, 0.3, 0.3, 0.3, 0.3};
  const ElPupil mixed(o);
  const ElPupil nominal(PupilOptions{});
  // The area gained by five narrower arms is about 5 x 0.24 m x 14.6 m of ring.
  const double gained = mixed.area_m2() - nominal.area_m2();
  EXPECT_GT(gained, 0.8 * 5 * 0.24 * 14.6);
  EXPECT_LT(gained, 1.2 * 5 * 0.24 * 14.6);
}

}  // namespace
}  // namespace srtc::geometry
