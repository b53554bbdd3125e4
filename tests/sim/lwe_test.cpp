// Low-wind effect of a validation (srtc/sim/lwe.hpp; issue 15 item 1): the AR(1) processes have
// their rms and lag-1 correlation exp(-dt / tau), the parametric map is an exact plane per petal
// whose petal mean is the piston process and whose tilt runs across the petal (towards the
// spiders), the cube plays back at its cadence with mu exact, the bilinear resampling keeps
// constant and linear maps, the ramp-in is exact, bad keys are named, and on the 16 x 16 loop a
// large LWE degrades the petal metric while mu = 0 leaves the run bit-identical to no LWE.
#include "srtc/sim/lwe.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/sim/scenarios.hpp"
#include "srtc/sim/validation.hpp"
#include "testing/small_loop.hpp"
#include "testing/small_loop.hpp"

namespace srtc::sim {
namespace {

const testing::SmallLoop& small() { return testing::shared_small_loop(); }

TEST(Lwe, GaussMarkovHasItsRmsAndLagOneCorrelation) {
  // 16 processes x 100,000 frames at tau = 20 frames: 5,000 correlation times each, 80,000 in
  // all, so the variance is known to about sqrt(2 (1 + rho) / (1 - rho) / N) ~ 3e-3 relative.
  const double dt = 1e-3, tau = 0.02, sigma = 7e-9;
  const double rho = ar1_coefficient(dt, tau);
  EXPECT_DOUBLE_EQ(rho, std::exp(-dt / tau));
  GaussMarkov g(16, sigma, rho, 42);
  const int n = 100000;
  Eigen::VectorXd s0 = Eigen::VectorXd::Zero(16), s1 = s0, prev = g.value();
  for (int k = 0; k < n; ++k) {
    const Eigen::VectorXd& a = g.value();
    s0 += a.cwiseProduct(a);
    if (k > 0) s1 += a.cwiseProduct(prev);
    prev = a;
    g.next();
  }
  const double var = s0.sum() / (16.0 * n), c1 = s1.sum() / (16.0 * (n - 1));
  std::printf("[ measured ] AR(1): rms %.5g (expected %.5g), lag-1 correlation %.5f (expected %.5f)\n", std::sqrt(var),
              sigma, c1 / var, rho);
  EXPECT_NEAR(std::sqrt(var), sigma, 0.02 * sigma);
  EXPECT_NEAR(c1 / var, rho, 0.003);
  // Independent processes: the cross-correlation of two of them is ~0.
  GaussMarkov h(2, 1.0, rho, 7);
  double c01 = 0;
  for (int k = 0; k < n; ++k, h.next()) c01 += h.value()[0] * h.value()[1];
  EXPECT_LT(std::abs(c01 / n), 0.05);
  EXPECT_THROW(GaussMarkov(2, 1.0, 1.0, 1), InvalidArgument);
}

struct Fixture {
  geometry::SquareGrid grid;
  geometry::Map pupil;
  Eigen::ArrayXXi petals;
};

Fixture fixture() {
  const LoopInputs in = small().loop_inputs();
  ClosedLoop loop(in);
  return {loop.grid(), loop.pupil(), loop.petal_labels()};
}

TEST(Lwe, ParametricMapIsAnExactPlanePerPetalWithThePistonAsItsMean) {
  const Fixture f = fixture();
  LweInputs in;
  in.rms_m = 100e-9;
  in.tiptilt_fraction = 0.5;
  in.time_constant_s = 0.05;
  LowWindEffect lwe(in, f.grid, f.pupil, f.petals, 1e-3, 0);
  ASSERT_FALSE(lwe.empty());
  const int n_petals = lwe.n_petals();
  ASSERT_EQ(n_petals, 6);
  for (int frame = 0; frame < 3; ++frame) {
    geometry::Map opd = geometry::Map::Zero(f.grid.n, f.grid.n);
    lwe.add_next(opd);
    const Eigen::VectorXd piston = lwe.piston_m(), tip = lwe.tip_m(), tilt = lwe.tilt_m();
    for (int p = 1; p <= n_petals; ++p) {
      // Weighted least-squares plane over the petal's pixels: residual 0, mean = the piston.
      Eigen::Matrix3d nrm = Eigen::Matrix3d::Zero();
      Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
      double sw = 0, swo = 0;
      for (int ix = 0; ix < f.grid.n; ++ix)
        for (int iy = 0; iy < f.grid.n; ++iy) {
          if (f.petals(iy, ix) != p) continue;
          const double w = f.pupil(iy, ix);
          const Eigen::Vector3d a(1.0, f.grid.x_m(ix), f.grid.y_m(iy));
          nrm += w * a * a.transpose();
          rhs += w * opd(iy, ix) * a;
          sw += w;
          swo += w * opd(iy, ix);
        }
      const Eigen::Vector3d plane = nrm.ldlt().solve(rhs);
      double worst = 0;
      for (int ix = 0; ix < f.grid.n; ++ix)
        for (int iy = 0; iy < f.grid.n; ++iy)
          if (f.petals(iy, ix) == p)
            worst = std::max(worst, std::abs(opd(iy, ix) - plane.dot(Eigen::Vector3d(1.0, f.grid.x_m(ix), f.grid.y_m(iy)))));
      EXPECT_LT(worst, 1e-12 * in.rms_m * 10) << "petal " << p;
      EXPECT_NEAR(swo / sw, piston[p - 1], 1e-12 * in.rms_m) << "petal " << p;
    }
    // Outside the labelled pupil: nothing.
    for (Eigen::Index i = 0; i < opd.size(); ++i)
      if (f.petals(i) == 0) {
        ASSERT_EQ(opd(i), 0.0);
      }
    if (frame == 0) {
      // The tilt term alone is a plane whose gradient is across the petal's axis (towards its
      // spiders: perpendicular to phi_p) and whose petal rms is |S_p|; the tip term's gradient
      // is along the axis.
      const Eigen::VectorXd zero = Eigen::VectorXd::Zero(n_petals), one = Eigen::VectorXd::Ones(n_petals);
      for (int term = 0; term < 2; ++term) {
        geometry::Map m = geometry::Map::Zero(f.grid.n, f.grid.n);
        lwe.parametric_map(zero, term == 0 ? one : zero, term == 1 ? one : zero, m);
        for (int p = 1; p <= n_petals; ++p) {
          Eigen::Matrix3d nrm = Eigen::Matrix3d::Zero();
          Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
          double sw = 0, s2 = 0;
          for (int ix = 0; ix < f.grid.n; ++ix)
            for (int iy = 0; iy < f.grid.n; ++iy) {
              if (f.petals(iy, ix) != p) continue;
              const double w = f.pupil(iy, ix);
              const Eigen::Vector3d a(1.0, f.grid.x_m(ix), f.grid.y_m(iy));
              nrm += w * a * a.transpose();
              rhs += w * m(iy, ix) * a;
              sw += w;
              s2 += w * m(iy, ix) * m(iy, ix);
            }
          const Eigen::Vector3d c = nrm.ldlt().solve(rhs);
          const double phi = lwe.petal_axis_rad()[static_cast<std::size_t>(p - 1)];
          const Eigen::Vector2d grad(c[1], c[2]), along(std::cos(phi), std::sin(phi));
          const double cos_angle = grad.dot(along) / grad.norm();
          EXPECT_NEAR(std::abs(cos_angle), term == 0 ? 1.0 : 0.0, 1e-9) << "petal " << p << " term " << term;
          EXPECT_NEAR(std::sqrt(s2 / sw), 1.0, 1e-12) << "petal " << p << " term " << term;
        }
      }
      // The axes are the six sectors' bisectors of the ELT's spiders (30 + 60 k deg): 0, 60, ... deg.
      for (int p = 0; p < n_petals; ++p)
        EXPECT_NEAR(std::remainder(lwe.petal_axis_rad()[static_cast<std::size_t>(p)] - p * units::kPi / 3, 2 * units::kPi), 0.0, 0.02)
            << "petal " << p + 1;
    }
  }
}

TEST(Lwe, CubePlaysAtItsCadenceScaledByMuAndRampsIn) {
  const Fixture f = fixture();
  LweInputs in;
  for (int i = 0; i < 3; ++i) {
    geometry::Map m(f.grid.n, f.grid.n);
    for (Eigen::Index j = 0; j < m.size(); ++j) m(j) = (i + 1) * 1e-8 + 1e-11 * static_cast<double>(j);
    in.cube_m.push_back(m);
  }
  in.cube_rate_hz = 100.0;
  in.mu = 0.75;
  const double dt = 1e-3;
  {
    LowWindEffect lwe(in, f.grid, f.pupil, f.petals, dt, 0);
    for (long k = 0; k < 100; ++k) {
      geometry::Map opd = geometry::Map::Zero(f.grid.n, f.grid.n);
      lwe.add_next(opd);
      const long i = (k / 10) % 3;  // 100 frames/s of the cube at 1 kHz: a new frame every 10
      ASSERT_EQ(lwe_cube_frame(k, 100.0, 1000.0, 3), i) << k;
      const geometry::Map expected = 0.75 * in.cube_m[static_cast<std::size_t>(i)];
      ASSERT_EQ((opd - expected).abs().maxCoeff(), 0.0) << "frame " << k;
    }
  }
  // A cadence that is not a divisor of the loop's: floor(k R / f).
  EXPECT_EQ(lwe_cube_frame(2, 300.0, 1000.0, 5), 0);
  EXPECT_EQ(lwe_cube_frame(4, 300.0, 1000.0, 5), 1);
  EXPECT_EQ(lwe_cube_frame(17, 300.0, 1000.0, 5), 0);  // floor(5.1) = 5 mod 5
  // Ramp-in over 0.2 s from the closure at frame 50: g = 0 up to the closure, (k - 50) / 200
  // after it, 1 from frame 250.
  in.ramp_s = 0.2;
  LowWindEffect ramped(in, f.grid, f.pupil, f.petals, dt, 50);
  for (long k = 0; k < 300; ++k) {
    const double g = lwe_ramp(k, dt, 0.2, 50);
    const double expected_g = k <= 50 ? 0.0 : k >= 250 ? 1.0 : static_cast<double>(k - 50) * dt / 0.2;
    ASSERT_EQ(g, expected_g) << k;
    geometry::Map opd = geometry::Map::Zero(f.grid.n, f.grid.n);
    ramped.add_next(opd);
    const geometry::Map expected = (0.75 * g) * in.cube_m[static_cast<std::size_t>((k / 10) % 3)];
    ASSERT_EQ((opd - expected).abs().maxCoeff(), 0.0) << "frame " << k;
  }
  EXPECT_EQ(lwe_ramp(10, dt, 0.0, 50), 1.0);  // no ramp: full from frame 0
}

TEST(Lwe, BilinearResamplingKeepsConstantAndLinearMaps) {
  const int n = 24;
  for (const auto& [rows, cols] : {std::pair{7, 11}, std::pair{48, 48}, std::pair{24, 5}, std::pair{1, 1}}) {
    Eigen::ArrayXXd c = Eigen::ArrayXXd::Constant(rows, cols, 3.25e-8);
    const geometry::Map rc = resample_bilinear(c, n);
    EXPECT_LT((rc - 3.25e-8).abs().maxCoeff(), 1e-14 * 3.25e-8) << rows << " x " << cols;
    if (rows < 2) continue;
    // A linear map of the extent's coordinates (pixel centres at (j + 1/2) / m of [0, 1]).
    const auto lin = [](double x, double y) { return 1e-8 + 2e-8 * x - 5e-8 * y; };
    Eigen::ArrayXXd l(rows, cols);
    for (int j = 0; j < cols; ++j)
      for (int i = 0; i < rows; ++i) l(i, j) = lin((j + 0.5) / cols, (i + 0.5) / rows);
    const geometry::Map rl = resample_bilinear(l, n);
    double worst = 0;
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) worst = std::max(worst, std::abs(rl(i, j) - lin((j + 0.5) / n, (i + 0.5) / n)));
    EXPECT_LT(worst, 1e-14 * 1e-7) << rows << " x " << cols;
  }
  // The grid's own size is copied exactly.
  Eigen::ArrayXXd r = Eigen::ArrayXXd::Random(n, n);
  EXPECT_EQ((resample_bilinear(r, n) - r).abs().maxCoeff(), 0.0);
  // A non-linear map is not kept (the test can fail): x^2 on 8 pixels read on 24 misses the
  // curvature between the source centres (by up to (1/8)^2 / 8 = 2e-3 of the extent squared).
  Eigen::ArrayXXd q(8, 8);
  for (int j = 0; j < 8; ++j) q.col(j).setConstant(std::pow((j + 0.5) / 8, 2));
  const geometry::Map rq = resample_bilinear(q, n);
  double miss = 0;
  for (int j = 0; j < n; ++j) miss = std::max(miss, std::abs(rq(0, j) - std::pow((j + 0.5) / n, 2)));
  EXPECT_GT(miss, 1e-3);
}

TEST(Lwe, BadKeysAreNamed) {
  SimOptions o;
  o.lwe_mu = -1;
  o.lwe_rms_nm = std::nan("");
  o.lwe_tiptilt_fraction = -0.5;
  o.lwe_time_constant_s = 0;
  o.lwe_ramp_s = -0.2;
  o.lwe_fits = "cube.fits";
  o.windshake_rms_mas = -2;
  const std::string all = testing::validation_problems(o);
  for (const char* key : {"validation.lwe_mu", "validation.lwe_rms_nm", "validation.lwe_tiptilt_fraction",
                          "validation.lwe_time_constant_s", "validation.lwe_ramp_s", "validation.lwe_fits_rate_hz",
                          "validation.windshake_rms_mas"})
    EXPECT_NE(all.find(key), std::string::npos) << key << " missing in\n" << all;
  EXPECT_EQ([] {
    Problems q;
    SimOptions().validate(q, "validation");
    return q.to_string();
  }(), "");
  // A cube frame not on the grid, a cube without a cadence.
  const Fixture f = fixture();
  LweInputs in;
  in.cube_m.push_back(geometry::Map::Zero(f.grid.n + 1, f.grid.n));
  in.cube_rate_hz = 10;
  try {
    LowWindEffect(in, f.grid, f.pupil, f.petals, 1e-3, 0);
    ADD_FAILURE() << "a cube off the grid accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("validation.lwe_fits[0]"), std::string::npos) << e.what();
  }
  in.cube_m[0] = geometry::Map::Zero(f.grid.n, f.grid.n);
  in.cube_rate_hz = 0;
  try {
    LowWindEffect(in, f.grid, f.pupil, f.petals, 1e-3, 0);
    ADD_FAILURE() << "a cube without a cadence accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("validation.lwe_fits_rate_hz"), std::string::npos) << e.what();
  }
}

TEST(Lwe, LargeLweDegradesThePetalMetricAndMuZeroIsBitIdentical) {
  // No turbulence, no noise: the residual is what the loop leaves of the LWE. A large, fast LWE
  // (300 nm piston rms per petal, tau = 20 ms, the loop's 16 x 16 M4 cannot follow its steps)
  // raises the worst petal piston rms far above the run without it; mu = 0 must not change a
  // single bit of the run (same time series, same metrics).
  const auto run = [](double mu, double rms_nm) {
    SimOptions o;
    o.n_frames = 120;
    o.warmup_frames = 40;
    o.modal_residuals = false;
    o.thresholds.min_strehl = 0;
    o.thresholds.max_petal_piston_nm = 0;
    o.lwe_mu = mu;
    o.lwe_rms_nm = rms_nm;
    o.lwe_time_constant_s = 0.02;
    LoopInputs in = small().loop_inputs();
    in.turbulence = false;
    apply_scenarios(o, in);
    ClosedLoop loop(in);
    EXPECT_EQ(loop.lwe().empty(), mu == 0.0 || rms_nm == 0.0);
    return run_validation(loop, o, {});
  };
  const ValidationResult none = run(1.0, 0.0), zero = run(0.0, 300.0), large = run(1.0, 300.0);
  std::printf("[ measured ] worst petal piston rms: no LWE %.3g nm, LWE 300 nm rms %.1f nm; Strehl %.4f -> %.4f\n",
              none.max_petal_piston_rms_nm(), large.max_petal_piston_rms_nm(), none.metrics.strehl_peak,
              large.metrics.strehl_peak);
  EXPECT_GT(large.max_petal_piston_rms_nm(), 20.0);
  EXPECT_GT(large.max_petal_piston_rms_nm(), 100.0 * std::max(none.max_petal_piston_rms_nm(), 1e-3));
  EXPECT_LT(large.metrics.strehl_peak, none.metrics.strehl_peak);
  EXPECT_EQ(zero.strehl_t, none.strehl_t);
  EXPECT_EQ(zero.tip_mas_t, none.tip_mas_t);
  EXPECT_EQ(zero.petal_piston_nm_t, none.petal_piston_nm_t);
  EXPECT_EQ(zero.metrics.strehl_peak, none.metrics.strehl_peak);
  EXPECT_EQ(zero.metrics.wavefront_rms_nm, none.metrics.wavefront_rms_nm);
}

}  // namespace
}  // namespace srtc::sim
