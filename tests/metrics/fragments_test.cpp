// Fragment labelling: 4-connectivity and raster order of the labels.
#include <gtest/gtest.h>

#include "srtc/metrics/metrics_accumulator.hpp"

namespace srtc::metrics {
namespace {

TEST(Fragments, FourConnectedRasterOrder) {
  // rows = y (row 0 first in raster order), cols = x.
  geometry::Map t(5, 6);
  t << 0, 0, 0, 0, 1, 1,   //
      1, 1, 0, 0, 0, 1,    //
      0, 0, 1, 0, 0, 0,    // (2,2) touches (1,1) only diagonally: separate fragment
      0.3, 0, 1, 1, 0, 0.6,//
      0, 0, 0, 0, 0, 1;
  int n = 0;
  const auto l = label_fragments(t, 0.5, &n);
  EXPECT_EQ(n, 4);
  EXPECT_EQ(l(0, 4), 1);  // first pixel met scanning row 0
  EXPECT_EQ(l(0, 5), 1);
  EXPECT_EQ(l(1, 5), 1);
  EXPECT_EQ(l(1, 0), 2);
  EXPECT_EQ(l(1, 1), 2);
  EXPECT_EQ(l(2, 2), 3);
  EXPECT_EQ(l(3, 3), 3);
  EXPECT_EQ(l(3, 5), 4);
  EXPECT_EQ(l(4, 5), 4);
  EXPECT_EQ(l(3, 0), 0);  // below threshold
}

}  // namespace
}  // namespace srtc::metrics
