// Streaming metrics on synthetic residuals with known answers (issue 5 item 5).
#include "srtc/metrics/metrics_accumulator.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <random>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/metrics/zernike.hpp"

#include "testing/allocation_counter.hpp"

namespace srtc::metrics {
namespace {
constexpr int kN = 40;
constexpr double kPixel_m = 0.4;
constexpr double kRadius_m = 7.6;  // outer radius of the test pupil
constexpr double kObstruction_m = 2.0;
const geometry::SquareGrid kGrid{kN, kPixel_m};

// Annulus cut into 4 fragments by a cross of zero-transmission pixels along x = 0 and y = 0
// (pixel centres at +-0.2 m are zeroed: columns/rows 19 and 20).
geometry::Map test_pupil() {
  geometry::Map t(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) {
      const double x = kGrid.x_m(ix), y = kGrid.y_m(iy), r = std::hypot(x, y);
      t(iy, ix) = (r <= kRadius_m && r >= kObstruction_m && std::abs(x) > kPixel_m && std::abs(y) > kPixel_m) ? 1.0 : 0.0;
    }
  return t;
}

MetricsOptions small_options() {
  MetricsOptions o;
  o.psf_size = 128;
  o.n_zernike = 10;
  o.zernike_radius_m = kRadius_m;
  return o;
}

TEST(MetricsAccumulator, FlatWavefrontGivesStrehlOneAndZeroTvc) {
  const auto pupil = test_pupil();
  MetricsAccumulator acc(small_options(), kGrid, pupil);
  ASSERT_EQ(acc.summary().fragments.size(), 0u);
  for (int k = 0; k < 5; ++k) acc.add(geometry::Map::Constant(kN, kN, 123e-9));  // a piston is flat
  const auto s = acc.summary();
  EXPECT_EQ(s.n_frames, 5);
  // float FFT of (sum w) ~ 1e3 terms: relative round-off ~ sqrt(1e3) 6e-8.
  EXPECT_NEAR(s.strehl_peak, 1.0, 1e-5);
  EXPECT_DOUBLE_EQ(s.strehl_wavefront, 1.0);
  EXPECT_NEAR(s.wavefront_rms_nm, 0.0, 1e-9);
  EXPECT_EQ(s.tvc_nocor_map.maxCoeff(), 0.0);
  EXPECT_EQ(s.tvc_icor_map.maxCoeff(), 0.0);
  for (double v : s.tvc.nocor_max) EXPECT_EQ(v, 0.0);
  for (double v : s.tvc.icor_max) EXPECT_EQ(v, 0.0);
  EXPECT_NEAR(s.tt_jitter_wf_mas, 0.0, 1e-9);
  EXPECT_NEAR(s.tt_jitter_psf_mas, 0.0, 1e-6);
  ASSERT_EQ(s.fragments.size(), 4u);
  for (const auto& f : s.fragments) EXPECT_NEAR(f.piston_mean_nm, 0.0, 1e-6);
  // Raw contrast at the centre is the normalised peak.
  EXPECT_NEAR(s.tvc.raw_contrast[0], 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(s.psf_pixel_mas, 3.7e-6 / (128 * kPixel_m) * units::kRadToMas);
}

TEST(MetricsAccumulator, PistonOnOnePetalGivesThatPetalsPiston) {
  const auto pupil = test_pupil();
  MetricsAccumulator acc(small_options(), kGrid, pupil);
  const auto& labels = acc.fragment_labels();
  const double p_m = 50e-9;
  const geometry::Map res = p_m * (labels == 2).cast<double>();
  for (int k = 0; k < 3; ++k) acc.add(res);
  const auto s = acc.summary();
  ASSERT_EQ(s.fragments.size(), 4u);
  const double w2 = (labels == 2).cast<double>().sum(), sw = pupil.sum();
  const double global_nm = p_m * 1e9 * w2 / sw;  // the removed global piston
  for (int f = 0; f < 4; ++f) {
    EXPECT_NEAR(s.fragments[f].piston_mean_nm, (f == 1 ? 50.0 : 0.0) - global_nm, 1e-9) << f;
    EXPECT_NEAR(s.fragments[f].piston_rms_nm, 0.0, 1e-9);
    EXPECT_NEAR(s.fragments[f].tip_mean_mas, 0.0, 1e-9);
    EXPECT_NEAR(s.fragments[f].tilt_mean_mas, 0.0, 1e-9);
  }
  EXPECT_NEAR(s.fragments[1].piston_mean_nm - s.fragments[0].piston_mean_nm, 50.0, 1e-9);
  // Raster order: fragment 1 is bottom-left (first row met is y < 0, then x < 0).
  EXPECT_LT(s.fragments[0].centroid_x_m, 0.0);
  EXPECT_LT(s.fragments[0].centroid_y_m, 0.0);
  EXPECT_GT(s.fragments[1].centroid_x_m, 0.0);
  EXPECT_LT(s.fragments[1].centroid_y_m, 0.0);
  EXPECT_GT(s.fragments[3].centroid_y_m, 0.0);
  // The wavefront rms of a two-level map: p sqrt(f (1 - f)), f = w2 / sw.
  EXPECT_NEAR(s.wavefront_rms_nm, 50.0 * std::sqrt(w2 / sw * (1.0 - w2 / sw)), 1e-9);
}

TEST(MetricsAccumulator, StaticZernikeGivesItsCoefficient) {
  const auto pupil = test_pupil();
  for (int j : {4, 5, 7, 10}) {
    MetricsAccumulator acc(small_options(), kGrid, pupil);
    const double a_m = 30e-9;
    const geometry::Map res = a_m * zernike_map(j, kGrid, kRadius_m, false) + 7e-9 * zernike_map(2, kGrid, kRadius_m, false);
    acc.add(res);
    acc.add(res);
    const auto s = acc.summary();
    ASSERT_EQ(s.zernike_mean_nm.size(), 10u);
    for (int i = 2; i <= 10; ++i) {
      const double expect = (i == j ? 30.0 : 0.0) + (i == 2 ? 7.0 : 0.0);
      EXPECT_NEAR(s.zernike_mean_nm[i - 1], expect, 1e-9) << "j " << j << " coefficient " << i;
      EXPECT_NEAR(s.zernike_rms_nm[i - 1], 0.0, 1e-9);
    }
  }
}

TEST(MetricsAccumulator, TiltOfKnownRmsGivesThatJitter) {
  const auto pupil = test_pupil();
  MetricsAccumulator acc(small_options(), kGrid, pupil);
  // Tilt vector of constant length A rotating in angle: |t - <t>| = A every frame, so the
  // jitter (rms) and its 90 % quantile are both A.
  const double lambda_over_d = 3.7e-6 / (2.0 * kRadius_m);
  const double a_rad = 0.3 * lambda_over_d;
  const int frames = 24;
  geometry::Map res(kN, kN);
  for (int k = 0; k < frames; ++k) {
    const double ph = 2.0 * units::kPi * k / frames;
    const double tx = a_rad * std::cos(ph), ty = a_rad * std::sin(ph);
    for (int ix = 0; ix < kN; ++ix)
      for (int iy = 0; iy < kN; ++iy) res(iy, ix) = tx * kGrid.x_m(ix) + ty * kGrid.y_m(iy);
    acc.add(res);
  }
  const auto s = acc.summary();
  const double a_mas = a_rad * units::kRadToMas;
  EXPECT_NEAR(s.tt_jitter_wf_mas, a_mas, 1e-9 * a_mas);
  EXPECT_NEAR(s.tt_q90_wf_mas, a_mas, 1e-9 * a_mas);
  // The PSF centroid follows the mean wavefront gradient; on a finite PSF array the
  // diffraction halo wraps around, biasing it by a few percent at 0.3 lambda/D.
  EXPECT_NEAR(s.tt_jitter_psf_mas, a_mas, 0.05 * a_mas);
  EXPECT_NEAR(s.tt_q90_psf_mas, a_mas, 0.05 * a_mas);
  // Per fragment the tilt is the same plane: tip rms over time = A / sqrt(2).
  for (const auto& f : s.fragments) EXPECT_NEAR(f.tip_rms_mas, a_mas / std::sqrt(2.0), 1e-6 * a_mas);
  // Tip-tilt moves the PSF: TVC is no longer zero.
  EXPECT_GT(s.tvc.nocor_max[2], 0.0);
}

TEST(MetricsAccumulator, MarechalForSmallRandomResiduals) {
  const auto pupil = test_pupil();
  MetricsOptions o = small_options();
  MetricsAccumulator acc(o, kGrid, pupil);
  std::mt19937_64 rng(3);
  const double sigma_rad = 0.2;
  std::normal_distribution<double> g(0.0, sigma_rad * o.wavelength_m / (2.0 * units::kPi));
  const int frames = 40;
  geometry::Map res(kN, kN);
  for (int k = 0; k < frames; ++k) {
    for (Eigen::Index i = 0; i < res.size(); ++i) res.data()[i] = g(rng);
    acc.add(res);
  }
  const auto s = acc.summary();
  const double n_pix = pupil.sum();
  const double sr = std::exp(-sigma_rad * sigma_rad);
  // Per pixel independent phases: E|sum w e^(i phi)|^2 / (sum w)^2 = SR + (1 - SR) / N_pix,
  // frame-to-frame relative scatter sqrt(2 (1 - SR) / N_pix); 4 standard errors.
  const double tol = 4.0 * std::sqrt(2.0 * (1.0 - sr) / n_pix / frames) + (1.0 - sr) / n_pix;
  EXPECT_NEAR(s.strehl_peak, s.strehl_wavefront + (1.0 - sr) / n_pix, tol);
  EXPECT_NEAR(s.strehl_wavefront, sr, 4.0 * 2.0 * sigma_rad * sigma_rad * std::sqrt(2.0 / n_pix / frames));
}

TEST(MetricsAccumulator, ModalAccumulation) {
  MetricsAccumulator acc(small_options(), kGrid, test_pupil());
  acc.add_modal(Eigen::Vector2d(1.0, -2.0));
  acc.add_modal(Eigen::Vector2d(3.0, -2.0));
  const auto s = acc.summary();
  EXPECT_NEAR(s.modal_mean[0], 2.0, 1e-14);
  EXPECT_NEAR(s.modal_variance[0], 1.0, 1e-14);
  EXPECT_NEAR(s.modal_variance[1], 0.0, 1e-14);
  EXPECT_NEAR(s.modal_mean_square[0], 5.0, 1e-14);
  EXPECT_THROW(acc.add_modal(Eigen::Vector3d::Zero()), DimensionMismatch);
}

TEST(MetricsAccumulator, RejectsBadInputs) {
  MetricsOptions o = small_options();
  o.psf_size = 20;  // smaller than the pupil grid
  EXPECT_THROW(MetricsAccumulator(o, kGrid, test_pupil()), InvalidArgument);
  o.psf_size = 7;
  EXPECT_THROW(MetricsAccumulator(o, kGrid, test_pupil()), ConfigError);
  MetricsAccumulator acc(small_options(), kGrid, test_pupil());
  EXPECT_THROW(acc.add(geometry::Map::Zero(3, 3)), DimensionMismatch);
}

// Once disabled: add() intermittently made one or two allocations per call on the calling
// thread. The cause was FFTW's buffered solvers (they malloc a scratch buffer inside every
// execution), which FFTW_MEASURE picked or not by timing; the PSF plans now exclude them
// (linalg::FftAllocation::kNone).
TEST(MetricsAccumulator, AddDoesNotAllocateAfterReserve) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  MetricsOptions o = small_options();
  o.fft_threads = 1;  // threaded FFTW may start a pool worker (an allocation) under load
  MetricsAccumulator acc(o, kGrid, test_pupil());
  acc.reserve(20);
  geometry::Map res = 1e-8 * zernike_map(5, kGrid, kRadius_m, false);
  acc.add(res);
  srtc::testing::AllocationWindow window;
  for (int k = 0; k < 10; ++k) acc.add(res);
  EXPECT_EQ(window.close(), 0);
  EXPECT_EQ(acc.n_frames(), 11);
}

}  // namespace
}  // namespace srtc::metrics
