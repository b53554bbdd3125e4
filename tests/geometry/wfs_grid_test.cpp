#include "srtc/geometry/wfs_grid.hpp"

#include <gtest/gtest.h>

#include <iostream>

#include "srtc/core/error.hpp"
#include "srtc/geometry/pupil.hpp"

namespace srtc::geometry {
namespace {

TEST(WfsGrid, PupilGridHasPPixelsPerSubaperture) {
  WfsGridOptions o;
  const WfsGrid g(o);
  EXPECT_EQ(g.pupil_grid().n, 180);
  EXPECT_DOUBLE_EQ(g.pupil_grid().span_m(), 40.0);
  EXPECT_DOUBLE_EQ(g.subaperture_m(), 40.0 / 90);
  EXPECT_EQ(g.subaperture_grid().n, 90);
}

TEST(WfsGrid, IlluminationIsTheBlockMean) {
  WfsGridOptions o;
  o.n_subapertures = 3;
  o.pixels_per_subaperture = 2;
  const WfsGrid g(o);
  Map pupil = Map::Zero(6, 6);
  pupil(0, 0) = 1.0;  // one of the 4 pixels of subaperture (0, 0)
  pupil.block(2, 2, 2, 2) = 1.0;
  const Map ill = g.subaperture_illumination(pupil);
  EXPECT_DOUBLE_EQ(ill(0, 0), 0.25);
  EXPECT_DOUBLE_EQ(ill(1, 1), 1.0);
  const auto valid = g.valid_subapertures(pupil);
  EXPECT_EQ(valid.count(), 1);
  EXPECT_THROW(g.subaperture_illumination(Map::Zero(5, 5)), DimensionMismatch);
}

TEST(WfsGrid, MetisValidSubaperturesWithinTheExpectedRange) {
  // DESIGN.md section 4: about 4,800-5,900 valid subapertures for 90 x 90 over 40 m at 0.5.
  const WfsGrid g(WfsGridOptions{});
  const ElPupil pupil(PupilOptions{});
  const auto valid = g.valid_subapertures(pupil.sample(g.pupil_grid()));
  std::cout << "METIS valid subapertures (90 x 90, 40 m, threshold 0.5): " << valid.count() << "\n";
  EXPECT_GE(valid.count(), 4800);
  EXPECT_LE(valid.count(), 5900);
  // Their number times the subaperture area is the pupil area to within the edge subapertures.
  const double a_sub = g.subaperture_m() * g.subaperture_m();
  EXPECT_NEAR(valid.count() * a_sub, pupil.area_m2(), 0.1 * pupil.area_m2());
}

TEST(WfsGrid, ValidateNamesEveryProblem) {
  WfsGridOptions o;
  o.n_subapertures = -3;
  o.valid_subaperture_threshold = 2;
  Problems p;
  o.validate(p, "wfs");
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p.items()[0].to_string(), "wfs.n_subapertures: -3 (must be >= 2)");
}

}  // namespace
}  // namespace srtc::geometry
