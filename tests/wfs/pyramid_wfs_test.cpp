// Tests of the pyramid WFS model: flat and tilt responses, symmetry, modulation, noise, refusals.
#include "srtc/wfs/pyramid_wfs.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "small_pwfs.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::wfs {
namespace {

/// Relative precision of the single-precision optical model (FFTs of a few thousand points).
constexpr double kFloatTol = 1e-4;

/// OPD of a tilt of t radians along x (t_y along y) on the pupil grid.
geometry::Map tilt(const PyramidWfs& w, double tx_rad, double ty_rad) {
  const auto g = w.pupil_grid();
  geometry::Map m(g.n, g.n);
  for (int ix = 0; ix < g.n; ++ix)
    for (int iy = 0; iy < g.n; ++iy) m(iy, ix) = tx_rad * g.x_m(ix) + ty_rad * g.y_m(iy);
  return m;
}

double lambda_over_d(const PyramidOptions& o) { return o.wavelength_m / o.lambda_over_d_diameter_m; }

/// Signal block b (0 = Sx, 1 = Sy) as an n_sub x n_sub map (0 outside the valid subapertures).
Eigen::ArrayXXd block_map(const PyramidWfs& w, const Eigen::VectorXd& s, int b) {
  const int ns = w.layout().n_sub, nv = w.n_valid_subapertures();
  Eigen::ArrayXXd m = Eigen::ArrayXXd::Zero(ns, ns);
  for (int v = 0; v < nv; ++v) m(w.valid_subaperture_indices()[v] % ns, w.valid_subaperture_indices()[v] / ns) = s[b * nv + v];
  return m;
}

TEST(PyramidWfs, FlatWavefrontGivesZeroSignalAndConservesFlux) {
  const auto o = small_options();
  PyramidWfs w(small_pupil(o), o);
  const geometry::Map flat = geometry::Map::Zero(w.layout().n_pupil, w.layout().n_pupil);
  const Eigen::VectorXd s = w.signals(w.detector_image(flat));
  ASSERT_EQ(s.size(), 2 * w.n_valid_subapertures());
  EXPECT_LT(s.cwiseAbs().maxCoeff(), std::numeric_limits<float>::epsilon());
  // Parseval: the whole output plane holds the incident photons (unit-modulus mask, no stop).
  const double total = w.full_plane_intensity(flat).sum();
  EXPECT_NEAR(total / w.photons_per_frame(), 1.0, kFloatTol);
  // Most of it lands in the four pupil images (the rest is diffraction outside them).
  const double detected = w.detector_image(flat).sum();
  EXPECT_LE(detected, total * (1.0 + kFloatTol));
  EXPECT_GT(detected, 0.9 * total);
  // The four images of a symmetric pupil receive equal flux.
  const auto& img = w.reference_image();
  const int ns = w.layout().n_sub;
  const double q1 = img.block(ns, ns, ns, ns).sum();
  for (int r : {0, ns})
    for (int c : {0, ns}) EXPECT_NEAR(img.block(r, c, ns, ns).sum() / q1, 1.0, kFloatTol);
}

TEST(PyramidWfs, PhotometryFollowsMagnitudeAndArea) {
  auto o = small_options();
  const geometry::Map pupil = small_pupil(o);
  PyramidWfs w(pupil, o);
  const double px = w.layout().pixel_m;
  const double expected = o.noise.zero_point_ph_s_m2 * std::pow(10.0, -0.4 * o.noise.magnitude) *
                          o.noise.throughput * pupil.sum() * px * px / o.frame_rate_hz;
  EXPECT_NEAR(w.photons_per_frame() / expected, 1.0, 1e-12);
  o.noise.magnitude += 2.5;  // 10x fainter
  PyramidWfs faint(pupil, o);
  EXPECT_NEAR(faint.photons_per_frame() * 10.0 / w.photons_per_frame(), 1.0, 1e-12);
}

TEST(PyramidWfs, NoisePerFrameScalesWithMagnitudeAndFrameRate) {
  // The magnitude scenario: photons per frame N = Z 10^(-0.4 m) T A / f_frame, and the noise of a
  // detector pixel of mean n photons has variance F^2 n + RON^2 (Poisson x excess + read noise).
  // The same star at 200 Hz gives 5x the photons of 1 kHz; 2.5 magnitudes fainter 10x fewer.
  auto o = small_options();
  o.noise.magnitude = 11.0;
  o.noise.excess_noise_factor = 2.0;
  o.noise.read_noise_e = 0.3;
  const geometry::Map pupil = small_pupil(o);
  struct Case {
    double magnitude, rate_hz;
  };
  for (const Case& c : {Case{11.0, 1000.0}, Case{11.0, 200.0}, Case{13.5, 200.0}}) {
    o.noise.magnitude = c.magnitude;
    o.frame_rate_hz = c.rate_hz;
    PyramidWfs w(pupil, o);
    const double px = w.layout().pixel_m;
    const double expected = o.noise.zero_point_ph_s_m2 * std::pow(10.0, -0.4 * c.magnitude) * o.noise.throughput *
                            pupil.sum() * px * px / c.rate_hz;
    EXPECT_NEAR(w.photons_per_frame() / expected, 1.0, 1e-12) << c.magnitude << " mag, " << c.rate_hz << " Hz";
    // The noise-free image holds the same fraction of those photons at every flux.
    const Eigen::ArrayXXd& mean = w.reference_image();
    EXPECT_NEAR(mean.sum() / w.photons_per_frame(), w.detector_image(geometry::Map::Zero(pupil.rows(), pupil.cols())).sum() /
                                                        w.photons_per_frame(), 1e-9);
    // Sample variance of the noisy frames against the model, over the lit pixels.
    std::mt19937_64 rng(7);
    constexpr int kFrames = 400;
    double var = 0.0, model = 0.0;
    long n = 0;
    for (int k = 0; k < kFrames; ++k) {
      Eigen::ArrayXXd img = mean;
      w.add_noise(img, rng);
      for (Eigen::Index i = 0; i < img.size(); ++i) {
        if (!(mean(i) > 0.05 * mean.maxCoeff())) continue;
        var += (img(i) - mean(i)) * (img(i) - mean(i));
        model += o.noise.excess_noise_factor * mean(i) + o.noise.read_noise_e * o.noise.read_noise_e;
        ++n;
      }
    }
    ASSERT_GT(n, 1000);
    // n >= 1000 samples: the relative error of a variance estimate is about sqrt(2 / n) < 5 %.
    EXPECT_NEAR(var / model, 1.0, 0.15) << c.magnitude << " mag, " << c.rate_hz << " Hz: " << model / n
                                        << " e-^2 per pixel expected";
  }
  o.noise.magnitude = 11.0;
  o.frame_rate_hz = 1000.0;
  const PyramidWfs fast(pupil, o);
  o.frame_rate_hz = 200.0;
  const PyramidWfs slow(pupil, o);
  EXPECT_NEAR(slow.photons_per_frame() / fast.photons_per_frame(), 5.0, 5e-12);
  EXPECT_NEAR(slow.reference_image().sum() / fast.reference_image().sum(), 5.0, 1e-9);
}

TEST(PyramidWfs, TiltIsLinearWithPositiveSignAndNoCrossSignal) {
  const auto o = small_options();
  PyramidWfs w(small_pupil(o), o);
  const int nv = w.n_valid_subapertures();
  const double t = 0.02 * lambda_over_d(o);  // << modulation radius: slope-sensor regime
  const Eigen::VectorXd sp = w.signals(w.detector_image(tilt(w, t, 0)));
  const Eigen::VectorXd s2 = w.signals(w.detector_image(tilt(w, 2 * t, 0)));
  const Eigen::VectorXd sm = w.signals(w.detector_image(tilt(w, -t, 0)));
  const double mean_sx = sp.head(nv).mean();
  EXPECT_GT(mean_sx, 0.0) << "a positive x tilt (OPD increasing with +x) must give positive Sx";
  const int ns = w.layout().n_sub;
  const Eigen::ArrayXXd px = block_map(w, sp, 0), py = block_map(w, sp, 1);
  const Eigen::ArrayXXd mx = block_map(w, sm, 0), my = block_map(w, sm, 1);
  const double scale = px.abs().maxCoeff();
  double odd = 0.0, cross = 0.0;
  for (int bx = 0; bx < ns; ++bx)
    for (int by = 0; by < ns; ++by) {
      // Mirror x -> -x maps the tilt t to -t: Sx(-t)(x) = -Sx(t)(-x), Sy(-t)(x) = Sy(t)(-x).
      odd = std::max({odd, std::abs(mx(by, bx) + px(by, ns - 1 - bx)), std::abs(my(by, bx) - py(by, ns - 1 - bx))});
      // Mirror y -> -y leaves an x tilt unchanged: Sy is odd in y (no net cross signal).
      cross = std::max(cross, std::abs(py(by, bx) + py(ns - 1 - by, bx)));
    }
  EXPECT_LT(odd, kFloatTol * scale);
  EXPECT_LT(cross, kFloatTol * scale);
  EXPECT_LT(std::abs(sp.tail(nv).mean()), kFloatTol * mean_sx);
  // Linearity: the cubic term of a modulated pyramid is O((t / r_mod)^2) relative, here
  // (0.04 / 3)^2 ~ 2e-4.
  EXPECT_LT((s2 - 2 * sp).head(nv).norm(), 1e-2 * (2 * sp).head(nv).norm());
  // And the same for y.
  const Eigen::VectorXd sy = w.signals(w.detector_image(tilt(w, 0, t)));
  EXPECT_GT(sy.tail(nv).mean(), 0.0);
  EXPECT_NEAR(sy.tail(nv).mean() / mean_sx, 1.0, kFloatTol);
  EXPECT_LT(std::abs(sy.head(nv).mean()), kFloatTol * mean_sx);
}

TEST(PyramidWfs, Rotating90DegreesSwapsSxAndSy) {
  const auto o = small_options();
  PyramidWfs w(small_pupil(o), o);
  const int n = w.layout().n_pupil, ns = w.layout().n_sub;
  // A small smooth, asymmetric OPD.
  const auto g = w.pupil_grid();
  geometry::Map opd(n, n), rot(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      const double x = g.x_m(ix) / 4, y = g.y_m(iy) / 4;
      opd(iy, ix) = 20e-9 * (x + 0.5 * x * y + 0.3 * y * y * y - 0.7 * x * x);
    }
  // Counter-clockwise rotation by 90 degrees: opd'(x, y) = opd(y, -x), i.e. rot(iy, ix) = opd(n-1-ix, iy).
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) rot(iy, ix) = opd(n - 1 - ix, iy);
  const Eigen::VectorXd s = w.signals(w.detector_image(opd));
  const Eigen::VectorXd r = w.signals(w.detector_image(rot));
  const Eigen::ArrayXXd sx = block_map(w, s, 0), sy = block_map(w, s, 1);
  const Eigen::ArrayXXd rx = block_map(w, r, 0), ry = block_map(w, r, 1);
  const double scale = s.cwiseAbs().maxCoeff();
  // Gradients rotate as vectors: (gx, gy) -> (-gy, gx) at the rotated position.
  double err = 0.0;
  for (int bx = 0; bx < ns; ++bx)
    for (int by = 0; by < ns; ++by) {
      err = std::max(err, std::abs(rx(by, bx) + sy(ns - 1 - bx, by)));
      err = std::max(err, std::abs(ry(by, bx) - sx(ns - 1 - bx, by)));
    }
  EXPECT_LT(err, kFloatTol * scale);
}

