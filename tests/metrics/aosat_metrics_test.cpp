// AOSAT parity block (issue 12): known answers on cubes the test makes.
#include "srtc/metrics/aosat_metrics.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/fragments.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/metrics/zernike.hpp"

namespace srtc::metrics {
namespace {
constexpr int kN = 64;
constexpr double kPixel_m = 0.6;
constexpr double kLambda_m = 3.7e-6;
const geometry::SquareGrid kGrid{kN, kPixel_m};
constexpr double kRadToMas = 180.0 / units::kPi * 3600.0 * 1000.0;

/// Disk of diameter 64 px, optionally with a central obstruction and a one-pixel cross of
/// spiders two pixels wide along the rows/columns through the centre (4 fragments, symmetric
/// under x -> -x, y -> -y and x <-> y).
geometry::Map pupil(bool obstructed_with_spiders) {
  geometry::Map t = geometry::Map::Zero(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) {
      const double x = kGrid.x_m(ix), y = kGrid.y_m(iy), r = std::hypot(x, y);
      bool in = r <= 0.5 * kN * kPixel_m;
      if (obstructed_with_spiders) in = in && r >= 6.0 && std::abs(x) > kPixel_m && std::abs(y) > kPixel_m;
      t(iy, ix) = in ? 1.0 : 0.0;
    }
  return t;
}

AosatOptions options(int psf_size = 256) {
  AosatOptions o;
  o.wavelength_m = kLambda_m;
  o.psf_size = psf_size;
  o.zterms = 10;
  o.loop_hz = 500.0;
  return o;
}

/// OPD of a tilt: angle ax along srtc x (columns), ay along srtc y (rows) [rad].
geometry::Map tilt(double ax, double ay) {
  geometry::Map w(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) w(iy, ix) = ax * kGrid.x_m(ix) + ay * kGrid.y_m(iy);
  return w;
}

TEST(AosatMetrics, NumpyInterpTiesTakeTheLastEqualAbscissaAndNanFallsBack) {
  const std::vector<double> xp = {0.0, 1.0, 1.0, 1.0, 2.0, 3.0};
  const std::vector<double> fp = {5.0, 1.0, 2.0, 3.0, 4.0, 6.0};
  EXPECT_EQ(numpy_interp(1.0, xp, fp), 3.0);
  EXPECT_EQ(numpy_interp(1.5, xp, fp), 3.5);
  EXPECT_EQ(numpy_interp(-1.0, xp, fp), 5.0);
  EXPECT_EQ(numpy_interp(9.0, xp, fp), 6.0);
  EXPECT_EQ(numpy_interp(3.0, xp, fp), 6.0);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(std::isnan(numpy_interp(0.0, {0.0, 1.0}, {nan, 1.0})));
  EXPECT_TRUE(std::isnan(numpy_interp(0.5, {0.0, 1.0}, {nan, 1.0})));
}

// Pure tip-tilt of known per-axis jitter: the unbiased estimators recover it (0.2 %); AOSAT's
// plane peak-to-valley is low by its documented bias, bounded by 1.5 / pupildiam.
TEST(AosatMetrics, PureTipTiltCubeOfKnownJitter) {
  const auto t = pupil(true);
  AosatAccumulator acc(options(), kGrid, t);
  const int nf = 40;
  double truth2 = 0;
  const double aspp_rad = kLambda_m / (256 * kPixel_m);
  for (int k = 0; k < nf; ++k) {
    // Per-axis amplitudes 1.5 and 0.9 PSF pixels (well inside the 32 x 32 crop).
    const double ax = 1.5 * aspp_rad * std::cos(0.7 * k + 0.2), ay = 0.9 * aspp_rad * std::sin(1.3 * k + 0.5);
    truth2 += ax * ax + ay * ay;
    acc.add(tilt(ax, ay));
  }
  const double truth_mas = std::sqrt(truth2 / nf) * kRadToMas;
  const auto s = acc.summary();
  EXPECT_EQ(s.pupildiam_px, kN);
  EXPECT_NEAR(s.aspp_arcsec * 1e3, aspp_rad * kRadToMas, 1e-9);
  EXPECT_NEAR(s.unbiased.ttjit_wf_grad_mas / truth_mas, 1.0, 1e-9);
  EXPECT_NEAR(s.unbiased.ttjit_wf_pistfree_mas / truth_mas, 1.0, 1e-9);
  EXPECT_NEAR(s.unbiased.ttjit_psf_circ_mas / truth_mas, 1.0, 1e-9);
  std::printf("tt truth %.9g mas: gauss %.9g circ %.9g grad %.9g pistfree %.9g aosat-wf %.9g\n", truth_mas, s.ttjit_psf_mas, s.unbiased.ttjit_psf_circ_mas, s.unbiased.ttjit_wf_grad_mas, s.unbiased.ttjit_wf_pistfree_mas, s.ttjit_wf_mas);
  EXPECT_NEAR(s.ttjit_psf_mas / truth_mas, 1.0, 1e-6) << "Gaussian fit";
  EXPECT_EQ(s.gauss_fit_failures, 0);
  const double r = s.ttjit_wf_mas / truth_mas;
  EXPECT_LT(r, 1.0);
  EXPECT_GT(r, 1.0 - 1.5 / kN);
  // FRG of a pure tilt: every fragment has the tilt in it.
  ASSERT_EQ(s.frg.size(), 4u);
  for (const auto& f : s.frg) EXPECT_GT(f.ttx_std_mas, 0.1);
}

// A tilt along AOSAT's x (rows) alone: the peak-to-valley spans pupildiam - 1 pixel centres, so
// AOSAT's magnitude is exactly (pupildiam - 1) / pupildiam of the tilt.
TEST(AosatMetrics, AxisTiltGivesThePeakToValleyBiasExactly) {
  const auto t = pupil(false);
  AosatAccumulator acc(options(), kGrid, t);
  double truth2 = 0;
  std::vector<double> mags;
  for (int k = 0; k < 20; ++k) {
    const double ay = 1e-8 * (k - 7.5);
    truth2 += ay * ay;
    mags.push_back(std::abs(ay) * kRadToMas);
    acc.add(tilt(0.0, ay));
  }
  const auto s = acc.summary();
  const double truth_mas = std::sqrt(truth2 / 20);
  EXPECT_NEAR(s.ttjit_wf_mas / (truth_mas * kRadToMas), (kN - 1.0) / kN, 1e-9);
  std::sort(mags.begin(), mags.end());
  EXPECT_NEAR(s.ttq90_wf_mas / mags[18], (kN - 1.0) / kN, 1e-9);  // element int(0.9 * 20) = 18
  EXPECT_NEAR(s.unbiased.ttq90_wf_grad_mas / mags[18], 1.0, 1e-9);
}

// One fragment stepped by a piston: AOSAT's plane fit sees a tilt of exactly the plane that the
// least squares over the pupil implies; the piston-free tilt does not move.
TEST(AosatMetrics, PetalStepMovesThePlaneFitNotThePistonFreeTilt) {
  const auto t = pupil(true);
  AosatAccumulator acc(options(), kGrid, t);
  const Eigen::ArrayXXi labels = geometry::label_fragments(t, 0.5);
  const double step_m = 200e-9;
  const geometry::Map w = step_m * (labels == 1).cast<double>();
  for (int k = 0; k < 10; ++k) acc.add(w * (1.0 + 0.1 * k));
  const auto s = acc.summary();
  // The implied plane: least squares of the step over the pupil pixels (AOSAT x = rows).
  std::vector<Eigen::Vector3d> rows;
  std::vector<double> values;
  for (int iy = 0; iy < kN; ++iy)
    for (int ix = 0; ix < kN; ++ix)
      if (t(iy, ix) != 0) rows.emplace_back(kGrid.y_m(iy), kGrid.x_m(ix), 1.0), values.push_back(w(iy, ix));
  Eigen::MatrixXd A(rows.size(), 3);
  Eigen::VectorXd b(rows.size());
  for (std::size_t i = 0; i < rows.size(); ++i) A.row(i) = rows[i].transpose(), b[i] = values[i];
  const Eigen::Vector3d c = A.householderQr().solve(b);  // OPD plane [m]
  double pmax = -1e300, pmin = 1e300;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const double p = A.row(i).dot(c);
    pmax = std::max(pmax, p), pmin = std::min(pmin, p);
  }
  double expected2 = 0, grad2 = 0;
  for (int k = 0; k < 10; ++k) {
    const double f = 1.0 + 0.1 * k;
    expected2 += std::pow(f * (pmax - pmin) / (kN * kPixel_m) * kRadToMas, 2);
    grad2 += std::pow(f * std::hypot(c[0], c[1]) * kRadToMas, 2);
  }
  EXPECT_GT(s.ttjit_wf_mas, 1.0);
  EXPECT_NEAR(s.ttjit_wf_mas / std::sqrt(expected2 / 10), 1.0, 1e-9);
  EXPECT_NEAR(s.unbiased.ttjit_wf_grad_mas / std::sqrt(grad2 / 10), 1.0, 1e-9);
  EXPECT_LT(s.unbiased.ttjit_wf_pistfree_mas, 1e-9);
  // FRG in label order: the stepped fragment carries the step minus the global piston.
  ASSERT_EQ(s.frg.size(), 4u);
  const double n1 = (labels == 1).count(), nall = (t != 0).count();
  double mean_f = 0, sq_f = 0;
  for (int k = 0; k < 10; ++k) mean_f += 1.0 + 0.1 * k, sq_f += std::pow(1.0 + 0.1 * k, 2);
  mean_f /= 10, sq_f /= 10;
  const double std_f = std::sqrt(sq_f - mean_f * mean_f);
  EXPECT_NEAR(s.frg[0].pist_mean_nm, step_m * 1e9 * mean_f * (1.0 - n1 / nall), 1e-7);
  EXPECT_NEAR(s.frg[1].pist_mean_nm, -step_m * 1e9 * mean_f * n1 / nall, 1e-7);
  EXPECT_NEAR(s.frg[0].pist_std_nm, step_m * 1e9 * std_f * (1.0 - n1 / nall), 1e-7);
  for (const auto& f : s.frg) {
    EXPECT_NEAR(f.ttx_mean_mas, 0.0, 1e-9);
    EXPECT_NEAR(f.tty_std_mas, 0.0, 1e-9);
  }
}

// Static Noll Z6 of known coefficient on an obstructed pupil with spiders: the orthonormalised
// coefficient k = 5 is the pupil rms of the mode (the 90-degree symmetric pupil keeps Z6
// orthogonal to Z1..Z5), every other mode is 0, and the stds are 0.
TEST(AosatMetrics, StaticZ6OnObstructedPupilGivesItsPupilRms) {
  const auto t = pupil(true);
  AosatAccumulator acc(options(), kGrid, t);
  const geometry::Map z6 = zernike_map(6, kGrid, 0.5 * kN * kPixel_m, false);
  const double a_m = 50e-9;
  for (int k = 0; k < 3; ++k) acc.add(a_m * z6);
  const auto s = acc.summary();
  double s2 = 0, s1 = 0, n = 0;
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy)
      if (t(iy, ix) != 0) s2 += z6(iy, ix) * z6(iy, ix), s1 += z6(iy, ix), ++n;
  EXPECT_NEAR(s1 / n, 0.0, 1e-12);
  const double rms_nm = a_m * 1e9 * std::sqrt(s2 / n);
  ASSERT_EQ(s.modes_mean_nm.size(), 10u);
  EXPECT_NEAR(s.modes_mean_nm[5], rms_nm, 1e-9 * rms_nm);
  for (int k = 0; k < 10; ++k) {
    if (k != 5) {
      EXPECT_NEAR(s.modes_mean_nm[k], 0.0, 1e-9) << k;
    }
    EXPECT_NEAR(s.modes_std_nm[k], 0.0, 1e-9) << k;
  }
  // Z5 (k = 4) is the sin 2 theta mode: a static Z5 lands on k = 4, with the same sign.
  AosatAccumulator acc5(options(), kGrid, t);
  acc5.add(a_m * zernike_map(5, kGrid, 0.5 * kN * kPixel_m, false));
  EXPECT_GT(acc5.summary().modes_mean_nm[4], 0.9 * rms_nm);
}

