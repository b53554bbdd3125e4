// CMs from a stored calibration (srtc/pipeline/cm_factory.hpp) on the 16 x 16 sample system: the
// CM of the written and re-read calibration is the in-memory updater's, bit for bit; the angle
// asked is the CM's (pupil.rotation_deg adds to it in the model); a calibration of another
// system (pupil grid, M4) is refused; the nearest-entry option needs an angle table.
#include "srtc/pipeline/cm_factory.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "srtc/core/error.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/pipeline/calibrate.hpp"
#include "testing/small_loop.hpp"

namespace srtc::pipeline {
namespace {

struct Stored : ::testing::Test {
  static const testing::SmallLoop& loop() {
    static const std::unique_ptr<testing::SmallLoop> s = testing::make_small_loop();
    return *s;
  }
  std::filesystem::path dir = std::filesystem::temp_directory_path() /
                              ("srtc_pipeline_cm_" + std::to_string(::getpid()) + "_" +
                               ::testing::UnitTest::GetInstance()->current_test_info()->name());
  void SetUp() override { write_calibration(dir.string(), loop().config, loop().calibration); }
  void TearDown() override { std::filesystem::remove_all(dir); }
};

TEST_F(Stored, TheCmOfTheStoredCalibrationIsTheInMemoryOne) {
  const io::Config& config = loop().config;
  CmFactory factory(config, "", read_stored_calibration(dir.string(), config.fitting), config.fitting);
  EXPECT_FALSE(factory.is_table());
  EXPECT_FALSE(factory.petal_correction());  // an actual-pupil calibration has no petal correction
  const CmFactory::Result r = factory.make(0.0, {});
  EXPECT_EQ(r.cm.data, loop().s2m);
  EXPECT_EQ(r.cm.calibration_pupil, calibration::CalibrationPupil::kActual);
  EXPECT_EQ(r.cm.config_hash, loop().calibration.calibration.config_hash);
  ASSERT_TRUE(r.reference.has_value());
  EXPECT_EQ(*r.reference, *loop().calibration.extras.reference);
  EXPECT_GT(r.timing.total_s, 0.0);
}

TEST_F(Stored, TheAngleAskedIsTheCmsAndAddsToThePupilRotation) {
  io::Config config = loop().config;
  CmFactory plain(config, "", read_stored_calibration(dir.string(), config.fitting), config.fitting);
  config.pupil.rotation_deg = 5.0;
  CmFactory rotated(config, "", read_stored_calibration(dir.string(), config.fitting), config.fitting);
  const CmFactory::Result a = rotated.make(7.0, {});
  EXPECT_EQ(a.cm.rotation_deg, 7.0);
  // Same model angle 12 deg either way.
  EXPECT_EQ(a.cm.data, plain.make(12.0, {}).cm.data);
  EXPECT_NE(a.cm.data, plain.make(7.0, {}).cm.data);
}

TEST_F(Stored, ACalibrationOfAnotherSystemIsRefused) {
  io::Config grid = loop().config;
  grid.wfs.grid.pixels_per_subaperture = 3;
  EXPECT_THROW(CmFactory(grid, "", read_stored_calibration(dir.string(), grid.fitting), grid.fitting), IoError);
  io::Config m4 = loop().config;
  m4.m4.actuators_per_petal += 1;
  EXPECT_THROW(CmFactory(m4, "", read_stored_calibration(dir.string(), m4.fitting), m4.fitting), IoError);
}

TEST_F(Stored, TheNearestEntryNeedsAnAngleTable) {
  const io::Config& config = loop().config;
  CmFactory factory(config, "", read_stored_calibration(dir.string(), config.fitting), config.fitting);
  EXPECT_THROW(factory.make(0.0, {}, cm::CmKind::kModal, true), InvalidArgument);
}

}  // namespace
}  // namespace srtc::pipeline