TEST(PyramidWfs, SensitivityFallsAndLinearRangeGrowsWithModulation) {
  auto o = small_options();
  const geometry::Map pupil = small_pupil(o);
  const double ld = lambda_over_d(o);
  double sensitivity[2], linearity[2];  // linearity = relative deviation from linear
  const double radii[2] = {2.0, 5.0};
  for (int i = 0; i < 2; ++i) {
    o.modulation_radius_lambda_over_d = radii[i];
    PyramidWfs w(pupil, o);
    const int nv = w.n_valid_subapertures();
    const double t = 0.01 * ld, big = 2.0 * ld;
    sensitivity[i] = w.signals(w.detector_image(tilt(w, t, 0))).head(nv).mean() / t;
    // Non-linearity at a large tilt: |response / linear extrapolation - 1| (the geometric optics
    // law (2 / pi) asin(t / r) is super-linear up to t = r, then saturates).
    linearity[i] = std::abs(w.signals(w.detector_image(tilt(w, big, 0))).head(nv).mean() / (sensitivity[i] * big) - 1.0);
  }
  EXPECT_GT(sensitivity[0], sensitivity[1]);
  // Slope-sensor regime: sensitivity ~ 1 / r_mod (Verinaud 2004), so the ratio is near 5 / 2.
  EXPECT_GT(sensitivity[0] / sensitivity[1], 1.5);
  EXPECT_LT(linearity[1], linearity[0]);
  EXPECT_LT(linearity[1], 0.05);
}

