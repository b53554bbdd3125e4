// Wind shake from a PSD (srtc/sim/vibrations.hpp; issue 15 item 1): the random-phase synthesis
// has the variance of the PSD's integral and a periodogram that follows the PSD (a one-band PSD
// puts power in that band only), the rescaling gives the asked 2-D rms, bad PSDs are named, and
// the loop adds the series as its tilt frame by frame. (The vibration lines' tests are in
// scenarios_test.cpp.)
#include "srtc/sim/vibrations.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/fft.hpp"
#include "srtc/sim/scenarios.hpp"
#include "srtc/sim/validation.hpp"
#include "testing/small_loop.hpp"

namespace srtc::sim {
namespace {

double variance_of(const std::vector<double>& v) {
  double s = 0, s2 = 0;
  for (double x : v) s += x;
  const double m = s / static_cast<double>(v.size());
  for (double x : v) s2 += (x - m) * (x - m);
  return s2 / static_cast<double>(v.size());
}

/// Trapezoidal integral of the piecewise-linear PSD (exact for the linear interpolation).
double integral_of(const std::vector<double>& f, const std::vector<double>& s) {
  double a = 0;
  for (std::size_t i = 1; i < f.size(); ++i) a += 0.5 * (s[i] + s[i - 1]) * (f[i] - f[i - 1]);
  return a;
}

/// One-sided periodogram 2 |X_j / n|^2 / df of bins j = 1 .. n/2 - 1.
std::vector<double> periodogram(const std::vector<double>& x, double dt) {
  std::vector<std::complex<double>> c(x.begin(), x.end());
  linalg::fft1d(c, linalg::FftDirection::kForward);
  const double n = static_cast<double>(x.size()), df = 1.0 / (n * dt);
  std::vector<double> p(x.size() / 2, 0.0);
  for (std::size_t j = 1; j < p.size(); ++j) p[j] = 2.0 * std::norm(c[j] / n) / df;
  return p;
}

TEST(WindShake, VarianceIsThePsdIntegralAndThePeriodogramFollowsThePsd) {
  // A wind-shake-like shape (the example's: flat to 1 Hz, falling as f^-2 after, cut at 50 Hz),
  // sampled on a log grid of 60 points: the synthesised variance equals the rectangle-rule sum
  // exactly and the trapezoid integral of the given points to the discretisation (~1 %).
  std::vector<double> f, s;
  for (int i = 0; i < 60; ++i) {
    const double fi = 0.05 * std::pow(1000.0, i / 59.0);  // 0.05 .. 50 Hz
    f.push_back(fi);
    s.push_back(1e-15 / (1.0 + fi * fi));                 // rad^2/Hz
  }
  const double dt = 1e-3;
  const int n = 1 << 17;
  std::mt19937_64 rng(3);
  const std::vector<double> x = synthesize_from_psd(f, s, n, dt, rng);
  ASSERT_EQ(x.size(), static_cast<std::size_t>(n));
  const double df = 1.0 / (n * dt);
  double rect = 0;
  for (int j = 1; 2 * j < n; ++j) rect += psd_at(f, s, j * df) * df;
  const double integral = integral_of(f, s);
  std::printf("[ measured ] PSD synthesis: variance %.5g rad^2, rectangle sum %.5g, trapezoid integral %.5g\n",
              variance_of(x), rect, integral);
  EXPECT_NEAR(variance_of(x), rect, 1e-9 * rect);
  EXPECT_NEAR(variance_of(x), integral, 0.03 * integral);
  // The periodogram is the PSD at every bin.
  const std::vector<double> p = periodogram(x, dt);
  double worst = 0;
  for (std::size_t j = 1; j < p.size(); ++j) worst = std::max(worst, std::abs(p[j] - psd_at(f, s, j * df)));
  EXPECT_LT(worst, 1e-9 * s.front());
  // Another seed: other phases, the same variance, a different series.
  std::mt19937_64 rng2(4);
  const std::vector<double> y = synthesize_from_psd(f, s, n, dt, rng2);
  EXPECT_NEAR(variance_of(y), rect, 1e-9 * rect);
  EXPECT_GT(std::abs(y[0] - x[0]) + std::abs(y[100] - x[100]), 0.0);
}

TEST(WindShake, OneBandPsdHasPowerInThatBandOnly) {
  // 1 mas^2/Hz between 10 and 20 Hz, 0 elsewhere (steep edges of 0.01 Hz).
  const double k = 1.0 / (units::kRadToMas * units::kRadToMas);
  const std::vector<double> f = {0.0, 9.99, 10.0, 20.0, 20.01, 500.0};
  const std::vector<double> s = {0.0, 0.0, k, k, 0.0, 0.0};
  const double dt = 1e-3;
  const int n = 20000;  // df = 0.05 Hz
  std::mt19937_64 rng(9);
  const std::vector<double> x = synthesize_from_psd(f, s, n, dt, rng);
  const std::vector<double> p = periodogram(x, dt);
  const double df = 1.0 / (n * dt);
  double in_band = 0, out_band = 0;
  for (std::size_t j = 1; j < p.size(); ++j) {
    const double fj = static_cast<double>(j) * df;
    if (fj >= 9.99 && fj <= 20.01) in_band += p[j] * df;
    else out_band += p[j] * df;
  }
  std::printf("[ measured ] one-band PSD: power in 10-20 Hz %.5g mas^2 (expected 10), outside %.3g mas^2\n",
              in_band / k, out_band / k);
  // The band's integral is 10 mas^2 (10.01 with its edges); the rectangle rule over the bins
  // 10.00 .. 20.00 Hz (201 bins of 0.05 Hz) counts 10.05: within 1 %.
  EXPECT_NEAR(in_band / k, 10.0, 0.1);
  EXPECT_LT(out_band, 1e-12 * in_band);
  EXPECT_NEAR(variance_of(x) / k, in_band / k, 1e-9 * in_band / k);
}

TEST(WindShake, RescalingGivesTheTwoDimensionalRmsAndBadPsdsAreNamed) {
  WindShakeInputs in;
  in.psd.frequency_hz = {0.1, 1.0, 10.0};
  in.psd.psd_x_rad2_per_hz = {1e-15, 1e-15, 1e-17};
  in.psd.psd_y_rad2_per_hz = {2e-15, 2e-15, 2e-17};
  in.n_samples = 4096;
  in.rms_rad = 2.0 / units::kRadToMas;  // 2 mas 2-D
  const WindShakeSeries s = synthesize_windshake(in, 1e-3);
  double v = 0;
  for (std::size_t k = 0; k < s.x_rad.size(); ++k) v += s.x_rad[k] * s.x_rad[k] + s.y_rad[k] * s.y_rad[k];
  EXPECT_NEAR(std::sqrt(v / static_cast<double>(s.x_rad.size())) * units::kRadToMas, 2.0, 1e-12);
  // y has twice the PSD of x: twice the variance after the common rescaling.
  EXPECT_NEAR(variance_of(s.y_rad) / variance_of(s.x_rad), 2.0, 0.3);
  // Bad PSDs: decreasing frequency, negative value, lengths that differ.
  WindShakeInputs bad = in;
  bad.psd.frequency_hz = {1.0, 0.5, 2.0};
  bad.psd.psd_x_rad2_per_hz = {1.0, -1.0, 1.0};
  bad.psd.psd_y_rad2_per_hz = {1.0};
  try {
    synthesize_windshake(bad, 1e-3);
    ADD_FAILURE() << "a bad PSD accepted";
  } catch (const ConfigError& e) {
    const std::string w = e.what();
    for (const char* key : {"validation.windshake_psd.frequency_hz[1]", "validation.windshake_psd.psd_x[1]",
                            "validation.windshake_psd.psd_y"})
      EXPECT_NE(w.find(key), std::string::npos) << key << " missing in " << w;
  }
  // Rescaling a PSD without power in the resolved bins is refused.
  WindShakeInputs dark = in;
  dark.psd.frequency_hz = {600.0, 700.0};
  dark.psd.psd_x_rad2_per_hz = {1.0, 1.0};
  dark.psd.psd_y_rad2_per_hz = {1.0, 1.0};
  EXPECT_THROW(synthesize_windshake(dark, 1e-3), ConfigError);
}

TEST(WindShake, TheLoopAddsTheSeriesAsItsTilt) {
  // Loop open, no turbulence: the residual's plane tip and tilt of frame k are the series' k-th
  // sample (the vibration-line test's reading, vibrations.hpp), on both axes; run k of a
  // multi-seed validation gets windshake_seed + k.
  static const std::unique_ptr<testing::SmallLoop> small = testing::make_small_loop();
  SimOptions o;
  o.n_frames = 200;
  o.warmup_frames = 0;
  o.open_loop_frames = 200;
  o.modal_residuals = false;
  o.thresholds.min_strehl = 0;
  o.thresholds.max_petal_piston_nm = 0;
  o.windshake_rms_mas = 3.0;
  LoopInputs in = small->loop_inputs();
  in.turbulence = false;
  in.open_loop_frames = o.open_loop_frames;
  apply_scenarios(o, in);
  EXPECT_EQ(in.windshake.n_samples, kWindShakeMinSamples);
  in.windshake.psd.frequency_hz = {0.5, 5.0, 50.0};
  in.windshake.psd.psd_x_rad2_per_hz = {1e-14, 1e-15, 1e-17};
  in.windshake.psd.psd_y_rad2_per_hz = {1e-14, 1e-15, 1e-17};
  const WindShakeSeries expected = synthesize_windshake(in.windshake, 1.0 / in.wfs.frame_rate_hz);
  ClosedLoop loop(in);
  const ValidationResult r = run_validation(loop, o, {});
  ASSERT_EQ(r.tip_mas_t.size(), 200u);
  double worst = 0;
  for (std::size_t k = 0; k < r.tip_mas_t.size(); ++k) {
    worst = std::max(worst, std::abs(r.tip_mas_t[k] - expected.x_rad[k] * units::kRadToMas));
    worst = std::max(worst, std::abs(r.tilt_mas_t[k] - expected.y_rad[k] * units::kRadToMas));
  }
  std::printf("[ measured ] wind shake in the open loop: largest |plane tip/tilt - series| %.3g mas\n", worst);
  EXPECT_LT(worst, 1e-6);
  double amplitude = 0;
  for (double v : r.tip_mas_t) amplitude = std::max(amplitude, std::abs(v));
  EXPECT_GT(amplitude, 0.1);  // the series is there
}

}  // namespace
}  // namespace srtc::sim
