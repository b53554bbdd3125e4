// Atmosphere: options, frozen flow (v dt per frame, axis and diagonal directions, sub-pixel
// steps), and the OPD statistics of the summed layers against von Karman at the line-of-sight r0.
#include "srtc/atmos/atmosphere.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <vector>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"

#include "testing/allocation_counter.hpp"

namespace srtc::atmos {
namespace {
constexpr int kN = 33;  // odd: pixel centres on integer screen coordinates (no interpolation)
constexpr double kPixel_m = 0.25;
constexpr double kDt_s = 1e-3;

AtmosphereOptions one_layer(double dir_deg, double speed_m_s) {
  AtmosphereOptions o;
  o.n_layers = 1;
  o.wind_directions_deg = {dir_deg};
  o.wind_speeds_m_s = {speed_m_s};
  o.stencil_depth_m = 4.0;
  return o;
}

// Max |a(iy, ix) - b(iy - dy, ix - dx)| over the overlap, relative to the rms of b.
double shifted_difference(const geometry::Map& a, const geometry::Map& b, int dx, int dy) {
  double m = 0.0;
  for (int ix = std::max(0, dx); ix < kN + std::min(0, dx); ++ix)
    for (int iy = std::max(0, dy); iy < kN + std::min(0, dy); ++iy)
      m = std::max(m, std::abs(a(iy, ix) - b(iy - dy, ix - dx)));
  return m / std::sqrt(b.square().mean());
}

TEST(Atmosphere, OptionsAndLayers) {
  AtmosphereOptions o;
  Problems p;
  o.validate(p, "atmosphere");
  EXPECT_TRUE(p.empty()) << p.to_string();
  EXPECT_DOUBLE_EQ(o.r0_zenith_m(), 0.157);
  const auto l = o.layers();
  ASSERT_EQ(l.size(), 35u);
  EXPECT_NEAR(l[0].height_m, 30.0 / std::cos(units::deg_to_rad(30.0)), 1e-9);
  EXPECT_NEAR(l[0].wind_speed_m_s, 5.5 * 1.052, 1e-12);
  o.scale_wind = false;
  EXPECT_NEAR(o.layers()[0].wind_speed_m_s, 5.5, 1e-12);
  o.profile = ProfileName::kQ4;
  EXPECT_DOUBLE_EQ(o.r0_zenith_m(), 0.097);
  o.wind_directions_deg = {1.0, 2.0};
  o.n_layers = 0;
  o.zenith_deg = 95.0;
  Problems q;
  o.validate(q, "atmosphere");
  EXPECT_EQ(q.size(), 3u) << q.to_string();
  EXPECT_THROW(o.layers(), InvalidArgument);
}

TEST(Atmosphere, FrozenFlowMovesByVdtPerFrame) {
  const geometry::SquareGrid grid{kN, kPixel_m};
  const double v_px = kPixel_m / kDt_s;  // one pixel per frame
  struct Case {
    double dir_deg, speed_m_s;
    int frames, dx, dy;
  };
  for (const Case& c : {Case{0.0, v_px, 5, 5, 0}, Case{90.0, v_px, 3, 0, 3}, Case{180.0, 2.0 * v_px, 4, -8, 0},
                        Case{45.0, std::sqrt(2.0) * v_px, 4, 4, 4}, Case{0.0, 0.25 * v_px, 8, 2, 0}}) {
    Atmosphere atm(one_layer(c.dir_deg, c.speed_m_s), grid, kDt_s);
    const geometry::Map first = atm.opd();
    for (int f = 0; f < c.frames; ++f) atm.advance();
    EXPECT_NEAR(atm.time_s(), c.frames * kDt_s, 1e-15);
    const geometry::Map later = atm.opd();
    // phi(r, t) = phi(r - v t, 0): equal up to round-off of the interpolation weights.
    EXPECT_LT(shifted_difference(later, first, c.dx, c.dy), 1e-9) << "direction " << c.dir_deg;
    // and it did move: the unshifted maps differ by O(rms).
    EXPECT_GT(shifted_difference(later, first, 0, 0), 1e-3) << "direction " << c.dir_deg;
  }
}

TEST(Atmosphere, OpdStatisticsFollowLineOfSightR0) {
  // Three equivalent layers moving along +x, +y and -x; frames 2 m apart (8 rows of new screen),
  // 240 frames = 480 m per layer, L0 = 5 m for a short test.
  AtmosphereOptions o;
  o.n_layers = 3;
  o.L0_m = 5.0;
  o.stencil_depth_m = 8.0;
  o.wind_directions_deg = {0.0, 90.0, 180.0};
  o.wind_speeds_m_s = {2.0 / 0.1};
  const double dt = 0.1;
  Atmosphere atm(o, {kN, kPixel_m}, dt);
  EXPECT_NEAR(atm.r0_m(), 0.157 * std::pow(std::cos(units::deg_to_rad(30.0)), 0.6), 1e-12);
  const int frames = 240, per_block = 20;
  const std::vector<int> lags = {1, 2, 4, 8};
  std::vector<std::vector<double>> blocks(lags.size());
  std::vector<double> acc(lags.size(), 0.0);
  geometry::Map m(kN, kN);
  for (int f = 1; f <= frames; ++f) {
    atm.advance();
    atm.opd(m);
    for (std::size_t l = 0; l < lags.size(); ++l) {
      const int d = lags[l];
      // Both axes (the layers move along x and y).
      acc[l] += 0.5 * ((m.leftCols(kN - d) - m.rightCols(kN - d)).square().mean() +
                       (m.topRows(kN - d) - m.bottomRows(kN - d)).square().mean());
    }
    if (f % per_block == 0)
      for (std::size_t l = 0; l < lags.size(); ++l) {
        blocks[l].push_back(acc[l] / per_block);
        acc[l] = 0.0;
      }
  }
  const double opd_per_rad = units::kR0ReferenceWavelength_m / (2.0 * units::kPi);
  for (std::size_t l = 0; l < lags.size(); ++l) {
    double mean = 0.0, s = 0.0;
    for (double x : blocks[l]) mean += x;
    mean /= blocks[l].size();
    for (double x : blocks[l]) s += (x - mean) * (x - mean);
    const double se = std::sqrt(s / (blocks[l].size() - 1) / blocks[l].size());
    const double th = von_karman_structure_function(lags[l] * kPixel_m, atm.r0_m(), o.L0_m) * opd_per_rad * opd_per_rad;
    EXPECT_NEAR(mean, th, 4.0 * se) << "lag " << lags[l] << " se/th " << se / th;
  }
}

TEST(Atmosphere, AdvanceAndOpdDoNotAllocate) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  AtmosphereOptions o;
  o.n_layers = 4;
  o.stencil_depth_m = 4.0;
  o.wind_speeds_m_s = {3.7 * kPixel_m / kDt_s};  // several new rows per frame
  o.wind_directions_deg = {10.0, 100.0, 200.0, 300.0};
  Atmosphere atm(o, {kN, kPixel_m}, kDt_s);
  geometry::Map m(kN, kN);
  atm.opd(m);
  srtc::testing::AllocationWindow window;
  for (int f = 0; f < 50; ++f) {
    atm.advance();
    atm.opd(m);
  }
  EXPECT_EQ(window.close(), 0);
  EXPECT_GT(m.abs().maxCoeff(), 0.0);
}


TEST(Atmosphere, OpdOnWorkersIsBitIdenticalToTheSerialSumAndAllocatesNothing) {
  AtmosphereOptions o;
  o.n_layers = 5;
  o.stencil_depth_m = 4.0;
  o.wind_speeds_m_s = {3.7 * kPixel_m / kDt_s, 1.3 * kPixel_m / kDt_s, 0.4 * kPixel_m / kDt_s, 2.2 * kPixel_m / kDt_s, 5.1 * kPixel_m / kDt_s};
  o.wind_directions_deg = {10.0, 100.0, 200.0, 300.0, 45.0};
  Atmosphere atm(o, {kN, kPixel_m}, kDt_s);
  geometry::Map serial(kN, kN), parallel(kN, kN);
  for (int workers : {1, 2, 3}) {
    WorkerPool pool(workers);
    for (int f = 0; f < 5; ++f) {
      atm.advance();
      atm.opd(serial);
      parallel.setConstant(1.0);  // overwritten, not added to
      atm.opd(parallel, &pool);
      EXPECT_TRUE((serial == parallel).all()) << workers << " workers, frame " << f;
    }
  }
  atm.opd(parallel, nullptr);
  atm.opd(serial);
  EXPECT_TRUE((serial == parallel).all());
#if SRTC_ALLOCATION_COUNTER_AVAILABLE
  WorkerPool pool(2);
  atm.opd(parallel, &pool);
  srtc::testing::AllocationWindow window(srtc::testing::CountedThreads::kAll);
  for (int f = 0; f < 20; ++f) {
    atm.advance();
    atm.opd(parallel, &pool);
  }
  EXPECT_EQ(window.close(), 0);
#endif
}

}  // namespace
}  // namespace srtc::atmos