TEST(PyramidWfs, ModulationPointsAndFftSizeAreChosenAutomatically) {
  auto o = small_options();
  o.modulation_radius_lambda_over_d = 4.0;
  EXPECT_EQ(resolved_modulation_points(o), 28);  // 4 ceil(2 pi 4 / 4)
  o.modulation_radius_lambda_over_d = 0.0;
  EXPECT_EQ(resolved_modulation_points(o), 1);
  o.modulation_points = 12;
  EXPECT_EQ(resolved_modulation_points(o), 12);
  const PyramidLayout l = make_layout(small_options());
  EXPECT_GE(l.samples_per_lambda_over_d, 2.0);
  EXPECT_GE(2 * l.image_shift, l.n_pupil);               // neighbouring images do not overlap
  EXPECT_GE(l.n_fft - 2 * l.image_shift, l.n_pupil);     // nor do periodic copies
  EXPECT_EQ(l.n_fft % 2, 0);
}

TEST(PyramidWfs, InvalidConfigurationsAreRefusedWithTheirKey) {
  auto o = small_options();
  const geometry::Map pupil = small_pupil(o);
  o.modulation_points = 0;
  try {
    PyramidWfs w(pupil, o);
    FAIL() << "zero modulation points accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("wfs.modulation_points"), std::string::npos) << e.what();
  }
  o = small_options();
  o.fft_size = 40;  // the pupil is 24 px: the four images need >= 48
  try {
    PyramidWfs w(pupil, o);
    FAIL() << "FFT too small accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("wfs.fft_size"), std::string::npos) << e.what();
  }
  o = small_options();
  o.fft_size = 48;
  o.lambda_over_d_diameter_m = 40.0;  // 48 px over 8 m: 1.2 samples per lambda/D
  EXPECT_THROW(PyramidWfs(pupil, o), ConfigError);
  o = small_options();
  EXPECT_THROW(PyramidWfs(geometry::Map::Ones(10, 10), o), DimensionMismatch);
  o.face_shifts_px = {1.0, 2.0};
  EXPECT_THROW(PyramidWfs(pupil, o), ConfigError);
}

