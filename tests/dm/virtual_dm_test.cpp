#include "srtc/dm/virtual_dm.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <limits>

#include "testing/sample_systems.hpp"
#include "srtc/core/error.hpp"
#include "srtc/geometry/pupil.hpp"

namespace srtc::dm {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();

geometry::WfsGrid grid_of(int n, int p) {
  geometry::WfsGridOptions o;
  o.n_subapertures = n;
  o.pixels_per_subaperture = p;
  return geometry::WfsGrid(o);
}

TEST(VirtualDm, AllActuatorsOnAFlatPupilAreTheAnalyticCount) {
  for (int n : {5, 12}) {
    const auto g = grid_of(n, 2);
    const geometry::Map ones = geometry::Map::Ones(2 * n, 2 * n);
    VdmOptions o;
    o.valid_threshold = 0.0;
    const VirtualDm vdm(g, ones, o);
    EXPECT_EQ(vdm.n_actuators_total(), (n + 1) * (n + 1));
    EXPECT_EQ(vdm.n_valid(), (n + 1) * (n + 1));
    EXPECT_EQ(vdm.v2p().rows(), 4 * n * n);
    // Corner positions: x = -span/2 + ix d, and grid index iy + (n+1) ix.
    for (int j = 0; j < vdm.n_valid(); ++j) {
      const Eigen::Vector2i q = vdm.grid_position(j);
      EXPECT_EQ(vdm.valid_indices()[j], q.y() + (n + 1) * q.x());
      EXPECT_NEAR(vdm.position_m(j).x(), -20.0 + q.x() * 40.0 / n, 1e2 * kEps);
    }
  }
}

TEST(VirtualDm, BilinearFunctionsArePartitionOfUnityOnTheGrid) {
  for (int p : {1, 2, 3, 4}) {
    const auto g = grid_of(7, p);
    VdmOptions o;
    o.valid_threshold = 0.0;
    const VirtualDm vdm(g, geometry::Map::Ones(7 * p, 7 * p), o);
    const Eigen::VectorXd flat = vdm.v2p() * Eigen::VectorXd::Ones(vdm.n_valid());
    EXPECT_LT((flat.array() - 1.0).abs().maxCoeff(), 10 * kEps) << "p = " << p;
  }
}

TEST(VirtualDm, InfluenceFunctionIsTheProductOfHats) {
  const int n = 6, p = 4;
  const auto g = grid_of(n, p);
  VdmOptions o;
  o.valid_threshold = 0.0;
  const VirtualDm vdm(g, geometry::Map::Ones(n * p, n * p), o);
  const auto grid = vdm.pupil_grid();
  const double d = g.subaperture_m();
  const int j = 3 + (n + 1) * 2;  // interior actuator (ix 2, iy 3): grid index = valid index here
  const Eigen::Vector2d a = vdm.position_m(j);
  const Eigen::VectorXd col = vdm.v2p().col(j);
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const double h = std::max(0.0, 1 - std::abs(grid.x_m(ix) - a.x()) / d) * std::max(0.0, 1 - std::abs(grid.y_m(iy) - a.y()) / d);
      EXPECT_NEAR(col(grid.index(ix, iy)), h, 10 * kEps);
    }
  // Support 2p x 2p pixels; the integral of the hat is d^2, i.e. p^2 in pixels.
  EXPECT_EQ(vdm.v2p().col(j).nonZeros(), 4 * p * p);
  EXPECT_NEAR(col.sum(), p * p, 1e3 * kEps);
}

TEST(VirtualDm, ElPupilPartitionOfUnityInsideThePupil) {
  const auto sys = testing::make_sample_system(24, 4);
  const Eigen::VectorXd flat = sys->vdm.v2p() * Eigen::VectorXd::Ones(sys->vdm.n_valid());
  // In every valid subaperture (illumination >= 0.5) all four corner actuators are kept, and
  // the bilinear functions sum to one there.
  const auto valid = sys->wfs.valid_subapertures(sys->pupil_map);
  const auto grid = sys->wfs.pupil_grid();
  const int p = sys->options.wfs.pixels_per_subaperture;
  double worst = 0;
  for (int sx = 0; sx < valid.cols(); ++sx)
    for (int sy = 0; sy < valid.rows(); ++sy) {
      if (!valid(sy, sx)) continue;
      for (int ix = sx * p; ix < (sx + 1) * p; ++ix)
        for (int iy = sy * p; iy < (sy + 1) * p; ++iy) worst = std::max(worst, std::abs(flat(grid.index(ix, iy)) - 1.0));
    }
  EXPECT_GT(valid.count(), 0);
  EXPECT_LT(worst, 100 * kEps);
  // Every valid actuator overlaps the pupil by at least the threshold; fewer than (n+1)^2 are kept.
  EXPECT_GE(sys->vdm.overlap().minCoeff(), sys->options.vdm.valid_threshold);
  EXPECT_LT(sys->vdm.n_valid(), sys->vdm.n_actuators_total());
}

TEST(VirtualDm, MetisValidActuatorCount) {
  const geometry::WfsGrid g{geometry::WfsGridOptions{}};
  const geometry::ElPupil pupil{geometry::PupilOptions{}};
  const VirtualDm vdm(g, pupil.sample(g.pupil_grid()), VdmOptions{});
  std::cout << "METIS VDM: " << vdm.n_valid() << " valid of " << vdm.n_actuators_total() << " actuators\n";
  EXPECT_EQ(vdm.n_actuators_total(), 91 * 91);
  // DESIGN.md section 4: about 6,000 valid VDM actuators; at least the valid-subaperture corners.
  EXPECT_GT(vdm.n_valid(), 5000);
  EXPECT_LT(vdm.n_valid(), 7000);
}

TEST(VirtualDm, RejectsAPupilOfTheWrongSize) {
  const auto g = grid_of(4, 2);
  EXPECT_THROW(VirtualDm(g, geometry::Map::Ones(7, 7), VdmOptions{}), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::dm