// A static cube: the TVC and its min/max are exactly 0 wherever AOSAT's trailing 50-pixel window
// has a value, and null (NaN) inside it (sepvec 0..4 PSF pixels); the correlation time is 0.
TEST(AosatMetrics, StaticCubeGivesZeroTvcAndNullInsideTheWindow) {
  const auto t = pupil(true);
  AosatAccumulator acc(options(), kGrid, t);
  const geometry::Map w = 30e-9 * zernike_map(7, kGrid, 0.5 * kN * kPixel_m, false);
  for (int k = 0; k < 5; ++k) acc.add(w);
  const auto s = acc.summary();
  for (const AosatTvc* c : {&s.tvc_nocor, &s.tvc_icor}) {
    ASSERT_EQ(c->sepvec_arcsec.size(), 50u);
    for (int k = 0; k < 50; ++k) {
      EXPECT_NEAR(c->sepvec_arcsec[k], k * s.aspp_arcsec, 1e-15);
      if (k < 5) {
        EXPECT_TRUE(std::isnan(c->tvc_ctrstmean[k]) && std::isnan(c->raw_ctrstmax[k])) << k;
      } else {
        EXPECT_EQ(c->tvc_ctrstmean[k], 0.0) << k;
        EXPECT_EQ(c->tvc_ctrstmin[k], 0.0) << k;
        EXPECT_EQ(c->tvc_ctrstmax[k], 0.0) << k;
        EXPECT_GT(c->raw_ctrstmean[k], 0.0) << k;
        EXPECT_LE(c->raw_ctrstmin[k], c->raw_ctrstmean[k]);
        EXPECT_GE(c->raw_ctrstmax[k], c->raw_ctrstmean[k]);
      }
    }
    EXPECT_EQ(c->estim_corr_time_ms, 0.0);
  }
  EXPECT_EQ(s.ttjit_wf_mas, s.ttq90_wf_mas);  // every frame the same
}

