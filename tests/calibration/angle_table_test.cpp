// Tests of the angle table (srtc/calibration/angle_table.hpp): the domain map, the entry grid,
// the pupil's 6-fold and mirror symmetries and what they imply for the IM (checked by computing
// the IM at the symmetric angles), the fixed index sets, and linear interpolation converging
// with the step.
#include "srtc/calibration/angle_table.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "srtc/core/error.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::calibration {
namespace {

AngleSymmetry symmetric() {
  AngleSymmetry s;
  s.period_deg = 60.0;
  s.mirror = true;
  return s;
}

TEST(AngleTable, AnglesMapIntoTheFundamentalDomain) {
  const AngleSymmetry s = symmetric();
  struct Case {
    double theta, angle;
    bool mirrored;
  };
  for (const Case& c : {Case{0, 0, false}, Case{17, 17, false}, Case{30, 30, false}, Case{33, 27, true},
                        Case{60, 0, false}, Case{77, 17, false}, Case{-17, 17, true}, Case{372, 12, false},
                        Case{59.75, 0.25, true}, Case{-360, 0, false}}) {
    const DomainAngle d = to_domain(c.theta, s);
    EXPECT_NEAR(d.angle_deg, c.angle, 1e-9) << c.theta;
    EXPECT_EQ(d.mirrored, c.mirrored) << c.theta;
  }
  AngleSymmetry none;  // no symmetry: the whole circle, never mirrored
  EXPECT_NEAR(to_domain(-17, none).angle_deg, 343, 1e-9);
  EXPECT_FALSE(to_domain(-17, none).mirrored);
  EXPECT_THROW(to_domain(std::nan(""), s), InvalidArgument);
  EXPECT_THROW(to_domain(INFINITY, s), InvalidArgument);
}

TEST(AngleTable, EntriesBracketsAndBadRanges) {
  const AngleSymmetry s = symmetric();
  const std::vector<double> a = table_angles(0, 30, 2.5, s);
  ASSERT_EQ(a.size(), 13u);
  EXPECT_DOUBLE_EQ(a.back(), 30.0);
  const Bracket b = bracket(a, 6.0);
  EXPECT_EQ(b.lo, 2);
  EXPECT_EQ(b.hi, 3);
  EXPECT_NEAR(b.weight, 0.4, 1e-12);
  EXPECT_EQ(bracket(a, 30.0).hi, 12);
  EXPECT_NEAR(bracket(a, 30.0).weight, 1.0, 1e-12);
  EXPECT_EQ(nearest(a, 6.0), 2);
  EXPECT_EQ(nearest(a, 6.5), 3);
  EXPECT_THROW(bracket(a, 30.5), InvalidArgument);
  EXPECT_THROW(table_angles(0, 31, 1, s), InvalidArgument);   // beyond the domain
  EXPECT_THROW(table_angles(-1, 10, 1, s), InvalidArgument);
  EXPECT_THROW(table_angles(0, 10, 0, s), InvalidArgument);
  EXPECT_THROW(table_angles(10, 0, 1, s), InvalidArgument);
  EXPECT_THROW(table_angles(0, 30, std::nan(""), s), InvalidArgument);
  EXPECT_THROW(table_angles(0, 30, 1e-6, s, 1000), InvalidArgument);  // too many entries
  // A sub-range of the domain (the entries bracketing a few test angles) is allowed.
  EXPECT_EQ(table_angles(16, 18, 1, s).size(), 3u);
}

TEST(AngleTable, TheElPupilIsSixFoldAndMirrorSymmetricAndAsymmetricPupilsAreDetected) {
  auto sys = testing::small_elt_24();
  const geometry::SquareGrid g = sys->wfs.pupil_grid();
  const AngleSymmetry s = detect_symmetry(sys->options.pupil, g, {});
  EXPECT_EQ(s.period_deg, 60.0) << s.message;
  EXPECT_TRUE(s.mirror) << s.message;
  EXPECT_LT(s.max_periodic_error, 1e-9);
  EXPECT_LT(s.max_mirror_error, 1e-9);
  EXPECT_DOUBLE_EQ(s.domain_hi_deg(), 30.0);

  geometry::PupilOptions missing = sys->options.pupil;
  missing.missing_segments = {5};
  const AngleSymmetry m = detect_symmetry(missing, g, {});
  EXPECT_EQ(m.period_deg, 360.0);
  EXPECT_FALSE(m.mirror);
  EXPECT_NE(m.message.find("widens"), std::string::npos) << m.message;

  geometry::PupilOptions unequal = sys->options.pupil;
  unequal.spider_widths_m = {0.54, 1.5, 0.54, 0.54, 0.54, 0.54};
  EXPECT_EQ(detect_symmetry(unequal, g, {}).period_deg, 360.0);

  wfs::PyramidOptions shifted;
  shifted.face_shifts_px = {0.2, 0.0, 0, 0, 0, 0, 0, 0};
  const AngleSymmetry f = detect_symmetry(sys->options.pupil, g, shifted);
  EXPECT_EQ(f.period_deg, 60.0);
  EXPECT_FALSE(f.mirror);
}

struct TableSystem {
  std::unique_ptr<testing::SampleSystem> sys = testing::small_elt_16();
  AngleSymmetry symmetry;
  geometry::Map union_pupil;
  wfs::PyramidOptions wfs_options;
  wfs::BoolMap valid;
  std::unique_ptr<dm::VirtualDm> vdm;
  std::vector<int> columns;
  ImOptions options;
  TableSystem() {
    const geometry::SquareGrid g = sys->wfs.pupil_grid();
    wfs_options.grid = sys->options.wfs;
    wfs_options.noise.enabled = false;
    symmetry = detect_symmetry(sys->options.pupil, g, wfs_options);
    union_pupil = table_union_pupil(sys->options.pupil, g, symmetry);
    valid = wfs::PyramidWfs(union_pupil, wfs_options).valid_subapertures();
    valid = valid || wfs::BoolMap(valid.colwise().reverse());
    vdm = std::make_unique<dm::VirtualDm>(sys->wfs, union_pupil, sys->options.vdm);
    for (int j = 0; j < vdm->n_valid(); ++j) columns.push_back(j);
    options.n_threads = 2;
  }
  TableEntry entry(double deg) const {
    return compute_table_entry(sys->options.pupil, deg, sys->wfs, wfs_options, valid, *vdm, columns, options);
  }
  std::vector<int> grid_indices() const { return {vdm->valid_indices().begin(), vdm->valid_indices().end()}; }
};

const TableSystem& table_system() {
  static TableSystem t;
  return t;
}

TEST(AngleTable, UnionSetsContainEveryAngleAndAreMirrorSymmetric) {
  const TableSystem& t = table_system();
  // Every subaperture valid on the actual pupil at any angle is in the fixed set.
  for (double deg : {0.0, 11.0, 17.0, 29.0, 44.0}) {
    const geometry::Map p = geometry::ElPupil(t.sys->options.pupil).rotated(deg).sample(t.sys->wfs.pupil_grid());
    const wfs::PyramidWfs w(p, t.wfs_options);
    EXPECT_EQ((w.valid_subapertures() && !t.valid).count(), 0) << deg;
    const dm::VirtualDm v(t.sys->wfs, p, t.sys->options.vdm);
    for (int gi : v.valid_indices())
      EXPECT_TRUE(std::find(t.vdm->valid_indices().begin(), t.vdm->valid_indices().end(), gi) != t.vdm->valid_indices().end())
          << deg;
  }
  // The mirror map is an involution with signs +1 on Sx, -1 on Sy.
  const MirrorMap m = make_mirror_map(t.valid, wfs::SignalType::kSlopes, t.grid_indices(), t.vdm->n_side());
  for (std::size_t r = 0; r < m.signal.size(); ++r) EXPECT_EQ(m.signal[m.signal[r]], static_cast<int>(r));
  for (std::size_t j = 0; j < m.vdm.size(); ++j) EXPECT_EQ(m.vdm[m.vdm[j]], static_cast<int>(j));
  const Eigen::Index nv = t.valid.count();
  EXPECT_EQ(m.sign.head(nv).minCoeff(), 1.0);
  EXPECT_EQ(m.sign.tail(nv).maxCoeff(), -1.0);
  // An asymmetric set is refused.
  wfs::BoolMap bad = t.valid;
  for (int iy = 0, done = 0; iy < bad.rows() && !done; ++iy)
    for (int ix = 0; ix < bad.cols() && !done; ++ix)
      if (bad(iy, ix) && iy != bad.rows() - 1 - iy) bad(iy, ix) = false, done = 1;
  EXPECT_THROW(make_mirror_map(bad, wfs::SignalType::kSlopes, t.grid_indices(), t.vdm->n_side()), InvalidArgument);
}

TEST(AngleTable, ImIsPeriodicAndMirrorSymmetricOnTheRealPupil) {
  const TableSystem& t = table_system();
  const double theta = 13.7;
  const TableEntry a = t.entry(theta);
  // 6-fold: the sampled pupils agree to round-off, so do the IMs.
  const TableEntry p = t.entry(theta + 60.0);
  EXPECT_LT((p.v2s - a.v2s).norm() / a.v2s.norm(), 1e-7);  // entries are float32; the 1e-10 check is below
  EXPECT_LT((p.noise_variance - a.noise_variance).norm() / a.noise_variance.norm(), 1e-10);
  // Mirror: G(-theta) = M[G(theta)] to the float precision of the optical model.
  const MirrorMap map = make_mirror_map(t.valid, wfs::SignalType::kSlopes, t.grid_indices(), t.vdm->n_side());
  const TableEntry m = t.entry(-theta);
  const TableEntry ma = mirrored(a, map);
  const double rel = (m.v2s - ma.v2s).norm() / a.v2s.norm();
  EXPECT_LT(rel, 1e-5);
  std::printf("[ measured ] IM symmetry on the 16x16 ELT at %.1f deg: periodic %.2e, mirror %.2e\n", theta,
              (p.v2s - a.v2s).norm() / a.v2s.norm(), rel);
  EXPECT_LT((m.noise_variance - ma.noise_variance).norm() / a.noise_variance.norm(), 1e-5);
  EXPECT_LT((m.reference - ma.reference).norm() / std::max(1e-30, a.reference.norm()), 1e-4);
  // And a wrong sign convention would be caught: Sy without the sign flip differs at O(1).
  TableEntry wrong = ma;
  const Eigen::Index nv = t.valid.count();
  wrong.v2s.bottomRows(nv) *= -1.0f;
  EXPECT_GT((m.v2s - wrong.v2s).norm() / a.v2s.norm(), 0.1);
  // The library's own check agrees.
  const SymmetryCheck c = check_im_symmetry(t.sys->options.pupil, theta, t.sys->wfs, t.wfs_options, t.valid, *t.vdm,
                                            t.columns, t.symmetry, t.options, 6);
  EXPECT_EQ(c.n_columns, 6);
  EXPECT_LT(c.periodic_relative, 1e-10);
  EXPECT_LT(c.mirror_relative, 1e-5);
}

TEST(AngleTable, LinearInterpolationErrorShrinksQuadraticallyWithTheStep) {
  const TableSystem& t = table_system();
  const double mid = 17.0;
  const TableEntry exact = t.entry(mid);
  double previous = 0.0;
  for (double step : {4.0, 2.0, 1.0}) {
    const TableEntry lo = t.entry(mid - 0.5 * step), hi = t.entry(mid + 0.5 * step);
    const TableEntry in = interpolate(lo, hi, 0.5);
    EXPECT_NEAR(in.angle_deg, mid, 1e-12);
    const double err = (in.v2s - exact.v2s).norm() / exact.v2s.norm();
    std::printf("[ measured ] 16x16 ELT, step %.1f deg: ||G_interp - G||/||G|| = %.3e\n", step, err);
    if (previous > 0) {
      EXPECT_LT(err, 0.6 * previous);  // ~1/4 for a smooth G(theta); spiders make it rougher
    }
    previous = err;
  }
  EXPECT_THROW(interpolate(exact, exact, 1.5), InvalidArgument);
  TableEntry small = exact;
  small.v2s.conservativeResize(small.v2s.rows(), small.v2s.cols() - 1);
  EXPECT_THROW(interpolate(exact, small, 0.5), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::calibration
