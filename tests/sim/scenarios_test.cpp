// Robustness scenarios of a validation (srtc/sim/scenarios.hpp, vibrations.hpp; issue 15 item 1):
// the options' rules name the field, the petal patterns are exact, a small initial petal piston is
// driven back to ~0 by the 16 x 16 sample loop and recorded at the start and the end, a vibration
// line of rms A shows as a tip-tilt jitter of A (pure sine: exactly; damped resonance: its rms and
// lag-1 correlation within the statistics of a long series), and the water-vapour NCPA has the
// requested rms, lies in the span of its Zernikes and has a spectrum falling with radial order.
#include "srtc/sim/scenarios.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/metrics/zernike.hpp"
#include "srtc/sim/validation.hpp"
#include "testing/small_loop.hpp"

namespace srtc::sim {
namespace {

const testing::SmallLoop& small() { return testing::shared_small_loop(); }

using testing::validation_problems;

TEST(Scenarios, DefaultsAreOffAndValid) {
  const SimOptions o;
  EXPECT_EQ(validation_problems(o), "");
  LoopInputs in = small().loop_inputs();
  apply_scenarios(o, in);
  EXPECT_TRUE(in.vibrations.empty());
  EXPECT_TRUE(in.initial_petal_piston_m.empty());
  EXPECT_EQ(in.ncpa_opd_m.size(), 0);
}

TEST(Scenarios, BadOptionsAreRefusedWithTheFieldNamed) {
  SimOptions o;
  o.initial_petal_piston_nm = {10.0, std::nan("")};
  o.initial_petal_pattern = "spiral";
  o.initial_petal = 0;
  o.vibration_frequency_hz = {10.0, -1.0};
  o.vibration_amplitude_mas = {1.0};
  o.vibration_axis = {"x", "z"};
  o.vibration_damping = {0.0, 1.0};
  o.ncpa_water_vapour_rms_nm = -5;
  o.ncpa_water_vapour_n_zernike = 0;
  const std::string all = validation_problems(o);
  for (const char* key :
       {"validation.initial_petal_piston_nm[1]", "validation.initial_petal_pattern", "validation.initial_petal:",
        "validation.vibration_frequency_hz[1]", "validation.vibration_amplitude_mas", "validation.vibration_axis[1]",
        "validation.vibration_damping[1]", "validation.ncpa_water_vapour_rms_nm", "validation.ncpa_water_vapour_n_zernike"})
    EXPECT_NE(all.find(key), std::string::npos) << key << " missing in\n" << all;
  // What needs the pupil or the frame rate: a petal the 6-petal pupil has not, too many pistons,
  // a line above the Nyquist frequency.
  SimOptions petal;
  petal.initial_petal_pattern = "single";
  petal.initial_petal_amplitude_nm = 100;
  petal.initial_petal = 7;
  EXPECT_EQ(validation_problems(petal), "");
  try {
    initial_petal_pistons_m(petal, 6);
    ADD_FAILURE() << "petal 7 of 6 accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("validation.initial_petal"), std::string::npos) << e.what();
  }
  SimOptions list;
  list.initial_petal_piston_nm.assign(7, 1.0);
  EXPECT_THROW(initial_petal_pistons_m(list, 6), ConfigError);
  SimOptions nyquist;
  nyquist.vibration_frequency_hz = {600.0};
  nyquist.vibration_amplitude_mas = {1.0};
  EXPECT_EQ(validation_problems(nyquist), "");
  try {
    vibration_lines(nyquist, 1000.0);
    ADD_FAILURE() << "a 600 Hz line at 1 kHz accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("validation.vibration_frequency_hz[0]"), std::string::npos) << e.what();
  }
}

TEST(Scenarios, PetalPatternsAreExact) {
  SimOptions o;
  o.initial_petal_piston_nm = {5.0};
  o.initial_petal_pattern = "single";
  o.initial_petal = 3;
  o.initial_petal_amplitude_nm = 250.0;
  const std::vector<double> single = initial_petal_pistons_m(o, 6);
  ASSERT_EQ(single.size(), 6u);
  EXPECT_DOUBLE_EQ(single[0], 5e-9);
  EXPECT_DOUBLE_EQ(single[2], 250e-9);
  EXPECT_EQ(single[1], 0.0);
  o.initial_petal_piston_nm.clear();
  o.initial_petal_pattern = "vortex";
  o.initial_petal_amplitude_nm = 600.0;
  const std::vector<double> vortex = initial_petal_pistons_m(o, 6);
  for (int k = 1; k <= 6; ++k) EXPECT_NEAR(vortex[static_cast<std::size_t>(k - 1)], k * 100e-9, 1e-18) << "petal " << k;
}

TEST(Scenarios, SmallInitialPetalPistonIsDrivenBackToZero) {
  // No turbulence, no noise, integrator without leakage: 60 and 120 nm of OPD on petal 2 (far
  // below lambda_WFS / 2 = 1.1 um: the linear regime) are sensed by the PWFS and removed by the
  // loop within ~20 frames, to a floor set by this coarse system (M4 pitch 2.8 m): the part of
  // the step M4 cannot make (its least-squares fit leaves 5.8 nm of petal mean, 7.5 nm rms) and
  // the PWFS's reading of it, which the integrator then holds. The floor is linear in the
  // amplitude (the final piston doubles with the initial one, to the PWFS's non-linearity) and well below the initial piston.
  const auto run = [](double amplitude_nm, const std::string& pattern) {
    SimOptions o;
    o.n_frames = 120;
    o.warmup_frames = 60;
    o.modal_residuals = false;
    o.thresholds.min_strehl = 0;
    o.thresholds.max_petal_piston_nm = 0;
    o.initial_petal_pattern = pattern;
    o.initial_petal = 2;
    o.initial_petal_amplitude_nm = amplitude_nm;
    LoopInputs in = small().loop_inputs();
    in.turbulence = false;
    in.controller.leakage = 1.0;
    apply_scenarios(o, in);
    ClosedLoop loop(in);
    EXPECT_EQ(loop.initial_petal_opd_m().size() > 0, pattern != "none");
    ValidationResult r = run_validation(loop, o, {});
    const std::size_t n_petals = static_cast<std::size_t>(loop.petal_labels().maxCoeff());
    EXPECT_EQ(r.initial_petal_piston_nm.size(), n_petals);
    EXPECT_EQ(r.final_petal_piston_nm.size(), n_petals);
    return r;
  };
  const ValidationResult a = run(60.0, "single"), b = run(120.0, "single");
  for (const ValidationResult* r : {&a, &b}) {
    std::printf("[ measured ] petal %d: initial %.2f nm -> final %.3f nm; final per petal:", r->driven_petal,
                r->driven_petal_initial_nm, r->driven_petal_final_nm);
    for (double v : r->final_petal_piston_nm) std::printf(" %.3f", v);
    std::printf(" nm\n");
    EXPECT_EQ(r->driven_petal, 2);
    EXPECT_LT(std::abs(r->driven_petal_final_nm), 0.3 * r->driven_petal_initial_nm);
    // Converged: the last tenth of the frames reads the same as the one before.
    const auto& t = r->petal_piston_nm_t[1];
    EXPECT_NEAR(t[t.size() - 1], t[t.size() - 7], 1e-3 * r->driven_petal_initial_nm);
  }
  EXPECT_NEAR(a.driven_petal_initial_nm, 60.0, 1e-6);  // against the other petals: the amplitude
  EXPECT_NEAR(b.driven_petal_initial_nm, 120.0, 1e-6);
  // Linear to the PWFS's own non-linearity at 120 nm (0.34 rad at 2.2 um: measured ratio 2.035).
  EXPECT_NEAR(b.driven_petal_final_nm / a.driven_petal_final_nm, 2.0, 0.06);
  // Without the scenario the initial pistons are all 0 and no petal is driven.
  const ValidationResult off = run(60.0, "none");
  EXPECT_EQ(off.driven_petal, 0);
  for (double v : off.initial_petal_piston_nm) EXPECT_EQ(v, 0.0);
  for (double v : off.final_petal_piston_nm) EXPECT_LT(std::abs(v), 1e-3);
}

TEST(Scenarios, APetalOneWfsWaveOffIsInvisibleToThePwfsAndFailsThePetalGate) {
  // A petal lambda_WFS off leaves the PWFS's field unchanged (exp(2 pi i) = 1 on every pixel of
  // the petal), so the loop never sees it and the step stays: petal(k, p) = A (1 - w_p) in every
  // frame, w_p the petal's share of the pupil. The petal gate holds the rms over time of that
  // (static part included) and must fail; the fragments' temporal standard deviation (AOSAT's
  // frg) is ~0 for the same run, which is why it is not the gate.
  SimOptions o;
  o.n_frames = 80;
  o.warmup_frames = 40;
  o.modal_residuals = false;
  o.thresholds.min_strehl = 0;
  o.thresholds.max_petal_piston_nm = 50.0;
  o.initial_petal_pattern = "single";
  o.initial_petal = 2;
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  in.controller.leakage = 1.0;
  const double amplitude_nm = in.wfs.wavelength_m * 1e9;
  o.initial_petal_amplitude_nm = amplitude_nm;
  apply_scenarios(o, in);
  ClosedLoop loop(in);
  const ValidationResult r = run_validation(loop, o, {});
  double w = 0, total = 0;
  for (Eigen::Index i = 0; i < loop.pupil().size(); ++i) {
    total += loop.pupil()(i);
    if (loop.petal_labels()(i) == 2) w += loop.pupil()(i);
  }
  w /= total;
  // Brute force for the gated (tip-tilt-removed) value: the weighted least-squares plane of the
  // step map A 1[petal 2] over the pupil's pixels, then the petal's mean of the step minus it.
  const geometry::SquareGrid& g = loop.grid();
  Eigen::Matrix3d nrm = Eigen::Matrix3d::Zero();
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  for (int ix = 0; ix < g.n; ++ix)
    for (int iy = 0; iy < g.n; ++iy) {
      const double wi = loop.pupil()(iy, ix);
      const Eigen::Vector3d a(1.0, g.x_m(ix), g.y_m(iy));
      nrm += wi * a * a.transpose();
      if (loop.petal_labels()(iy, ix) == 2) rhs += wi * amplitude_nm * a;
    }
  const Eigen::Vector3d plane = nrm.ldlt().solve(rhs);
  double s_res = 0, s_w = 0;
  for (int ix = 0; ix < g.n; ++ix)
    for (int iy = 0; iy < g.n; ++iy)
      if (loop.petal_labels()(iy, ix) == 2) {
        const double wi = loop.pupil()(iy, ix);
        s_res += wi * (amplitude_nm - plane.dot(Eigen::Vector3d(1.0, g.x_m(ix), g.y_m(iy))));
        s_w += wi;
      }
  const double expected_tt_removed = s_res / s_w;
  double frg_std = 0;
  for (const auto& f : r.metrics.fragments) frg_std = std::max(frg_std, f.piston_rms_nm);
  std::printf("[ measured ] petal 2 at %.0f nm (one WFS wave): final %.2f nm, gate value %.2f nm (tip-tilt removed; "
              "brute force %.2f), with the tip-tilt %.2f nm (A (1 - w) = %.2f), fragments' largest temporal std %.3g nm\n",
              amplitude_nm, r.driven_petal_final_nm, r.max_petal_piston_rms_nm(), expected_tt_removed,
              r.petal_piston_with_tt_rms_nm()[1], amplitude_nm * (1 - w), frg_std);
  EXPECT_NEAR(r.driven_petal_final_nm, amplitude_nm, 0.02 * amplitude_nm);  // not corrected
  EXPECT_NEAR(r.max_petal_piston_rms_nm(), expected_tt_removed, 0.02 * amplitude_nm);
  EXPECT_NEAR(r.petal_piston_with_tt_rms_nm()[1], amplitude_nm * (1 - w), 0.02 * amplitude_nm);
  // The plane takes a real share of a one-petal step (its centroid is off the axis), not all of it.
  EXPECT_LT(expected_tt_removed, 0.95 * amplitude_nm * (1 - w));
  EXPECT_GT(expected_tt_removed, 0.3 * amplitude_nm);
  EXPECT_LT(frg_std, 0.01 * amplitude_nm);
  EXPECT_FALSE(r.passed);
  ASSERT_FALSE(r.failures.empty());
  EXPECT_NE(r.failures.front().find("petal piston rms"), std::string::npos) << r.failures.front();
  EXPECT_NE(r.failures.front().find("(petal 2)"), std::string::npos) << r.failures.front();
  const std::vector<double> per_petal = r.petal_piston_rms_nm();
  ASSERT_EQ(per_petal.size(), static_cast<std::size_t>(loop.petal_labels().maxCoeff()));
  EXPECT_EQ(per_petal[1], r.max_petal_piston_rms_nm());
}

double rms_of(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return std::sqrt(s / static_cast<double>(v.size()));
}

TEST(Vibrations, PureSineHasTheRmsOfItsAmplitude) {
  // 25 Hz at 1 kHz: 40 frames a period; 400 frames are 10 whole periods, so the sampled rms of
  // sqrt(2) A sin(...) is exactly A.
  const double a = 3e-9;
  Vibrations v({{25.0, a, VibrationAxis::kX, 0.0}, {10.0, 2 * a, VibrationAxis::kY, 0.0}}, 1e-3, 7);
  std::vector<double> x, y;
  for (int k = 0; k < 400; ++k) {
    double tx = 0, ty = 0;
    v.next(tx, ty);
    x.push_back(tx);
    y.push_back(ty);
  }
  EXPECT_NEAR(rms_of(x), a, 1e-12 * a);
  EXPECT_NEAR(rms_of(y), 2 * a, 1e-12 * a);
}

TEST(Vibrations, DampedResonanceHasItsRmsAndCorrelation) {
  // AR(2) with the oscillator's poles: stationary rms A and lag-1 correlation a1 / (1 - a2).
  // 200,000 frames of a 20 Hz resonance with zeta 0.2 (correlation time 1 / (zeta w) = 40 ms):
  // about 2,500 correlation times, so the rms is known to ~2 % (tolerance 5 %).
  const double a = 1e-8, f = 20.0, z = 0.2, dt = 1e-3;
  Vibrations v({{f, a, VibrationAxis::kBoth, z}}, dt, 11);
  std::vector<double> x, y;
  const int n = 200000;
  for (int k = 0; k < n; ++k) {
    double tx = 0, ty = 0;
    v.next(tx, ty);
    x.push_back(tx);
    y.push_back(ty);
  }
  const double w = 2 * units::kPi * f, r = std::exp(-z * w * dt);
  const double a1 = 2 * r * std::cos(w * std::sqrt(1 - z * z) * dt), a2 = -r * r;
  const double rho1 = a1 / (1 - a2);
  for (const auto* s : {&x, &y}) {
    double c1 = 0, c0 = 0;
    for (int k = 1; k < n; ++k) c1 += (*s)[k] * (*s)[k - 1];
    for (int k = 0; k < n; ++k) c0 += (*s)[k] * (*s)[k];
    std::printf("[ measured ] damped line: rms %.4g (expected %.4g), lag-1 correlation %.5f (expected %.5f)\n",
                rms_of(*s), a, c1 / c0, rho1);
    EXPECT_NEAR(rms_of(*s), a, 0.05 * a);
    EXPECT_NEAR(c1 / c0, rho1, 0.002);
  }
  // The two axes are independent.
  double cxy = 0;
  for (int k = 0; k < n; ++k) cxy += x[k] * y[k];
  EXPECT_LT(std::abs(cxy / n) / (a * a), 0.1);
}

TEST(Vibrations, OpenLoopTipTiltJitterEqualsTheInjectedRms) {
  // Loop open, no turbulence: the plane theta x is all the residual holds; the plane-fit tip of
  // the time series and the metrics' wavefront jitter read the line's rms (5 mas on x).
  SimOptions o;
  o.n_frames = 400;
  o.warmup_frames = 0;
  o.open_loop_frames = 400;
  o.modal_residuals = false;
  o.thresholds.min_strehl = 0;
  o.thresholds.max_petal_piston_nm = 0;
  o.vibration_frequency_hz = {25.0};
  o.vibration_amplitude_mas = {5.0};
  o.vibration_axis = {"x"};
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  in.open_loop_frames = o.open_loop_frames;
  apply_scenarios(o, in);
  ASSERT_EQ(in.vibrations.size(), 1u);
  EXPECT_NEAR(in.vibrations[0].amplitude_rad * units::kRadToMas, 5.0, 1e-12);
  ClosedLoop loop(in);
  const ValidationResult r = run_validation(loop, o, {});
  std::printf("[ measured ] injected 5 mas rms on x: time-series tip rms %.6f mas, tilt rms %.2g mas, metrics "
              "tt_jitter_wf_mas %.6f\n",
              rms_of(r.tip_mas_t), rms_of(r.tilt_mas_t), r.metrics.tt_jitter_wf_mas);
  EXPECT_NEAR(rms_of(r.tip_mas_t), 5.0, 1e-6);
  EXPECT_LT(rms_of(r.tilt_mas_t), 1e-6);
  EXPECT_NEAR(r.metrics.tt_jitter_wf_mas, 5.0, 0.05);
  // A pure tilt is no petal error once the tip-tilt is removed (the gated petal piston is 0 to
  // round-off), while the petal means with the tilt left in read it at the petals' centroids.
  const std::vector<double> with_tt = r.petal_piston_with_tt_rms_nm();
  std::printf("[ measured ] the same run: petal piston rms tip-tilt removed %.3g nm, with the tip-tilt %.3g nm (worst)\n",
              r.max_petal_piston_rms_nm(), *std::max_element(with_tt.begin(), with_tt.end()));
  EXPECT_LT(r.max_petal_piston_rms_nm(), 1e-6);
  EXPECT_GT(*std::max_element(with_tt.begin(), with_tt.end()), 1.0);
}

/// Weighted least-squares projection of map on Z_2..Z_{n+1}: coefficients and the residual rms.
double projection_residual_rms(const geometry::Map& map, const geometry::Map& w, const geometry::SquareGrid& grid,
                               double radius_m, int n) {
  std::vector<Eigen::Index> pix;
  for (Eigen::Index i = 0; i < w.size(); ++i)
    if (w(i) > 0) pix.push_back(i);
  Eigen::MatrixXd z(static_cast<Eigen::Index>(pix.size()), n);
  Eigen::VectorXd s(z.rows()), wt(z.rows());
  for (Eigen::Index k = 0; k < z.rows(); ++k) {
    const Eigen::Index i = pix[static_cast<std::size_t>(k)];
    const double x = grid.x_m(static_cast<int>(i / grid.n)) / radius_m, y = grid.y_m(static_cast<int>(i % grid.n)) / radius_m;
    for (int j = 0; j < n; ++j) z(k, j) = metrics::zernike(j + 2, std::hypot(x, y), std::atan2(y, x));
    s[k] = map(i);
    wt[k] = w(i);
  }
  const Eigen::MatrixXd wz = wt.asDiagonal() * z;
  const Eigen::VectorXd c = (z.transpose() * wz).ldlt().solve(wz.transpose() * s);
  const Eigen::VectorXd res = s - z * c;
  return std::sqrt((wt.array() * res.array().square()).sum() / wt.sum());
}

TEST(WaterVapourNcpa, HasTheRmsLiesInItsZernikesAndFallsWithOrder) {
  const geometry::SquareGrid grid = geometry::WfsGrid(small().wfs.grid).pupil_grid();
  const geometry::PupilOptions& po = small().system->options.pupil;
  const geometry::Map pupil = simulated_pupil(po, 0.0, grid);
  const double radius = 0.5 * po.nominal_diameter_m;
  constexpr int kN = 35;  // Noll j = 2 .. 36: radial orders 1 .. 7
  const WaterVapourNcpa m = water_vapour_ncpa(grid, pupil, po.nominal_diameter_m, 300e-9, kN, 25.0, 5);
  EXPECT_NEAR(ClosedLoop::weighted_rms(m.opd_m, pupil), 300e-9, 1e-12 * 300e-9);
  ASSERT_EQ(m.coefficients_m.size(), kN);
  for (Eigen::Index i = 0; i < pupil.size(); ++i)
    if (!(pupil(i) > 0)) {
      ASSERT_EQ(m.opd_m(i), 0.0);
    }
  const double res = projection_residual_rms(m.opd_m, pupil, grid, radius, kN);
  std::printf("[ measured ] water-vapour NCPA 300 nm: residual after projection on its %d Zernikes %.3g nm; fit "
              "residual of the screen %.1f nm\n",
              kN, res * 1e9, m.fit_residual_rms_m * 1e9);
  EXPECT_LT(res, 1e-9 * 300e-9 * 1e3);  // ~0 (round-off)
  // A map with other modes too is not in the span (the projection test can fail).
  std::vector<double> z56(56, 0.0);
  z56[55] = 30.0;  // 30 nm of Noll j = 56 (radial order 10)
  const geometry::Map other = m.opd_m + zernike_opd_m(z56, grid, po.nominal_diameter_m);
  EXPECT_GT(projection_residual_rms(other, pupil, grid, radius, kN), 5e-9);
  // Kolmogorov-like spectrum (L0 = 10 km): the mean square coefficient per mode falls with the
  // radial order n (Noll: ~ (n + 1)^(-14/3) at large n), averaged over 8 screens.
  std::vector<double> per_order(8, 0.0), count(8, 0.0);
  for (int seed = 1; seed <= 8; ++seed) {
    const WaterVapourNcpa s = water_vapour_ncpa(grid, pupil, po.nominal_diameter_m, 100e-9, kN, 1e4, seed);
    for (int i = 0; i < kN; ++i) {
      int n = 0, mm = 0;
      metrics::noll_to_nm(i + 2, n, mm);
      per_order[static_cast<std::size_t>(n)] += s.coefficients_m[i] * s.coefficients_m[i];
      count[static_cast<std::size_t>(n)] += 1;
    }
  }
  std::printf("[ measured ] water-vapour NCPA mean square coefficient per mode [nm^2] by radial order:");
  for (int n = 1; n <= 7; ++n) std::printf(" n=%d %.3g", n, per_order[n] / count[n] * 1e18);
  std::printf("\n");
  for (int n = 2; n <= 7; ++n)
    EXPECT_LT(per_order[n] / count[n], per_order[n - 1] / count[n - 1]) << "radial order " << n;
  // Power law between orders 2 and 7: slope of log(var) against log(n + 1) near -14/3.
  const double slope = std::log((per_order[7] / count[7]) / (per_order[2] / count[2])) / std::log(8.0 / 3.0);
  std::printf("[ measured ] slope of the per-mode variance against (n + 1), orders 2..7: %.2f (Kolmogorov -4.67)\n", slope);
  EXPECT_LT(slope, -3.0);
  EXPECT_GT(slope, -6.5);
}

TEST(Scenarios, ZernikeAndWaterVapourNcpaAddUp) {
  SimOptions o;
  o.ncpa_zernike_nm = {0, 0, 0, 100};  // 100 nm of defocus (Noll-normalised on the disk)
  LoopInputs in = small().loop_inputs();
  apply_scenarios(o, in);
  const geometry::SquareGrid grid = geometry::WfsGrid(in.wfs.grid).pupil_grid();
  const geometry::Map z = zernike_opd_m(o.ncpa_zernike_nm, grid, in.pupil.nominal_diameter_m);
  ASSERT_EQ(in.ncpa_opd_m.size(), z.size());
  EXPECT_EQ((in.ncpa_opd_m - z).abs().maxCoeff(), 0.0);
  o.ncpa_water_vapour_rms_nm = 130;
  o.ncpa_water_vapour_n_zernike = 20;
  LoopInputs both = small().loop_inputs();
  apply_scenarios(o, both);
  const geometry::Map pupil = simulated_pupil(both.pupil, both.rotation_deg, grid);
  EXPECT_NEAR(ClosedLoop::weighted_rms(geometry::Map(both.ncpa_opd_m - z), pupil), 130e-9, 1e-12 * 130e-9);
}

}  // namespace
}  // namespace srtc::sim