// A flat wavefront: both Strehls 1, std 0; a varying one: TVC > 0 and a correlation time.
TEST(AosatMetrics, StrehlsAndCorrelationTime) {
  const auto t = pupil(true);
  {
    AosatAccumulator acc(options(), kGrid, t);
    for (int k = 0; k < 3; ++k) acc.add(geometry::Map::Constant(kN, kN, 7e-9));
    const auto s = acc.summary();
    EXPECT_NEAR(s.s_psf, 1.0, 1e-12);
    EXPECT_EQ(s.s_wf, 1.0);
    EXPECT_NEAR(s.std_wf_nm, 0.0, 1e-12);
  }
  AosatAccumulator acc(options(128), kGrid, t);
  const geometry::Map z4 = zernike_map(4, kGrid, 0.5 * kN * kPixel_m, false);
  const int nf = 60;
  double sr = 0, sd = 0;
  for (int k = 0; k < nf; ++k) {
    // A slowly varying defocus: correlated over several frames.
    const double a = 40e-9 * std::sin(2 * units::kPi * k / 25.0);
    const geometry::Map w = a * z4;
    acc.add(w);
    double s1 = 0, s2 = 0, n = 0;
    for (int i = 0; i < w.size(); ++i)
      if (t.data()[i] != 0) s1 += w.data()[i], s2 += w.data()[i] * w.data()[i], ++n;
    const double sig_m = std::sqrt(s2 / n - (s1 / n) * (s1 / n)), sig = sig_m * 2 * units::kPi / kLambda_m;
    sr += std::exp(-sig * sig), sd += sig_m * 1e9;
  }
  const auto s = acc.summary();
  EXPECT_NEAR(s.s_wf, sr / nf, 1e-12);
  EXPECT_NEAR(s.std_wf_nm, sd / nf, 1e-9);
  EXPECT_LT(s.s_psf, 1.0);
  EXPECT_GT(s.tvc_nocor.tvc_ctrstmean[10], 0.0);
  EXPECT_GT(s.tvc_icor.tvc_ctrstmean[10], 0.0);
  // acf of a sinusoid of period 25 frames falls below its 95 % band after a few frames: > 0, < period.
  EXPECT_GT(s.tvc_nocor.estim_corr_time_ms, 0.0);
  EXPECT_LT(s.tvc_nocor.estim_corr_time_ms, 25.0 / 500.0 * 1000.0);
}

