// The true system of a validation (srtc/sim/true_system.hpp; issue 15 item 1): each error is off
// by default and bit-identical to none at 0, refused with its field named when out of its rules,
// and has exactly its effect: the mis-modulated sensor's tilts have the radius r + e and its
// tip-tilt optical gain falls with the radius; an integer face shift moves the pupil images by
// exactly that many pixels (all faces: the whole output plane; one face: its image); the IF
// gains and widths have their statistics and act on the true c2p column by column; the true
// missing segments and flowers are dark in the simulated pupil only.
#include "srtc/sim/true_system.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/scenarios.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"
#include "testing/small_loop.hpp"

namespace srtc::sim {
namespace {

const testing::SmallLoop& small() { return testing::shared_small_loop(); }

using testing::validation_problems;

geometry::Map calibration_pupil_map() {
  const LoopInputs in = small().loop_inputs();
  return simulated_pupil(in.pupil, in.rotation_deg, geometry::WfsGrid(in.wfs.grid).pupil_grid());
}

/// The tip-tilt optical gain of a sensor: the mean Sx of a small x tilt (reference subtracted)
/// per radian of tilt phase across one pupil pixel.
double tilt_gain(wfs::PyramidWfs& w, double tilt_rad_per_px) {
  const auto& l = w.layout();
  geometry::Map opd(l.n_pupil, l.n_pupil);
  const double c = 0.5 * (l.n_pupil - 1);
  for (int ix = 0; ix < l.n_pupil; ++ix)
    for (int iy = 0; iy < l.n_pupil; ++iy) opd(iy, ix) = tilt_rad_per_px * (ix - c) * w.options().wavelength_m / (2 * units::kPi);
  const Eigen::VectorXd s = w.signals(w.detector_image(opd));
  return s.head(w.n_valid_subapertures()).mean() / tilt_rad_per_px;
}

TEST(TrueSystem, DefaultsAreOffAndZeroIsBitIdenticalToNone) {
  const SimOptions o;
  EXPECT_EQ(validation_problems(o), "");
  LoopInputs none = small().loop_inputs();
  const geometry::PupilOptions pupil0 = none.pupil;
  apply_scenarios(o, none);
  EXPECT_FALSE(none.true_errors.wfs_differs());
  EXPECT_TRUE(none.true_errors.face_shifts_px.empty());
  EXPECT_EQ(none.true_errors.m4_gain.size(), 0);
  EXPECT_EQ(none.true_errors.m4_width_factor.size(), 0);
  EXPECT_EQ(none.pupil.missing_segments, pupil0.missing_segments);
  EXPECT_EQ(none.pupil.missing_flowers, pupil0.missing_flowers);
  // Every key given at 0 (and the per-face list as 8 zeros): the same loop, bit for bit.
  SimOptions zero;
  zero.modulation_error_lambda_over_d = 0.0;
  zero.pupil_face_shift_px = 0.0;
  zero.pupil_face_shifts_px.assign(8, 0.0);
  zero.true_m4_gain_error_rms = 0.0;
  zero.true_m4_shape_error_rms = 0.0;
  LoopInputs in = small().loop_inputs();
  apply_scenarios(zero, in);
  EXPECT_FALSE(in.true_errors.wfs_differs());
  in.turbulence = none.turbulence = false;
  in.static_opd_m = none.static_opd_m = small().mode_opd(Eigen::VectorXd::LinSpaced(small().s2m.rows(), 1e-9, 3e-9));
  ClosedLoop a(none), b(in);
  EXPECT_EQ((a.c2p_true() - b.c2p_true()).norm(), 0.0f);
  EXPECT_EQ((a.wfs().reference_signals() - b.wfs().reference_signals()).norm(), 0.0);
  a.run(5);
  b.run(5);
  EXPECT_EQ((a.mirror_positions() - b.mirror_positions()).norm(), 0.0f);
  EXPECT_EQ(a.last_residual_rms_m(), b.last_residual_rms_m());
}

TEST(TrueSystem, BadValuesAreRefusedWithTheFieldNamed) {
  SimOptions o;
  o.modulation_error_lambda_over_d = std::nan("");
  o.pupil_face_shift_px = 1e3;
  o.pupil_face_shifts_px = {0.1, 0.2, 0.3};
  o.true_m4_gain_error_rms = -0.1;
  o.true_m4_shape_error_rms = 0.5;
  o.true_missing_segments = {3, -1};
  o.true_missing_flowers = {-2};
  const std::string all = validation_problems(o);
  for (const char* key : {"validation.modulation_error_lambda_over_d", "validation.pupil_face_shift_px",
                          "validation.pupil_face_shifts_px", "validation.true_m4_gain_error_rms",
                          "validation.true_m4_shape_error_rms", "validation.true_missing_segments[1]",
                          "validation.true_missing_flowers[0]"})
    EXPECT_NE(all.find(key), std::string::npos) << key << " missing in\n" << all;
  // What needs the pupil or the sensor: a segment past the ring, a radius error that leaves no
  // modulation.
  const auto refused = [](const SimOptions& bad, const char* key) {
    EXPECT_EQ(validation_problems(bad), "");
    LoopInputs in = small().loop_inputs();
    try {
      apply_true_system(bad, in);
      ADD_FAILURE() << key << " accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  };
  SimOptions segment;
  segment.true_missing_segments = {798};
  refused(segment, "validation.true_missing_segments[0]");
  SimOptions flower;
  flower.true_missing_flowers = {10, 5000};
  refused(flower, "validation.true_missing_flowers[1]");
  SimOptions radius;
  radius.modulation_error_lambda_over_d = -small().config.wfs.modulation_radius_lambda_over_d;
  refused(radius, "validation.modulation_error_lambda_over_d");
}

TEST(TrueSystem, MisModulationHasTheChangedRadiusAndLowersTheTiltGain) {
  const wfs::PyramidOptions nominal = small().config.wfs;
  const double r = nominal.modulation_radius_lambda_over_d;
  const geometry::Map pupil = calibration_pupil_map();
  wfs::PyramidWfs w0(pupil, nominal);
  double gain[3] = {0, 0, 0};
  const double errors[3] = {-1.0, 0.0, 1.0};
  for (int i = 0; i < 3; ++i) {
    TrueSystemErrors e;
    e.modulation_error_lambda_over_d = errors[i];
    wfs::PyramidWfs w(pupil, true_wfs_options(nominal, e));
    // alpha_k = 2 pi (r + e) dx / D, on as many points as the nominal sensor.
    ASSERT_EQ(w.n_modulation_points(), w0.n_modulation_points());
    const double alpha = 2 * units::kPi * (r + errors[i]) * w.layout().pixel_m / nominal.lambda_over_d_diameter_m;
    for (const Eigen::Vector2d& t : w.modulation_tilts()) EXPECT_NEAR(t.norm(), alpha, 1e-12 * alpha);
    gain[i] = tilt_gain(w, 1e-3);
  }
  std::printf("[ measured ] tilt optical gain at r = %.0f, %.0f, %.0f lambda/D: %.4f, %.4f, %.4f\n", r - 1, r, r + 1,
              gain[0], gain[1], gain[2]);
  // A larger radius keeps the spot on each face for a larger share of the modulation circle,
  // whatever the small tilt: a smaller gain (strictly decreasing with r).
  EXPECT_GT(gain[0], gain[1]);
  EXPECT_GT(gain[1], gain[2]);
  // In the loop: the true sensor is mis-modulated, its reference is the nominal sensor's.
  SimOptions o;
  o.modulation_error_lambda_over_d = 0.2;
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  apply_scenarios(o, in);
  ClosedLoop loop(in);
  const double alpha = 2 * units::kPi * (r + 0.2) * loop.wfs().layout().pixel_m / nominal.lambda_over_d_diameter_m;
  EXPECT_NEAR(loop.wfs().modulation_tilts().front().norm(), alpha, 1e-12 * alpha);
  wfs::PyramidWfs ref(loop.pupil(), nominal);
  ref.set_valid_subapertures(small().valid);
  EXPECT_EQ((loop.wfs().reference_signals() - ref.reference_signals()).norm(), 0.0);
}

TEST(TrueSystem, FaceShiftsOfTheCommonAndPerFaceForms) {
  EXPECT_TRUE(face_shifts_px(0.0, {}).empty());
  const std::vector<double> c = face_shifts_px(0.14, {});
  const std::vector<double> expected = {0.14, 0.14, -0.14, 0.14, -0.14, -0.14, 0.14, -0.14};  // outwards
  ASSERT_EQ(c.size(), 8u);
  for (std::size_t i = 0; i < 8; ++i) EXPECT_EQ(c[i], expected[i]) << i;
  const std::vector<double> both = face_shifts_px(0.1, {1, 2, 3, 4, 5, 6, 7, 8});
  EXPECT_DOUBLE_EQ(both[0], 1.1);
  EXPECT_DOUBLE_EQ(both[7], 8 - 0.1);
  // Detector pixels -> pupil pixels (x pixels_per_subaperture), added to wfs.face_shifts_px.
  wfs::PyramidOptions nominal = small().config.wfs;
  nominal.face_shifts_px = {0.5, 0, 0, 0, 0, 0, 0, 0};
  TrueSystemErrors e;
  e.face_shifts_px = c;
  const wfs::PyramidOptions t = true_wfs_options(nominal, e);
  const int p = nominal.grid.pixels_per_subaperture;
  EXPECT_DOUBLE_EQ(t.face_shifts_px[0], 0.5 + p * 0.14);
  EXPECT_DOUBLE_EQ(t.face_shifts_px[2], -p * 0.14);  // x2: image 2 (top left) moves to -x
  EXPECT_DOUBLE_EQ(t.face_shifts_px[3], p * 0.14);   // y2: and to +y
}

TEST(TrueSystem, AnIntegerFaceShiftMovesTheImageByExactlyThatManyPixels) {
  const wfs::PyramidOptions nominal = small().config.wfs;
  const geometry::Map pupil = calibration_pupil_map();
  wfs::PyramidWfs w0(pupil, nominal);
  const int p = nominal.grid.pixels_per_subaperture, n = w0.layout().n_fft, n_sub = w0.layout().n_sub;
  geometry::Map opd = small().mode_opd(Eigen::VectorXd::LinSpaced(small().s2m.rows(), 5e-9, -5e-9));
  // (a) All four faces by (+1, -1) detector pixel: the focal-plane mask gains one global phase
  // ramp, so the whole output plane moves by (+p, -p) pupil pixels (circularly), to float rounding.
  {
    TrueSystemErrors e;
    e.face_shifts_px = {1, -1, 1, -1, 1, -1, 1, -1};
    wfs::PyramidWfs w(pupil, true_wfs_options(nominal, e));
    const Eigen::ArrayXXd a = w0.full_plane_intensity(opd), b = w.full_plane_intensity(opd);
    double worst = 0;
    for (int ix = 0; ix < n; ++ix)
      for (int iy = 0; iy < n; ++iy)
        worst = std::max(worst, std::abs(b((iy - p + n) % n, (ix + p) % n) - a(iy, ix)));
    std::printf("[ measured ] all faces (+1, -1) px: largest difference from the rolled plane %.3g of its peak\n",
                worst / a.maxCoeff());
    EXPECT_LT(worst, 1e-5 * a.maxCoeff());
  }
  // (b) Face 1 alone by (+1, 0) px is, exactly, faces 2, 3, 4 by (-1, 0) px with the whole plane
  // then rolled by +p: the shift of one face is a translation of that face's light against the
  // others' (the mask's phase ramp on that face only), nothing else.
  {
    TrueSystemErrors e1, e234;
    e1.face_shifts_px = {1, 0, 0, 0, 0, 0, 0, 0};
    e234.face_shifts_px = {0, 0, -1, 0, -1, 0, -1, 0};
    wfs::PyramidWfs w1(pupil, true_wfs_options(nominal, e1)), w234(pupil, true_wfs_options(nominal, e234));
    const Eigen::ArrayXXd a = w234.full_plane_intensity(opd), b = w1.full_plane_intensity(opd);
    double worst = 0;
    for (int ix = 0; ix < n; ++ix)
      for (int iy = 0; iy < n; ++iy) worst = std::max(worst, std::abs(b(iy, (ix + p) % n) - a(iy, ix)));
    std::printf("[ measured ] face 1 by +1 px vs faces 2-4 by -1 px rolled: largest difference %.3g of the peak\n",
                worst / a.maxCoeff());
    EXPECT_LT(worst, 1e-5 * a.maxCoeff());
  }
  // (c) On the detector: image I1 moves by about one pixel, the others stay, up to the light that
  // crosses between the faces (diffracted by the pyramid's edges: it interferes with the other
  // faces' light and does not move with it) and the column of I1 that leaves its block (the
  // pupil fills the grid): measured by the images' flux centroids.
  {
    TrueSystemErrors e;
    e.face_shifts_px = {1, 0, 0, 0, 0, 0, 0, 0};
    wfs::PyramidWfs w(pupil, true_wfs_options(nominal, e));
    const Eigen::ArrayXXd a = w0.detector_image(opd), b = w.detector_image(opd);
    const auto centroid = [n_sub](const Eigen::ArrayXXd& img, int q) {
      const int r0 = wfs::kQuadrantSignY[static_cast<std::size_t>(q)] > 0 ? n_sub : 0;
      const int c0 = wfs::kQuadrantSignX[static_cast<std::size_t>(q)] > 0 ? n_sub : 0;
      const Eigen::ArrayXXd block = img.block(r0, c0, n_sub, n_sub);
      double sx = 0, sy = 0;
      for (int ix = 0; ix < n_sub; ++ix)
        for (int iy = 0; iy < n_sub; ++iy) sx += ix * block(iy, ix), sy += iy * block(iy, ix);
      return Eigen::Vector2d(sx / block.sum(), sy / block.sum());
    };
    for (int q = 0; q < 4; ++q) {
      const Eigen::Vector2d d = centroid(b, q) - centroid(a, q);
      std::printf("[ measured ] face 1 by (+1, 0) px: image I%d centroid moved by (%.4f, %.4f) px\n", q + 1, d.x(), d.y());
      if (q == 0) {
        EXPECT_GT(d.x(), 0.7);
        EXPECT_LT(d.x(), 1.0);
      } else {
        EXPECT_LT(std::abs(d.x()), 0.05) << "image " << q + 1;
      }
      EXPECT_LT(std::abs(d.y()), 0.2) << "image " << q + 1;
    }
  }
  // In the loop: a sub-pixel offset with the nominal reference makes a flat wavefront read
  // non-zero signals (the offset is an error the RTC does not know), a zero offset reads 0.
  SimOptions o;
  o.pupil_face_shift_px = 0.14;
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  apply_scenarios(o, in);
  ClosedLoop loop(in);
  const Eigen::VectorXd flat = loop.wfs().signals(loop.wfs().reference_image());
  wfs::PyramidWfs ref(loop.pupil(), nominal);
  ref.set_valid_subapertures(small().valid);
  EXPECT_EQ((loop.wfs().reference_signals() - ref.reference_signals()).norm(), 0.0);
  std::printf("[ measured ] 0.14 px outwards: flat-wavefront signals rms %.3g (nominal reference subtracted)\n",
              std::sqrt(flat.squaredNorm() / static_cast<double>(flat.size())));
  EXPECT_GT(flat.norm(), 1e-3 * std::sqrt(static_cast<double>(flat.size())));
  EXPECT_LT(ref.signals(ref.reference_image()).norm(), 1e-12);
}

TEST(TrueSystem, IfGainAndWidthErrorsHaveTheirStatistics) {
  const int n = 40000;
  const M4IfErrors e = draw_m4_if_errors(n, 0.05, 0.1, 11);
  ASSERT_EQ(e.gain.size(), n);
  ASSERT_EQ(e.width_factor.size(), n);
  const auto mean_std = [](const Eigen::ArrayXd& v, double& mean, double& sd) {
    mean = v.mean();
    sd = std::sqrt((v - mean).square().sum() / static_cast<double>(v.size() - 1));
  };
  double mg, sg, mw, sw;
  mean_std(e.gain.array(), mg, sg);
  mean_std(e.width_factor.array().log(), mw, sw);
  std::printf("[ measured ] %d gains: mean %.5f, rms %.5f; log widths: mean %.5f, rms %.5f\n", n, mg, sg, mw, sw);
  // Means to 4 standard errors, rms to 5 % (the standard error of an rms over 40,000 draws is 0.35 %).
  EXPECT_NEAR(mg, 1.0, 4 * 0.05 / std::sqrt(n));
  EXPECT_NEAR(sg, 0.05, 0.05 * 0.05);
  EXPECT_NEAR(mw, 0.0, 4 * 0.1 / std::sqrt(n));
  EXPECT_NEAR(sw, 0.1, 0.05 * 0.1);
  // Independent of each other, reproducible by the seed, different for another seed.
  const Eigen::ArrayXd zg = (e.gain.array() - mg) / sg, zw = (e.width_factor.array().log() - mw) / sw;
  EXPECT_LT(std::abs((zg * zw).mean()), 4.0 / std::sqrt(n));
  EXPECT_EQ((draw_m4_if_errors(n, 0.05, 0.1, 11).gain - e.gain).norm(), 0.0);
  EXPECT_GT((draw_m4_if_errors(n, 0.05, 0.1, 12).gain - e.gain).norm(), 1.0);
  // Zero rms: no vector (the nominal IFs, bit for bit).
  const M4IfErrors none = draw_m4_if_errors(n, 0.0, 0.0, 11);
  EXPECT_EQ(none.gain.size(), 0);
  EXPECT_EQ(none.width_factor.size(), 0);
  EXPECT_THROW(draw_m4_if_errors(n, 0.31, 0.0, 1), InvalidArgument);
}

TEST(TrueSystem, IfErrorsActOnTheTrueC2pColumnByColumn) {
  const LoopInputs base = small().loop_inputs();
  const dm::M4 m4(base.m4);
  const geometry::SquareGrid grid = geometry::WfsGrid(base.wfs.grid).pupil_grid();
  const Eigen::SparseMatrix<double> nominal = m4.c2p(grid, 0.0, {});
  // An empty width vector is the nominal c2p exactly.
  EXPECT_EQ((m4.c2p(grid, 0.0, {}, Eigen::VectorXd()) - nominal).norm(), 0.0);
  // One width factor s for every actuator = the model with coupling c^(1 / s^2) and support s x
  // the model's (f(r / s) = c^((r / (s p))^2)).
  const double s = 1.15;
  dm::M4Options wide = base.m4;
  wide.coupling = std::pow(base.m4.coupling, 1.0 / (s * s));
  wide.support_radius_pitches = base.m4.support_radius_pitches * s;
  const Eigen::SparseMatrix<double> uniform = m4.c2p(grid, 0.0, {}, Eigen::VectorXd::Constant(m4.n_actuators(), s));
  const Eigen::SparseMatrix<double> expected = dm::M4(wide).c2p(grid, 0.0, {});
  EXPECT_LT((uniform - expected).norm(), 1e-12 * expected.norm());
  // In the loop: column a of the true c2p is g_a times the column of width s_a.
  SimOptions o;
  o.true_m4_gain_error_rms = 0.1;
  o.true_m4_shape_error_rms = 0.1;
  LoopInputs in = small().loop_inputs();
  in.turbulence = false;
  apply_scenarios(o, in);
  ASSERT_EQ(in.true_errors.m4_gain.size(), m4.n_actuators());
  ASSERT_EQ(in.true_errors.m4_width_factor.size(), m4.n_actuators());
  const ClosedLoop loop(in);
  const Eigen::SparseMatrix<double> widths = m4.c2p(grid, 0.0, {}, in.true_errors.m4_width_factor);
  const Eigen::MatrixXd want = Eigen::MatrixXd(widths) * in.true_errors.m4_gain.asDiagonal();
  const Eigen::MatrixXd got = Eigen::MatrixXd(loop.c2p_true().cast<double>());
  EXPECT_LT((got - want).norm(), 1e-6 * want.norm());  // c2p_true is float
  // Column by column against a brute-force evaluation of g_a 2 c^((r / (s_a p))^2).
  const Eigen::Index a = 7;
  const double g = in.true_errors.m4_gain[a], sa = in.true_errors.m4_width_factor[a];
  const Eigen::Vector2d pa = m4.positions_m().row(a).transpose();
  for (Eigen::SparseMatrix<double>::InnerIterator it(widths, a); it; ++it) {
    const int ix = static_cast<int>(it.row()) / grid.n, iy = static_cast<int>(it.row()) % grid.n;
    const double r = (Eigen::Vector2d(grid.x_m(ix), grid.y_m(iy)) - pa).norm();
    const double f = 2.0 * std::pow(base.m4.coupling, std::pow(r / (sa * base.m4.pitch_m), 2));
    EXPECT_NEAR(got(it.row(), a), g * f, 1e-6 * f) << "pixel " << it.row();
  }
}

/// Three interior flowers clear of the spiders: in petals 1, 3, 5 the segment with all 6
/// neighbours closest to the petal's middle direction (60 (k - 1) deg) at 10 m from the centre.
std::vector<int> three_flowers(const geometry::ElPupil& pupil) {
  std::vector<int> out;
  for (int petal : {1, 3, 5}) {
    const double a = (petal - 1) * 60.0 * units::kPi / 180.0;
    const Eigen::Vector2d target = 10.0 * Eigen::Vector2d(std::cos(a), std::sin(a));
    int best = -1;
    double best_d = 1e300;
    for (const auto& s : pupil.all_segments())
      if (pupil.neighbours(s.index).size() == 6 && (s.centre_m - target).norm() < best_d)
        best = s.index, best_d = (s.centre_m - target).norm();
    out.push_back(best);
  }
  std::printf("[ measured ] flowers clear of the spiders: %d, %d, %d\n", out[0], out[1], out[2]);
  return out;
}

TEST(TrueSystem, MissingSegmentsAndFlowersAreDarkInTheTruePupilOnly) {
  const LoopInputs base = small().loop_inputs();
  const geometry::ElPupil cal(base.pupil);
  SimOptions o;
  o.true_missing_flowers = three_flowers(cal);
  ASSERT_EQ(o.true_missing_flowers.size(), 3u);
  o.true_missing_segments = {133, 399};  // the first segments of petals 2 and 4: no flower's
  LoopInputs in = base;
  in.turbulence = false;
  apply_scenarios(o, in);
  const geometry::ElPupil truth = geometry::ElPupil(in.pupil);
  EXPECT_EQ(cal.n_segments() - truth.n_segments(), 21 + 2);
  ClosedLoop loop(in);
  const geometry::SquareGrid& grid = loop.grid();
  const geometry::Map cal_map = calibration_pupil_map();
  // The calibration's pupil is unchanged by the validation keys.
  EXPECT_EQ((cal_map - simulated_pupil(base.pupil, base.rotation_deg, grid)).abs().maxCoeff(), 0.0);
  // The removed area: the sampled coverage's loss equals the analytic area of the removed
  // segments (polygons minus the spiders over them).
  const double removed_m2 = (cal_map - loop.pupil()).sum() * grid.pixel_m * grid.pixel_m;
  std::printf("[ measured ] 23 segments removed: %.6f m^2 of coverage, analytic %.6f m^2\n", removed_m2,
              cal.area_m2() - truth.area_m2());
  EXPECT_NEAR(removed_m2, cal.area_m2() - truth.area_m2(), 1e-9 * cal.area_m2());
  // Each segment polygon: shoelace area, about (sqrt 3 / 2) (pitch - gap)^2 each.
  double polygons = 0;
  std::set<int> removed;
  for (const auto& s : cal.segments()) removed.insert(s.index);
  for (const auto& s : truth.segments()) removed.erase(s.index);
  ASSERT_EQ(removed.size(), 23u);
  for (int idx : removed) {
    const auto& c = cal.all_segments()[static_cast<std::size_t>(idx)].corners_m;
    double a = 0;
    for (int v = 0; v < 6; ++v) a += c(0, v) * c(1, (v + 1) % 6) - c(0, (v + 1) % 6) * c(1, v);
    polygons += 0.5 * std::abs(a);
  }
  // The flowers are clear of the spiders, the two single segments (the first of petals 2 and 4,
  // beside a spider) may lie partly under one.
  EXPECT_LE(removed_m2, polygons * (1 + 1e-9));
  EXPECT_GT(removed_m2, polygons - 2 * polygons / 23);
  // Transmission 0 on every pixel whose centre lies in a removed segment, away from any kept one.
  int dark = 0;
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy)
      if (cal_map(iy, ix) > 0.9 && loop.pupil()(iy, ix) < 1e-12) ++dark;
  EXPECT_GT(dark, 0);
  for (int idx : removed) {
    const Eigen::Vector2d c = cal.all_segments()[static_cast<std::size_t>(idx)].centre_m;
    const int ix = static_cast<int>(std::lround(c.x() / grid.pixel_m + 0.5 * (grid.n - 1)));
    const int iy = static_cast<int>(std::lround(c.y() / grid.pixel_m + 0.5 * (grid.n - 1)));
    EXPECT_LT(loop.pupil()(iy, ix), cal_map(iy, ix)) << "segment " << idx;
  }
  // The CM's valid subapertures and signals stay the calibration's.
  EXPECT_TRUE((loop.wfs().valid_subapertures() == small().valid).all());
  EXPECT_EQ(loop.n_signals(), static_cast<int>(small().s2m.cols()));
}

}  // namespace
}  // namespace srtc::sim
