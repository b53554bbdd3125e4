#include "geometry/polygon.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>

namespace srtc::geometry::detail {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();

Polygon regular_hexagon(double circumradius) {
  Polygon p;
  for (int k = 0; k < 6; ++k) {
    const double a = (30.0 + 60.0 * k) * std::numbers::pi / 180.0;
    p.push_back(circumradius * Eigen::Vector2d(std::cos(a), std::sin(a)));
  }
  return p;
}

TEST(Polygon, AreaOfRegularHexagonMatchesFormula) {
  const double r = 0.7;
  EXPECT_NEAR(polygon_area(regular_hexagon(r)), 1.5 * std::sqrt(3.0) * r * r, 10 * kEps);
}

TEST(Polygon, InsetMovesEveryEdgeInwards) {
  // Flat-to-flat f becomes f - 2d: area (sqrt(3)/2) (f - 2 d)^2.
  const double r = 0.7, d = 0.05, f = r * std::sqrt(3.0);
  EXPECT_NEAR(polygon_area(inset_convex(regular_hexagon(r), d)), std::sqrt(3.0) / 2 * (f - 2 * d) * (f - 2 * d), 10 * kEps);
}

TEST(Polygon, HalfPlaneClipOfUnitSquareIsATriangle) {
  const Polygon sq = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  // x + y <= 1 keeps half the square.
  EXPECT_NEAR(polygon_area(clip_halfplane(sq, {1, 1}, 1)), 0.5, 10 * kEps);
  EXPECT_NEAR(polygon_area(clip_convex(sq, regular_hexagon(10))), 1.0, 10 * kEps);
  EXPECT_TRUE(clip_halfplane(sq, {1, 0}, -1).empty());
}

TEST(Polygon, CoverageSumsToTheAreaAndIsBoundedByOne) {
  const SquareGrid grid{37, 0.11};
  Map map = Map::Zero(grid.n, grid.n);
  Polygon hex = regular_hexagon(1.3);
  for (auto& v : hex) v += Eigen::Vector2d(0.123, -0.071);  // generic position on the pixels
  add_coverage(hex, grid, 1.0, map);
  EXPECT_NEAR(map.sum() * grid.pixel_m * grid.pixel_m, polygon_area(hex), 1e3 * kEps);
  EXPECT_LE(map.maxCoeff(), 1.0 + 10 * kEps);
  EXPECT_GE(map.minCoeff(), 0.0);
  // A pixel well inside is fully covered; pixel centres far outside are empty.
  EXPECT_DOUBLE_EQ(map(18, 18), 1.0);
  EXPECT_EQ(map(0, 0), 0.0);
}

TEST(Polygon, ArmRectangleHasWidthTimesLength) {
  EXPECT_NEAR(polygon_area(arm_rectangle(0.3, 0.54, 20.0)), 0.54 * 20.0, 1e2 * kEps);
  EXPECT_TRUE(contains(arm_rectangle(std::numbers::pi / 2, 0.5, 3.0), {0.2, 2.9}));
  EXPECT_FALSE(contains(arm_rectangle(std::numbers::pi / 2, 0.5, 3.0), {0.2, -0.1}));
}

}  // namespace
}  // namespace srtc::geometry::detail