TEST(AosatMetrics, RejectsBadOptions) {
  AosatOptions o = options();
  o.psf_size = 30;
  EXPECT_THROW(AosatAccumulator(o, kGrid, pupil(false)), ConfigError);
  o = options();
  o.loop_hz = 0;
  EXPECT_THROW(AosatAccumulator(o, kGrid, pupil(false)), ConfigError);
  AosatAccumulator acc(options(), kGrid, pupil(false));
  EXPECT_THROW(acc.add(geometry::Map::Zero(kN - 1, kN - 1)), DimensionMismatch);
}

// Through MetricsAccumulator (what `srtc analyze` and `srtc validate` run).
TEST(AosatMetrics, MetricsAccumulatorCarriesTheBlock) {
  MetricsOptions o;
  o.psf_size = 128;
  o.n_zernike = 6;
  o.aosat = true;
  MetricsAccumulator acc(o, kGrid, pupil(true));
  acc.add(tilt(1e-8, 0.0));
  const auto s = acc.summary();
  ASSERT_TRUE(s.has_aosat);
  EXPECT_EQ(s.aosat.n_frames, 1);
  EXPECT_EQ(s.aosat.modes_mean_nm.size(), 6u);
  EXPECT_NEAR(s.aosat.unbiased.ttjit_wf_grad_mas, 1e-8 * kRadToMas, 1e-9);
  // psf_size 0: AOSAT's sdim is the grid's side, so a 30-px grid (< the 32-px fit crop) has no block.
  o.psf_size = 0;
  const geometry::SquareGrid small{30, kPixel_m};
  MetricsAccumulator none(o, small, geometry::Map::Ones(30, 30));
  none.add(geometry::Map::Zero(30, 30));
  EXPECT_FALSE(none.summary().has_aosat);
  MetricsAccumulator own(o, kGrid, pupil(true));
  own.add(tilt(1e-8, 0.0));
  ASSERT_TRUE(own.summary().has_aosat);
  EXPECT_EQ(own.summary().aosat.sdim, kN);
}