TEST(PyramidWfs, FieldStopRemovesLightOutsideIt) {
  auto o = small_options();
  const geometry::Map pupil = small_pupil(o);
  const geometry::Map flat = geometry::Map::Zero(pupil.rows(), pupil.cols());
  o.field_stop = FieldStop::kRound;
  o.field_stop_size_lambda_over_d = 1000.0;  // larger than the computed field: no effect
  PyramidWfs wide(pupil, o);
  EXPECT_NEAR(wide.full_plane_intensity(flat).sum() / wide.photons_per_frame(), 1.0, kFloatTol);
  o.field_stop_size_lambda_over_d = 10.0;
  PyramidWfs narrow(pupil, o);
  const double kept = narrow.full_plane_intensity(flat).sum() / narrow.photons_per_frame();
  EXPECT_LT(kept, 1.0 - 1e-3);
  EXPECT_GT(kept, 0.5);
}

TEST(PyramidWfs, PhotonNoiseHasPoissonStatistics) {
  auto o = small_options();
  o.noise.excess_noise_factor = 1.0;
  o.noise.read_noise_e = 0.0;
  PyramidWfs w(small_pupil(o), o);
  const Eigen::ArrayXXd ref = w.reference_image();
  std::mt19937_64 rng(o.noise.seed);
  constexpr int kFrames = 2000;
  Eigen::ArrayXXd sum = Eigen::ArrayXXd::Zero(ref.rows(), ref.cols()), sum2 = sum;
  for (int f = 0; f < kFrames; ++f) {
    Eigen::ArrayXXd img = ref;
    w.add_noise(img, rng);
    sum += img;
    sum2 += img.square();
  }
  const Eigen::ArrayXXd mean = sum / kFrames;
  const Eigen::ArrayXXd var = (sum2 - kFrames * mean.square()) / (kFrames - 1);
  int tested = 0;
  for (Eigen::Index i = 0; i < ref.size(); ++i) {
    const double lam = ref(i);
    if (lam < 10.0) continue;  // dark pixels: skip (a normal approximation needs counts)
    ++tested;
    // 5 sigma bounds: mean has variance lam / M; the sample variance of a Poisson variable has
    // variance (lam + 2 lam^2) / M.
    EXPECT_LT(std::abs(mean(i) - lam), 5.0 * std::sqrt(lam / kFrames)) << i;
    EXPECT_LT(std::abs(var(i) - lam), 5.0 * std::sqrt((lam + 2 * lam * lam) / kFrames)) << i;
  }
  EXPECT_GT(tested, 100);
}

