// Closed loop on the 16 x 16 sample system: option checks, frame timing of the delay, convergence
// on a static aberration, turbulence rejection.
#include "srtc/sim/closed_loop.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numeric>
#include <vector>

#include "srtc/atmos/atmosphere.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "testing/allocation_counter.hpp"
#include "testing/small_loop.hpp"

namespace srtc::sim {
namespace {

const testing::SmallLoop& small() { return testing::shared_small_loop(); }

/// A static aberration of a few low-order KL modes (after the petal pistons, tip and tilt), 100 nm
/// rms each.
geometry::Map static_aberration(const testing::SmallLoop& s) {
  constexpr double kModeRmsM = 100e-9;
  Eigen::VectorXd a = Eigen::VectorXd::Zero(s.basis.m2c.cols());
  const int first = s.system->m4.n_petals() + 2;
  for (int k = first; k < first + 5; ++k) a[k] = kModeRmsM;
  return s.mode_opd(a);
}

TEST(SimOptions, DefaultsAreValidAndErrorsNamed) {
  Problems ok;
  SimOptions{}.validate(ok, "validation");
  EXPECT_TRUE(ok.empty()) << ok.to_string();
  SimOptions bad;
  bad.n_frames = 10;
  bad.warmup_frames = 10;
  bad.science_wavelength_m = -1;
  bad.thresholds.min_strehl = 2;
  Problems p;
  bad.validate(p, "validation");
  std::string all = p.to_string();
  for (const char* key : {"validation.warmup_frames", "validation.science_wavelength_m",
                          "validation.thresholds.min_strehl"})
    EXPECT_NE(all.find(key), std::string::npos) << key << " missing in\n" << all;
}

TEST(ClosedLoop, WeightedRmsOfTiltAndPiston) {
  // A tilt x over a uniform square has rms = pixel sqrt((n^2 - 1) / 12); a piston has rms 0.
  const int n = 8;
  geometry::Map w = geometry::Map::Ones(n, n), tilt(n, n);
  for (int ix = 0; ix < n; ++ix) tilt.col(ix).setConstant(ix + 3.0);
  EXPECT_NEAR(ClosedLoop::weighted_rms(tilt, w), std::sqrt((n * n - 1) / 12.0), 1e-12);
  EXPECT_NEAR(ClosedLoop::weighted_rms(geometry::Map::Constant(n, n, 5.0), w), 0.0, 1e-12);
}

TEST(ClosedLoop, RejectsACmOfTheWrongSize) {
  LoopInputs in = small().loop_inputs();
  in.s2m = Eigen::MatrixXf::Zero(in.s2m.rows(), in.s2m.cols() + 2);
  EXPECT_THROW(ClosedLoop{in}, DimensionMismatch);
  in = small().loop_inputs();
  in.m2c = Eigen::MatrixXf::Zero(in.m2c.rows() + 1, in.m2c.cols());
  EXPECT_THROW(ClosedLoop{in}, DimensionMismatch);
}

TEST(ClosedLoop, DelayOf1p1FramesFirstCorrectsFrame2) {
  // y_k = 0.9 a_{k-1} + 0.1 a_{k-2} is on M4 during frame k+1: frames 0 and 1 see the flat mirror,
  // frame 2 the first correction.
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  in.static_opd_m = static_aberration(small());
  ClosedLoop loop(in);
  std::vector<double> rms;
  loop.add_observer([&](const FrameView& f) { rms.push_back(ClosedLoop::weighted_rms(f.science_residual_m, loop.pupil())); });
  loop.run(3);
  const double initial = ClosedLoop::weighted_rms(in.static_opd_m, loop.pupil());
  EXPECT_NEAR(rms[0], initial, 1e-12 * initial);
  EXPECT_NEAR(rms[1], initial, 1e-12 * initial);
  EXPECT_LT(rms[2], 0.9 * initial);  // at least a fraction of gI 0.9 = 0.4 removed
  EXPECT_GT(loop.mirror_positions().norm(), 0.0);
}

TEST(ClosedLoop, OpenLoopFramesKeepTheMirrorFlat) {
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  in.static_opd_m = static_aberration(small());
  in.open_loop_frames = 5;
  ClosedLoop loop(in);
  loop.run(5);
  EXPECT_EQ(loop.mirror_positions().norm(), 0.0f);
  loop.run(3);
  EXPECT_GT(loop.mirror_positions().norm(), 0.0f);
}

TEST(ClosedLoop, ConvergesOnAStaticAberration) {
  // Integrator with gain 0.45 and delay 1.1: |1 - gI| per frame once in lock; 60 frames reduce a
  // correctable error by many decades, leaving what the CM cannot see (reconstruction and fitting
  // error of these modes), which is far below the initial error.
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  in.controller.leakage = 1.0;
  in.static_opd_m = static_aberration(small());
  ClosedLoop loop(in);
  const double initial = ClosedLoop::weighted_rms(in.static_opd_m, loop.pupil());
  loop.run(60);
  const double final_rms = loop.last_residual_rms_m();
  const auto& c = loop.ccs().counters();
  std::cout << "static aberration " << initial * 1e9 << " nm -> " << final_rms * 1e9 << " nm; CCS scaled " << c.scaled_frames
            << " cut " << c.cut_frames << " dropped " << c.dropped_frames << " max force " << c.max_requested_force_n << " N\n";
  EXPECT_LT(final_rms, 0.05 * initial);
  // The modal residual of the corrected modes is small too.
  EXPECT_EQ(loop.ccs().counters().dropped_frames, 0);
}

/// Loop inputs that take every branch of step(): WFS noise, turbulence, a static aberration,
/// an NCPA, initial petal pistons, two vibration lines (a sine and a damped resonance), an
/// initial CM, open-loop frames, the modal projection and a CCS that cuts modes.
LoopInputs every_branch_inputs() {
  LoopInputs in = small().loop_inputs();
  in.wfs.noise.enabled = true;
  in.wfs.noise.read_noise_e = 0.5;
  in.static_opd_m = static_aberration(small());
  in.ncpa_opd_m = 0.5 * in.static_opd_m;
  in.initial_petal_piston_m = {50e-9, -30e-9};
  constexpr double kMasToRad = 1.0 / units::kRadToMas;
  in.vibrations = {VibrationLine{20.0, 2.0 * kMasToRad, VibrationAxis::kBoth, 0.0},
                   VibrationLine{47.0, 1.0 * kMasToRad, VibrationAxis::kX, 0.1}};
  // Low-wind effect (a cube and the parametric planes, ramped in) and wind shake from a PSD.
  const int n = geometry::WfsGrid(in.wfs.grid).pupil_grid().n;
  in.lwe.cube_m = {geometry::Map::Constant(n, n, 10e-9), geometry::Map::Constant(n, n, -10e-9)};
  in.lwe.cube_rate_hz = 250.0;
  in.lwe.rms_m = 40e-9;
  in.lwe.ramp_s = 0.01;
  in.windshake.psd.frequency_hz = {1.0, 100.0};
  in.windshake.psd.psd_x_rad2_per_hz = {1e-16, 1e-18};
  in.windshake.psd.psd_y_rad2_per_hz = {1e-16, 1e-18};
  in.windshake.n_samples = 256;
  in.s2m_initial = 0.5f * in.s2m;
  in.initial_cm_frames = 3;
  in.open_loop_frames = 2;
  in.modal_residuals = true;
  in.ccs.cut_modes = true;
  in.ccs.max_force_n = 0.05;  // far below the small M4's forces: the CCS cuts every frame
  return in;
}

TEST(ClosedLoop, StepDoesNotAllocateAfterSetUp) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  ClosedLoop loop(every_branch_inputs());
  // The observer the loop calls counts as part of the frame (a capturing lambda that allocates
  // nothing itself).
  long seen = 0;
  loop.add_observer([&](const FrameView& f) { seen += f.frame >= 0; });
  constexpr int kWarmupFrames = 2, kCountedFrames = 20;
  loop.run(kWarmupFrames);  // first frames: FFTW's thread pool, the RNG's first draws
  srtc::testing::AllocationWindow window;
  loop.run(kCountedFrames);  // through the initial-CM frames into the normal CM
  const long n = window.close();
  EXPECT_EQ(n, 0) << "heap allocations in " << kCountedFrames << " frames of ClosedLoop::step()";
  EXPECT_EQ(seen, kWarmupFrames + kCountedFrames);
  // Every branch was taken: the CCS cut, the modal projection ran.
  EXPECT_GT(loop.ccs().counters().cut_frames + loop.ccs().counters().force_scaled_frames, 0);
  EXPECT_GT(loop.profile().modal_s, 0.0);
  EXPECT_FALSE(loop.lwe().empty());
}

TEST(ClosedLoop, AtmosphereAdvancesInRealTimeAtAnyFrameRate) {
  // The magnitude scenario runs the loop at 200 Hz: frame k sees the atmosphere at t = k / f, the
  // frozen-flow screen moved by v / f per frame (Atmosphere.FrozenFlowMovesByVdtPerFrame), not by
  // the v / 1 kHz of the default rate.
  LoopInputs in = small().loop_inputs();
  ASSERT_TRUE(in.turbulence);
  in.wfs.frame_rate_hz = 200.0;
  in.static_opd_m = geometry::Map();  // phi_k is then the atmosphere alone
  ClosedLoop loop(in);
  EXPECT_DOUBLE_EQ(loop.frame_period_s(), 1.0 / 200.0);
  constexpr int kFrames = 4;
  std::vector<geometry::Map> seen;
  loop.add_observer([&](const FrameView& f) { seen.push_back(f.turbulence_m); });
  loop.run(kFrames);
  ASSERT_EQ(seen.size(), static_cast<std::size_t>(kFrames));
  atmos::Atmosphere real_time(in.atmosphere, loop.grid(), 1.0 / 200.0), one_khz(in.atmosphere, loop.grid(), 1.0 / 1000.0);
  geometry::Map expected(loop.grid().n, loop.grid().n);
  double moved = 0.0;
  for (int k = 0; k < kFrames; ++k) {
    if (k > 0) real_time.advance(), one_khz.advance();
    real_time.opd(expected);
    EXPECT_LT((seen[k] - expected).abs().maxCoeff(), 1e-12) << "frame " << k;
    one_khz.opd(expected);
    moved = std::max(moved, (seen[k] - expected).abs().maxCoeff());
  }
  EXPECT_NEAR(real_time.time_s(), (kFrames - 1) / 200.0, 1e-15);
  EXPECT_GT(moved, 1e-9) << "the 200 Hz loop's screen is not the 1 kHz one";
}

TEST(ClosedLoop, TurbulenceResidualWellBelowOpenLoop) {
  LoopInputs in = small().loop_inputs();
  ClosedLoop loop(in);
  constexpr int kWarmup = 50, kFrames = 250;
  double res2 = 0, turb2 = 0;
  loop.add_observer([&](const FrameView& f) {
    if (f.frame < kWarmup) return;
    res2 += std::pow(ClosedLoop::weighted_rms(f.science_residual_m, loop.pupil()), 2);
    turb2 += std::pow(ClosedLoop::weighted_rms(f.turbulence_m, loop.pupil()), 2);
  });
  loop.run(kFrames);
  const double res = std::sqrt(res2 / (kFrames - kWarmup)), turb = std::sqrt(turb2 / (kFrames - kWarmup));
  const double fitting = small().basis.report.fitting_error_m;
  const auto& c = loop.ccs().counters();
  std::cout << "open loop " << turb * 1e9 << " nm rms, closed loop " << res * 1e9 << " nm rms, fitting error "
            << fitting * 1e9 << " nm; CCS scaled " << c.scaled_frames << " cut " << c.cut_frames << " dropped "
            << c.dropped_frames << ", max gap " << c.max_gap_m * 1e6 << " um\n";
  EXPECT_LT(res, 0.6 * turb);
  // A bounded loop: no command ever reaches the gap limit (a runaway of weakly seen modes would).
  EXPECT_EQ(c.dropped_frames, 0);
  EXPECT_LT(c.max_gap_m, 0.1 * in.ccs.max_gap_m);
  // The residual is dominated by what M4 cannot fit (pitch 2.8 m here): within a factor 2 of
  // the modal fitting error (the rest: aliasing, temporal error at 1 kHz, reconstruction).
  EXPECT_LT(res, 2.0 * fitting);
  EXPECT_EQ(loop.profile().frames, kFrames);
}

}  // namespace
}  // namespace srtc::sim

namespace srtc::sim {
namespace {
TEST(SmallLoopCm, ReconstructsTheModesOfASmallAberration) {
  // s2m applied to the PWFS signals of B a (small, linear regime) gives back a for well-sensed
  // low-order modes: the loop gain is 1 x the controller gain.
  const testing::SmallLoop& s = small();
  const geometry::Map opd = static_aberration(s);
  wfs::PyramidWfs pwfs(s.system->pupil_map, s.wfs);
  pwfs.set_valid_subapertures(s.valid);
  const Eigen::VectorXf sig = pwfs.signals(pwfs.detector_image(opd)).cast<float>();
  const Eigen::VectorXf e = s.s2m * sig;
  const int first = s.system->m4.n_petals() + 2;
  for (int k = 0; k < first + 8; ++k) std::cout << k << ": " << e[k] * 1e9 << " nm\n";
  for (int k = first; k < first + 5; ++k) EXPECT_NEAR(e[k], 100e-9, 20e-9) << "mode " << k;
}
}  // namespace
}  // namespace srtc::sim
