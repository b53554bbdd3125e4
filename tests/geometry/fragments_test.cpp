// The one fragment labelling (4-connectivity, raster order of the labels: AOSAT's) and its mapping
// to the petal numbering of the sheet, on the ELT pupil at several rotations.
#include "srtc/geometry/fragments.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "srtc/geometry/pupil.hpp"

namespace srtc::geometry {
namespace {

TEST(Fragments, FourConnectedRasterOrder) {
  // rows = y (row 0 first in raster order), cols = x.
  Map t(5, 6);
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
  t(0, 0) = std::nan("");
  EXPECT_EQ(label_fragments(t, 0.5)(0, 0), 0) << "NaN is outside";
}

TEST(Fragments, FragmentPetalsIsTheMajorityPetal) {
  Eigen::ArrayXXi frag(2, 3), petals(2, 3);
  frag << 1, 1, 1, 2, 2, 0;
  petals << 3, 3, 1, 2, 0, 1;
  EXPECT_EQ(fragment_petals(frag, 2, petals), (std::vector<int>{3, 2}));
  EXPECT_EQ(fragment_petals(Eigen::ArrayXXi::Ones(3, 3), 1, Eigen::ArrayXXi::Ones(2, 2)), std::vector<int>{0}) << "sizes differ";
  EXPECT_EQ(fragment_petals(Eigen::ArrayXXi::Ones(2, 2), 1, Eigen::ArrayXXi::Zero(2, 2)), std::vector<int>{0}) << "no petal";
}

// The AOSAT order (raster order of the fragments' first pixels) and the sheet's petal order (the
// sector between spiders) number the same six pieces: at every rotation fragment_petals is a
// permutation of 1..6, every pixel of fragment f carries petal fragment_petals[f - 1], and that
// petal is the one of the fragment's centroid direction (ElPupil::petal_of_angle, an independent
// path). The permutation changes with the angle: the raster order does not turn with the pupil.
TEST(Fragments, AosatOrderMapsOntoThePetalOrderOnTheEltPupilAtEveryRotation) {
  const SquareGrid g{200, 40.0 / 200};  // 0.2 m pixels, finer than the 0.54 m spiders
  std::set<std::vector<int>> maps;
  for (const double rot : {0.0, 7.5, 23.4, 30.0, 45.0, 60.0, 101.3, -37.0}) {
    const ElPupil pupil = ElPupil(PupilOptions{}).rotated(rot);
    const Map t = pupil.sample(g);
    int n = 0;
    const Eigen::ArrayXXi frag = label_fragments(t, 0.5, &n);
    ASSERT_EQ(n, 6) << "rotation " << rot;
    const Eigen::ArrayXXi petals = pupil.petal_labels(g, 0.5);
    const std::vector<int> map = fragment_petals(frag, n, petals);
    EXPECT_EQ(std::set<int>(map.begin(), map.end()), (std::set<int>{1, 2, 3, 4, 5, 6})) << "rotation " << rot;
    long mismatched = 0;
    std::vector<double> sx(6, 0.0), sy(6, 0.0), np(6, 0.0);
    std::vector<Eigen::Index> first(6, -1);  // raster index of each fragment's first pixel
    for (int iy = 0; iy < g.n; ++iy)
      for (int ix = 0; ix < g.n; ++ix) {
        const int f = frag(iy, ix);
        EXPECT_EQ(f > 0, petals(iy, ix) > 0);
        if (f == 0) continue;
        mismatched += petals(iy, ix) != map[f - 1];
        sx[f - 1] += g.x_m(ix), sy[f - 1] += g.y_m(iy), np[f - 1] += 1;
        if (first[f - 1] < 0) first[f - 1] = Eigen::Index(iy) * g.n + ix;
      }
    EXPECT_EQ(mismatched, 0) << "rotation " << rot;
    for (int f = 0; f < 6; ++f) {
      EXPECT_EQ(pupil.petal_of_angle(std::atan2(sy[f] / np[f], sx[f] / np[f])), map[f]) << "rotation " << rot << " fragment " << f + 1;
      if (f > 0) {
        EXPECT_LT(first[f - 1], first[f]) << "raster order, rotation " << rot;
      }
    }
    maps.insert(map);
  }
  EXPECT_GT(maps.size(), 1u) << "the two orders differ by a rotation-dependent permutation";
}

}  // namespace
}  // namespace srtc::geometry
