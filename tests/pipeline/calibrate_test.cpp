// The calibration chain of srtc/pipeline/calibrate.hpp on the 16 x 16 sample system: the modal
// variance floor (a zero-variance mode gets the smallest positive variance), the 6-fold symmetry
// of the fitting (found on the symmetric ELT pupil, refused with a missing segment, with a
// measured M4 layout or with another petal count), the kept columns of v2p, the "not run" default
// of the reports, and calibrate() itself: every stage reported, its calibration consistent with its
// own pieces and with the CM it gives.
#include "srtc/pipeline/calibrate.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <set>

#include "srtc/core/error.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "testing/sample_systems.hpp"
#include "testing/small_loop.hpp"

namespace srtc::pipeline {
namespace {

TEST(FloorModalVariance, AZeroVarianceModeGetsTheSmallestPositiveVariance) {
  Eigen::VectorXd v(5);
  v << 4e-14, 0.0, 1e-15, 3e-15, 0.0;
  const Eigen::VectorXd f = floor_modal_variance(v);
  ASSERT_EQ(f.size(), v.size());
  EXPECT_EQ(f(1), 1e-15);
  EXPECT_EQ(f(4), 1e-15);
  // Positive variances are untouched, and nothing is below the floor.
  for (const int i : {0, 2, 3}) EXPECT_EQ(f(i), v(i));
  EXPECT_EQ(f.minCoeff(), 1e-15);
}

TEST(FloorModalVariance, ANegativeVarianceIsFlooredAndNoPositiveOneGivesOne) {
  Eigen::VectorXd v(3);
  v << 2.0, -1.0, 5.0;
  EXPECT_EQ(floor_modal_variance(v)(1), 2.0);
  EXPECT_TRUE((floor_modal_variance(Eigen::VectorXd::Zero(4)).array() == 1.0).all());
  // A floored prior is invertible: Lambda^-1 is finite everywhere.
  EXPECT_TRUE(floor_modal_variance(v).cwiseInverse().allFinite());
}

struct Symmetry : ::testing::Test {
  testing::SampleOptions o = testing::sample_options(16);
  geometry::SquareGrid grid = geometry::WfsGrid(o.wfs).pupil_grid();
};

TEST_F(Symmetry, FoundOnTheSymmetricPupilAsSixRotationPermutations) {
  const geometry::ElPupil pupil(o.pupil);
  const dm::M4 m4(o.m4);
  const auto perms = fitting_symmetry(pupil, grid, m4, false);
  ASSERT_EQ(perms.size(), 6u);
  for (std::size_t k = 0; k < perms.size(); ++k) {
    ASSERT_EQ(static_cast<int>(perms[k].size()), m4.n_actuators());
    // Each is a permutation of the actuators, the first the identity.
    std::set<int> seen(perms[k].begin(), perms[k].end());
    EXPECT_EQ(static_cast<int>(seen.size()), m4.n_actuators());
    EXPECT_EQ(perms[k], m4.rotation_permutation(static_cast<int>(k)));
  }
  std::vector<int> identity(perms[0].size());
  std::iota(identity.begin(), identity.end(), 0);
  EXPECT_EQ(perms[0], identity);
}

TEST_F(Symmetry, RefusedWithAMissingSegment) {
  o.pupil.missing_segments = {17};
  const geometry::ElPupil pupil(o.pupil);
  EXPECT_TRUE(fitting_symmetry(pupil, grid, dm::M4(o.m4), false).empty());
}

TEST_F(Symmetry, RefusedWithAMeasuredLayoutOrAnotherPetalCount) {
  const geometry::ElPupil pupil(o.pupil);
  EXPECT_TRUE(fitting_symmetry(pupil, grid, dm::M4(o.m4), true).empty());
  dm::M4Options four = o.m4;
  four.n_petals = 4;
  EXPECT_TRUE(fitting_symmetry(pupil, grid, dm::M4(four), false).empty());
}

TEST(KeptColumns, PicksTheColumnsInTheGivenOrder) {
  Eigen::MatrixXd d(3, 4);
  d << 1, 0, 2, 0,  //
      0, 3, 0, 4,   //
      5, 0, 0, 6;
  const Eigen::SparseMatrix<double> v2p = d.sparseView();
  const Eigen::MatrixXd k = Eigen::MatrixXd(kept_columns(v2p, {3, 0}));
  ASSERT_EQ(k.rows(), 3);
  ASSERT_EQ(k.cols(), 2);
  EXPECT_EQ(k.col(0), d.col(3));
  EXPECT_EQ(k.col(1), d.col(0));
  EXPECT_THROW(kept_columns(v2p, {4}), DimensionMismatch);
}

TEST(BuildReport, ADefaultReportSaysNotRun) {
  const StageReport s;
  EXPECT_FALSE(s.ran());
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.status, Status::kNotRun);
  EXPECT_EQ(s.message, "not run");
  BuildReport r;
  EXPECT_FALSE(r.ok());
  EXPECT_FALSE(r.stage("im").ran());
  EXPECT_EQ(r.stage("im").name, "im");
  // A build holding a stage that never ran is not ok, even beside one that succeeded.
  StageReport done;
  done.name = "basis";
  done.status = Status::kSuccess;
  r.stages = {done, s};
  EXPECT_FALSE(r.ok());
}

TEST(BuildReport, OneFailedStageFailsTheBuild) {
  BuildReport r;
  StageReport a;
  a.name = "im";
  a.status = Status::kSuccess;
  r.stages.push_back(a);
  EXPECT_TRUE(r.ok());
  StageReport b = a;
  b.name = "fitting";
  b.status = Status::kNumericalIssue;
  r.stages.push_back(b);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.stage("fitting").status, Status::kNumericalIssue);
}