// srtc analyze runs the AOSAT block on a second thread (MetricsOptions::aosat_concurrent): each
// accumulator sees the same operations in the same order, so every figure equals the serial
// run's exactly, over frames of random tilt and pixel noise.
/// Element-wise equality, NaN equal to NaN (the TVC curves start with NaN inside the window).
bool identical(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!(a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i])))) return false;
  return true;
}

TEST(AosatMetrics, ConcurrentBlockEqualsTheSerialOneExactly) {
  MetricsOptions o;
  o.psf_size = 128;
  o.n_zernike = 6;
  o.aosat = true;
  o.fft_threads = 1;
  MetricsAccumulator serial(o, kGrid, pupil(true));
  o.aosat_concurrent = true;
  MetricsAccumulator concurrent(o, kGrid, pupil(true));
  std::mt19937 rng(11);
  std::normal_distribution<double> g;
  for (int k = 0; k < 40; ++k) {
    geometry::Map w = tilt(2e-8 * g(rng), 2e-8 * g(rng));
    for (Eigen::Index i = 0; i < w.size(); ++i) w.data()[i] += 30e-9 * g(rng);
    serial.add(w);
    concurrent.add(w);
  }
  EXPECT_THROW(concurrent.add(geometry::Map::Zero(3, 3)), DimensionMismatch);
  const auto a = serial.summary(), b = concurrent.summary();
  ASSERT_TRUE(a.has_aosat && b.has_aosat);
  EXPECT_EQ(b.n_frames, 40);
  EXPECT_EQ(b.aosat.n_frames, 40);
  EXPECT_EQ(a.strehl_peak, b.strehl_peak);
  EXPECT_EQ(a.tt_jitter_psf_mas, b.tt_jitter_psf_mas);
  EXPECT_TRUE(identical(a.tvc.nocor_mean, b.tvc.nocor_mean));
  EXPECT_TRUE(identical(a.zernike_rms_nm, b.zernike_rms_nm));
  EXPECT_EQ(a.aosat.s_psf, b.aosat.s_psf);
  EXPECT_EQ(a.aosat.s_wf, b.aosat.s_wf);
  EXPECT_EQ(a.aosat.ttjit_psf_mas, b.aosat.ttjit_psf_mas);
  EXPECT_EQ(a.aosat.ttq90_wf_mas, b.aosat.ttq90_wf_mas);
  EXPECT_EQ(a.aosat.unbiased.ttjit_psf_circ_mas, b.aosat.unbiased.ttjit_psf_circ_mas);
  EXPECT_TRUE(identical(a.aosat.modes_std_nm, b.aosat.modes_std_nm));
  EXPECT_TRUE(identical(a.aosat.tvc_nocor.tvc_ctrstmean, b.aosat.tvc_nocor.tvc_ctrstmean));
  EXPECT_TRUE(identical(a.aosat.tvc_icor.raw_ctrstmean, b.aosat.tvc_icor.raw_ctrstmean));
  EXPECT_EQ(a.aosat.gauss_fit_failures, b.aosat.gauss_fit_failures);
  ASSERT_EQ(a.aosat.frg.size(), b.aosat.frg.size());
  for (std::size_t f = 0; f < a.aosat.frg.size(); ++f) EXPECT_EQ(a.aosat.frg[f].pist_std_nm, b.aosat.frg[f].pist_std_nm);
  EXPECT_GT(a.aosat.s_psf, 0.5);  // a non-trivial cube: Strehl below 1, jitter above 0
  EXPECT_LT(a.aosat.s_psf, 0.999);
  EXPECT_GT(a.aosat.ttjit_psf_mas, 0.0);
}

}  // namespace
}  // namespace srtc::metrics
