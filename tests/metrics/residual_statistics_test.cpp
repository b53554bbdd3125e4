// Per-frame residual statistics (srtc/metrics/residual_statistics.hpp) against plain loops, a
// planted plane, and the metrics accumulator fed with them against its own passes.
#include "srtc/metrics/residual_statistics.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "testing/allocation_counter.hpp"

namespace srtc::metrics {
namespace {

constexpr int kN = 32;
const geometry::SquareGrid kGrid{kN, 0.5};

/// A disc with a soft (fractional) edge and a central obstruction: weights in [0, 1].
geometry::Map disc() {
  geometry::Map w(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) {
      const double r = std::hypot(kGrid.x_m(ix), kGrid.y_m(iy));
      w(iy, ix) = std::clamp(7.5 - r, 0.0, 1.0) * (r > 1.5 ? 1.0 : 0.0);
    }
  return w;
}

geometry::Map random_map(unsigned seed, double scale) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, scale);
  return geometry::Map::NullaryExpr(kN, kN, [&] { return g(rng); });
}

TEST(ResidualStatistics, PistonRemovedRmsEqualsABruteForceSum) {
  const geometry::Map w = disc();
  const ResidualStatisticsModel model(kGrid, w);
  const geometry::Map q = random_map(1, 100e-9) + 3e-6;  // a large piston on top
  long double sw = 0, swq = 0;
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) sw += w(iy, ix), swq += static_cast<long double>(w(iy, ix)) * q(iy, ix);
  const long double mean = swq / sw;
  long double v = 0;
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) v += w(iy, ix) * (q(iy, ix) - mean) * (q(iy, ix) - mean);
  const double rms = std::sqrt(static_cast<double>(v / sw));
  const ResidualStatistics s = model.compute(q);
  // Tolerance: the double sums lose ~n_pixels eps of the piston (3 um) in the variance.
  const double tol = 1e-9 * rms;
  EXPECT_NEAR(s.piston_m, static_cast<double>(mean), 1e-12 * 3e-6);
  EXPECT_NEAR(s.rms_m, rms, tol);
  EXPECT_DOUBLE_EQ(s.rms_m * s.rms_m, s.variance_m2);
  EXPECT_EQ(model.rms(q), s.rms_m);  // the same sums, the same bits
  EXPECT_NEAR(wavefront_strehl(s.variance_m2, 2.2e-6), std::exp(-std::pow(2 * units::kPi * rms / 2.2e-6, 2)), 1e-12);
}

TEST(ResidualStatistics, RecoversAPlantedPlane) {
  const geometry::Map w = disc();
  const ResidualStatisticsModel model(kGrid, w);
  constexpr double kPiston = 20e-9, kTip = 3e-8, kTilt = -5e-8;  // [m], [rad], [rad]
  geometry::Map q(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) q(iy, ix) = kPiston + kTip * kGrid.x_m(ix) + kTilt * kGrid.y_m(iy);
  const ResidualStatistics s = model.compute(q);
  EXPECT_NEAR(s.tip_rad, kTip, 1e-12 * std::abs(kTip));
  EXPECT_NEAR(s.tilt_rad, kTilt, 1e-12 * std::abs(kTilt));
  // A plane through the weighted centroid's piston: the rms is that of the plane alone.
  EXPECT_GT(s.rms_m, 0.0);
  const ResidualStatistics flat = model.compute(geometry::Map::Constant(kN, kN, kPiston));
  EXPECT_NEAR(flat.rms_m, 0.0, 1e-15);
  EXPECT_NEAR(flat.tip_rad, 0.0, 1e-20);
}

TEST(ResidualStatistics, SizesCheckedAtSetUpAndNanForAWrongMap) {
  EXPECT_THROW(ResidualStatisticsModel(kGrid, geometry::Map::Ones(3, 3)), DimensionMismatch);
  EXPECT_THROW(ResidualStatisticsModel(kGrid, geometry::Map::Zero(kN, kN)), InvalidArgument);
  const ResidualStatisticsModel model(kGrid, disc());
  EXPECT_TRUE(std::isnan(model.compute(geometry::Map::Zero(4, 4)).rms_m));
  EXPECT_TRUE(std::isnan(model.rms(geometry::Map::Zero(4, 4))));
}

TEST(ResidualStatistics, ComputeDoesNotAllocate) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  const ResidualStatisticsModel model(kGrid, disc());
  const geometry::Map q = random_map(2, 1e-7);
  double sum = 0;
  srtc::testing::AllocationWindow window;
  for (int k = 0; k < 10; ++k) sum += model.compute(q).rms_m + model.rms(q);
  EXPECT_EQ(window.close(), 0);
  EXPECT_GT(sum, 0.0);
}

TEST(ResidualStatistics, MetricsFedWithThemEqualTheirOwnPasses) {
  const geometry::Map w = disc();
  const ResidualStatisticsModel model(kGrid, w);
  MetricsOptions o;
  o.psf_size = 64;
  o.n_zernike = 6;
  o.fft_threads = 1;
  MetricsAccumulator own(o, kGrid, w), shared(o, kGrid, w);
  for (unsigned k = 0; k < 12; ++k) {
    const geometry::Map q = random_map(10 + k, 80e-9) + 1e-7 * k;
    own.add(q);
    shared.add(q, model.compute(q));
  }
  const MetricsSummary a = own.summary(), b = shared.summary();
  const auto near = [](double x, double y) { return std::abs(x - y) <= 1e-9 * std::max(std::abs(x), std::abs(y)) + 1e-300; };
  EXPECT_TRUE(near(a.wavefront_rms_nm, b.wavefront_rms_nm)) << a.wavefront_rms_nm << " vs " << b.wavefront_rms_nm;
  EXPECT_TRUE(near(a.strehl_wavefront, b.strehl_wavefront));
  EXPECT_TRUE(near(a.tt_jitter_wf_mas, b.tt_jitter_wf_mas)) << a.tt_jitter_wf_mas << " vs " << b.tt_jitter_wf_mas;
  EXPECT_TRUE(near(a.strehl_peak, b.strehl_peak));
  ASSERT_EQ(a.zernike_rms_nm.size(), b.zernike_rms_nm.size());
  for (std::size_t j = 1; j < a.zernike_rms_nm.size(); ++j) EXPECT_TRUE(near(a.zernike_rms_nm[j], b.zernike_rms_nm[j])) << j;
}

}  // namespace
}  // namespace srtc::metrics