TEST(PyramidWfs, NoiseVarianceMatchesMonteCarloWithReadAndExcessNoise) {
  auto o = small_options();
  o.normalisation = Normalisation::kIncidentFlux;  // signals linear in the pixels
  o.noise.excess_noise_factor = 2.0;
  o.noise.read_noise_e = 3.0;
  PyramidWfs w(small_pupil(o), o);
  const Eigen::VectorXd predicted = w.noise_variance();
  std::mt19937_64 rng(7);
  constexpr int kFrames = 3000;
  Eigen::VectorXd s1 = Eigen::VectorXd::Zero(w.n_signals()), s2 = s1;
  for (int f = 0; f < kFrames; ++f) {
    Eigen::ArrayXXd img = w.reference_image();
    w.add_noise(img, rng);
    const Eigen::VectorXd s = w.signals(img);
    s1 += s;
    s2 += s.cwiseProduct(s);
  }
  const Eigen::VectorXd var = (s2 - s1.cwiseProduct(s1) / kFrames) / (kFrames - 1);
  // Pooled ratio over all signals: relative standard error sqrt(2 / (M n_signals)).
  const double ratio = (var.array() / predicted.array()).mean();
  EXPECT_NEAR(ratio, 1.0, 5.0 * std::sqrt(2.0 / kFrames));
  // Disabled noise leaves the frame untouched.
  o.noise.enabled = false;
  PyramidWfs quiet(small_pupil(o), o);
  Eigen::ArrayXXd img = quiet.reference_image();
  quiet.add_noise(img, rng);
  EXPECT_EQ((img - quiet.reference_image()).abs().maxCoeff(), 0.0);
}

TEST(PyramidWfs, FullFrameSignalsAreTheNormalisedImages) {
  auto o = small_options();
  o.signal = SignalType::kFullFrame;
  PyramidWfs w(small_pupil(o), o);
  EXPECT_EQ(w.n_signals(), 4 * w.n_valid_subapertures());
  const Eigen::VectorXd raw = w.raw_signals(w.reference_image());
  // Mean-flux normalisation: the four images of a valid subaperture sum to 1 on average.
  const int nv = w.n_valid_subapertures();
  double total = 0.0;
  for (int v = 0; v < nv; ++v) total += raw[v] + raw[nv + v] + raw[2 * nv + v] + raw[3 * nv + v];
  EXPECT_NEAR(total / nv, 1.0, 1e-12);
}

}  // namespace
}  // namespace srtc::wfs

namespace srtc::wfs {
namespace {

// Issue 11: an infinite frame rate or a star with no light made every grid subaperture valid.
TEST(PyramidWfsReliability, ValidSetDependsOnThePupilAndTheThresholdOnly) {
  const auto o = small_options();
  const PyramidWfs reference(small_pupil(o), o);
  const int n_valid = reference.n_valid_subapertures();
  ASSERT_GT(n_valid, 0);
  ASSERT_LT(n_valid, o.grid.n_subapertures * o.grid.n_subapertures);  // the annulus leaves some out
  // Faint, bright, fast, slow: the same set.
  for (const auto& [magnitude, rate_hz] : {std::pair{45.0, 1e6}, std::pair{-25.0, 1e-3}, std::pair{4.5, 1e3}}) {
    PyramidOptions p = o;
    p.noise.magnitude = magnitude;
    p.frame_rate_hz = rate_hz;
    const PyramidWfs w(small_pupil(p), p);
    EXPECT_TRUE((w.valid_subapertures() == reference.valid_subapertures()).all()) << magnitude << " mag, " << rate_hz << " Hz";
  }
  // Photometry that leaves the doubles (0 or inf photons per frame) is refused, naming its keys.
  for (const double rate_hz : {std::numeric_limits<double>::infinity(), 1e-310}) {
    PyramidOptions p = o;
    p.frame_rate_hz = rate_hz;
    try {
      const PyramidWfs w(small_pupil(p), p);
      ADD_FAILURE() << rate_hz << " Hz gave " << w.n_valid_subapertures() << " valid subapertures";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("frame_rate_hz"), std::string::npos) << e.what();
    }
  }
  PyramidOptions dark = o;
  dark.noise.magnitude = -30.0;
  dark.frame_rate_hz = 1e-300;  // each key in range; 1.9e9 x 10^12 x ... / 1e-300 photons overflow
  EXPECT_THROW(PyramidWfs(small_pupil(dark), dark), InvalidArgument);
}

}  // namespace
}  // namespace srtc::wfs
