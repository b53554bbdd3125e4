// Validation runs on the 16 x 16 sample loop (srtc/sim/validation.hpp): the warm-up divergence
// check (a sign-flipped CM drives the residual above the turbulence inside the warm-up and fails
// even with every other check disabled; the right CM does not), and the multi-seed validation
// (seeds base + k, each run identical to a single run with those seeds, the worst run and the
// spread over the runs, the verdict over all of them).
#include "srtc/sim/validation.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <optional>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "testing/allocation_counter.hpp"
#include "testing/small_loop.hpp"

namespace srtc::sim {
namespace {

const testing::SmallLoop& small() {
  static const std::unique_ptr<testing::SmallLoop> s = testing::make_small_loop();
  return *s;
}

SimOptions short_run() {
  SimOptions o;
  o.n_frames = 120;
  o.warmup_frames = 60;
  o.modal_residuals = false;
  o.thresholds.min_strehl = 0.0;  // only the checks under test
  o.thresholds.max_petal_piston_nm = 0.0;
  return o;
}

TEST(Validation, ALoopThatDivergesInTheWarmUpFails) {
  const SimOptions o = short_run();
  LoopInputs good = small().loop_inputs();
  ClosedLoop loop(good);
  const ValidationResult ok = run_validation(loop, o, {});
  EXPECT_GE(ok.warmup_worst_frame, kWarmupGraceFrames);
  EXPECT_LT(ok.warmup_max_residual_ratio, 1.0);
  EXPECT_TRUE(ok.passed) << (ok.failures.empty() ? "" : ok.failures.front());
  // Positive feedback: the residual grows past the turbulence within the warm-up.
  LoopInputs bad = good;
  bad.s2m = -good.s2m;
  ClosedLoop runaway(bad);
  const ValidationResult r = run_validation(runaway, o, {});
  std::printf("[ measured ] warm-up residual / turbulence rms: right CM %.3f (frame %d), sign-flipped CM %.3g (frame %d)\n",
              ok.warmup_max_residual_ratio, ok.warmup_worst_frame, r.warmup_max_residual_ratio, r.warmup_worst_frame);
  EXPECT_GT(r.warmup_max_residual_ratio, 1.0);
  EXPECT_FALSE(r.passed);
  ASSERT_FALSE(r.failures.empty());
  EXPECT_NE(r.failures.back().find("diverged in the warm-up"), std::string::npos) << r.failures.back();
  // The check can be disabled, and the thresholds applied are recorded in the result.
  SimOptions off = o;
  off.thresholds.max_warmup_residual_ratio = 0.0;
  ClosedLoop runaway2(bad);
  const ValidationResult r2 = run_validation(runaway2, off, {});
  EXPECT_EQ(r2.thresholds.max_warmup_residual_ratio, 0.0);
  EXPECT_TRUE(std::none_of(r2.failures.begin(), r2.failures.end(),
                           [](const std::string& f) { return f.find("warm-up") != std::string::npos; }));
}

TEST(Validation, FramesAfterTheWarmUpDoNotAllocate) {
  // The loop and the validation's own observers (time series, metrics accumulator, actuator and
  // modal statistics), frames 70..119 of a 120-frame run with 60 warm-up frames. The window is
  // opened and closed from the progress callback (after a frame's step and observers).
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  LoopInputs in = small().loop_inputs();
  in.wfs.noise.enabled = true;
  in.modal_residuals = true;
  ClosedLoop loop(in);
  SimOptions o = short_run();
  o.modal_residuals = true;
  metrics::MetricsOptions mo;
  mo.fft_threads = 1;  // a threaded FFTW may start a pool worker (an allocation) when its pool is busy
  constexpr long kOpenAt = 70;
  std::optional<srtc::testing::AllocationWindow> window;
  long allocations = -1;
  const FrameProgress progress = [&](long done, long total) {
    if (done == kOpenAt) window.emplace();
    if (done == total && window) allocations = window->close();
  };
  const ValidationResult r = run_validation(loop, o, mo, {}, progress);
  EXPECT_EQ(allocations, 0) << "heap allocations in frames " << kOpenAt << ".." << o.n_frames - 1;
  EXPECT_EQ(static_cast<int>(r.strehl_t.size()), o.n_frames - o.warmup_frames);
  EXPECT_GT(r.modal_variance_nm2.size(), 0);
}

TEST(Validation, TimeSeriesAndMetricsEqualABruteForceOfTheResiduals) {
  // The loop computes each frame's statistics once (metrics::ResidualStatisticsModel) for the
  // time series and the metrics; here they are recomputed from the dumped residuals with plain
  // loops: piston-removed rms (Strehl), the least-squares tip-tilt plane, the wavefront rms, the
  // petal pistons with the tip-tilt and without it.
  LoopInputs in = small().loop_inputs();
  ClosedLoop loop(in);
  SimOptions o = short_run();
  std::vector<geometry::Map> residuals;
  const ValidationResult r = run_validation(loop, o, {}, [&](const geometry::Map& q) { residuals.push_back(q); });
  ASSERT_EQ(residuals.size(), r.strehl_t.size());
  const geometry::Map& w = loop.pupil();
  const geometry::SquareGrid& g = loop.grid();
  double sum_sigma = 0;
  for (std::size_t k = 0; k < residuals.size(); ++k) {
    const geometry::Map& q = residuals[k];
    long double sw = 0, sq = 0;
    Eigen::Matrix3d n = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (int ix = 0; ix < g.n; ++ix)
      for (int iy = 0; iy < g.n; ++iy) {
        const double wi = w(iy, ix), qi = q(iy, ix);
        sw += wi, sq += static_cast<long double>(wi) * qi;
        const Eigen::Vector3d a(1.0, g.x_m(ix), g.y_m(iy));
        n += wi * a * a.transpose();
        b += wi * qi * a;
      }
    const double mean = static_cast<double>(sq / sw);
    long double v = 0;
    for (Eigen::Index i = 0; i < q.size(); ++i) v += static_cast<long double>(w(i)) * (q(i) - mean) * (q(i) - mean);
    const double sigma = std::sqrt(static_cast<double>(v / sw));
    sum_sigma += sigma;
    const double phase = 2.0 * units::kPi * sigma / o.science_wavelength_m;
    EXPECT_NEAR(r.strehl_t[k], std::exp(-phase * phase), 1e-12) << "frame " << k;
    const Eigen::Vector3d c = n.ldlt().solve(b);
    const double scale = std::max(std::abs(c[1]), std::abs(c[2])) * units::kRadToMas + 1e-30;
    EXPECT_NEAR(r.tip_mas_t[k], c[1] * units::kRadToMas, 1e-9 * scale) << "frame " << k;
    EXPECT_NEAR(r.tilt_mas_t[k], c[2] * units::kRadToMas, 1e-9 * scale) << "frame " << k;
    // Each petal's mean minus the pupil mean, and its mean of q minus the plane (tip-tilt removed).
    const Eigen::ArrayXXi& lab = loop.petal_labels();
    for (int p = 1; p <= lab.maxCoeff(); ++p) {
      double sp = 0, spw = 0, sres = 0;
      for (int ix = 0; ix < g.n; ++ix)
        for (int iy = 0; iy < g.n; ++iy)
          if (lab(iy, ix) == p) {
            const double wi = w(iy, ix), qi = q(iy, ix);
            spw += wi, sp += wi * qi;
            sres += wi * (qi - c.dot(Eigen::Vector3d(1.0, g.x_m(ix), g.y_m(iy))));
          }
      const double with_tt_nm = (sp / spw - mean) * 1e9, tt_removed_nm = sres / spw * 1e9;
      const double tol = 1e-9 * (std::abs(with_tt_nm) + std::abs(tt_removed_nm)) + 1e-9;
      EXPECT_NEAR(r.petal_piston_nm_t[p - 1][k], with_tt_nm, tol) << "petal " << p << " frame " << k;
      EXPECT_NEAR(r.petal_piston_tt_removed_nm_t[p - 1][k], tt_removed_nm, tol) << "petal " << p << " frame " << k;
    }
  }
  const double wavefront_rms_nm = sum_sigma / static_cast<double>(residuals.size()) * 1e9;
  EXPECT_NEAR(r.metrics.wavefront_rms_nm, wavefront_rms_nm, 1e-9 * wavefront_rms_nm);
}

TEST(Validation, SeveralSeedsGateOnEveryRunAndReportTheWorst) {
  SimOptions o = short_run();
  o.n_seeds = 3;
  o.noise_seed = 50;
  LoopInputs in = small().loop_inputs();
  in.atmosphere.seed = 700;
  int calls = 0;
  const MultiSeedValidation mv = run_validation_seeds(in, o, {}, [&](const SeedRun&) { ++calls; });
  ASSERT_EQ(mv.runs.size(), 3u);
  EXPECT_EQ(calls, 3);
  std::vector<double> s;
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(mv.runs[k].atmosphere_seed, 700 + k);
    EXPECT_EQ(mv.runs[k].noise_seed, 50 + k);
    s.push_back(mv.runs[k].result.metrics.strehl_peak);
  }
  // Different atmospheres give different figures; the worst is the lowest Strehl.
  EXPECT_NE(s[0], s[1]);
  EXPECT_NE(s[1], s[2]);
  EXPECT_EQ(s[mv.worst], *std::min_element(s.begin(), s.end()));
  EXPECT_DOUBLE_EQ(mv.strehl_peak.min, *std::min_element(s.begin(), s.end()));
  EXPECT_DOUBLE_EQ(mv.strehl_peak.max, *std::max_element(s.begin(), s.end()));
  EXPECT_NEAR(mv.strehl_peak.mean, (s[0] + s[1] + s[2]) / 3.0, 1e-12);
  EXPECT_GT(mv.strehl_peak.std, 0.0);
  std::printf("[ measured ] 3 seeds: strehl_peak %.4f %.4f %.4f (worst run %d)\n", s[0], s[1], s[2], mv.worst);
  // Run k is exactly the single validation with its seeds.
  LoopInputs one = in;
  one.atmosphere.seed = 702;
  one.noise_seed = 52;
  SimOptions o1 = o;
  o1.noise_seed = 52;
  ClosedLoop loop(one);
  EXPECT_DOUBLE_EQ(run_validation(loop, o1, {}).metrics.strehl_peak, s[2]);
  // The verdict is over every run: a threshold between the worst and the best fails the set,
  // naming the seeds of each failed run.
  SimOptions gate = o;
  gate.thresholds.min_strehl = 0.5 * (mv.strehl_peak.min + mv.strehl_peak.max);
  const MultiSeedValidation g = run_validation_seeds(in, gate, {});
  EXPECT_FALSE(g.passed);
  ASSERT_FALSE(g.failures.empty());
  EXPECT_EQ(g.failures.front().rfind("seeds ", 0), 0u) << g.failures.front();
  EXPECT_TRUE(mv.passed);
  SimOptions bad = o;
  bad.n_seeds = 0;
  EXPECT_THROW(run_validation_seeds(in, bad, {}), ConfigError);
}

}  // namespace
}  // namespace srtc::sim