const CalibrationResult& small_calibration() {
  static const CalibrationResult r = calibrate(testing::small_loop_config());
  return r;
}

TEST(Calibrate, ReportsEveryStageInOrder) {
  const CalibrationResult& r = small_calibration();
  ASSERT_EQ(r.report.stages.size(), 4u);
  const char* names[] = {"im", "reconstructor", "basis", "fitting"};
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(r.report.stages[i].name, names[i]);
    EXPECT_TRUE(r.report.stages[i].ok()) << names[i] << ": " << r.report.stages[i].message;
    EXPECT_GE(r.report.stages[i].time_s, 0.0);
  }
  EXPECT_TRUE(r.report.ok());
  // Conditioning: the reconstructor's and G's reciprocal condition numbers are in (0, 1].
  for (const char* s : {"reconstructor", "fitting"}) {
    EXPECT_GT(r.report.stage(s).rcond, 0.0) << s;
    EXPECT_LE(r.report.stage(s).rcond, 1.0) << s;
  }
  EXPECT_FALSE(r.im_from_cache);
}

TEST(Calibrate, TheCalibrationIsMadeOfItsOwnPieces) {
  const CalibrationResult& r = small_calibration();
  const cm::Calibration& c = r.calibration;
  EXPECT_NO_THROW(c.check());
  // The prior of the fitting is the floored variance of the basis it returns.
  EXPECT_EQ(c.lambda, floor_modal_variance(r.basis.variance_m2));
  EXPECT_GT(c.lambda.minCoeff(), 0.0);
  EXPECT_EQ(c.m2c, r.basis.m2c);
  // One v2p column per kept VDM actuator, one IM column each, one reconstructor row each.
  ASSERT_TRUE(r.extras.v2s && r.extras.vdm_kept && r.extras.valid_subapertures && r.extras.reference);
  EXPECT_EQ(c.v2p.cols(), static_cast<Eigen::Index>(r.extras.vdm_kept->size()));
  EXPECT_EQ(r.extras.v2s->cols(), c.n_vdm());
  EXPECT_EQ(r.extras.v2s->rows(), c.n_signals());
  EXPECT_EQ(c.calibration_pupil, calibration::CalibrationPupil::kActual);
  EXPECT_EQ(c.config_hash, io::calibration_hash(testing::small_loop_config()));
  // The ELT pupil of the sample system is 6-fold symmetric: G was averaged.
  EXPECT_TRUE(r.fitting_symmetrised);
  // The MMSE resolution s2v v2s = (v2s^T C_n^-1 v2s + alpha C_v^-1)^-1 v2s^T C_n^-1 v2s has its
  // eigenvalues in [0, 1): its trace lies in (0, n_vdm).
  const Eigen::MatrixXd r2 = c.s2v * *r.extras.v2s;
  EXPECT_GT(r2.trace(), 0.0);
  EXPECT_LT(r2.trace(), static_cast<double>(c.n_vdm()));
}

TEST(Calibrate, AMissingSegmentTurnsTheSymmetrisationOff) {
  io::Config config = testing::small_loop_config();
  config.pupil.missing_segments = {17};
  const CalibrationResult r = calibrate(config);
  EXPECT_FALSE(r.fitting_symmetrised);
  EXPECT_TRUE(r.report.ok());
}

TEST(Calibrate, AnAngleTableIsRefusedWithTheCallToUse) {
  io::Config config = testing::small_loop_config();
  config.calibration.pupil = calibration::CalibrationPupil::kTable;
  try {
    (void)calibrate(config);
    FAIL() << "expected InvalidArgument";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("calibrate_angle_table"), std::string::npos);
  }
}

TEST(Calibrate, TheLineOfSightR0FollowsTheZenithAngle) {
  atmos::AtmosphereOptions a;
  a.r0_m = 0.8;
  a.zenith_deg = 0.0;
  EXPECT_DOUBLE_EQ(r0_line_of_sight_m(a), 0.8);
  a.zenith_deg = 60.0;  // cos 60 = 1/2: r0 (1/2)^(3/5)
  EXPECT_NEAR(r0_line_of_sight_m(a), 0.8 * std::pow(0.5, 0.6), 1e-12);
}

}  // namespace
}  // namespace srtc::pipeline
