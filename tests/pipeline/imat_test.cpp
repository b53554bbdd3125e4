// The IM of srtc/pipeline/imat.hpp on the small loop's configuration: build_im is stage 1 of
// calibrate() (the same v2s and kept columns), write_imat_cache writes the file once and then
// reuses it (rewrites it with force), and build_im reads that cache back as the same IM, with a
// filled report (calibrate() reusing it passes).
#include "srtc/pipeline/imat.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "srtc/pipeline/calibrate.hpp"
#include "testing/small_loop.hpp"

namespace srtc::pipeline {
namespace {

TEST(BuildIm, IsTheImOfCalibrate) {
  const io::Config config = testing::small_loop_config();
  const ImBuild b = build_im(config);
  EXPECT_FALSE(b.from_cache);
  EXPECT_GT(b.time_s, 0.0);
  ASSERT_EQ(b.im.v2s.rows(), b.wfs.n_signals());
  ASSERT_EQ(b.im.v2s.cols(), static_cast<Eigen::Index>(b.im.kept.size()));
  EXPECT_GT(b.im.v2s.cols(), 0);
  EXPECT_LE(b.im.v2s.cols(), b.vdm.n_valid());
  const CalibrationResult r = calibrate(config);
  ASSERT_TRUE(r.extras.v2s && r.extras.vdm_kept);
  EXPECT_EQ(*r.extras.vdm_kept, b.im.kept);
  EXPECT_EQ((*r.extras.v2s - b.im.v2s).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_FALSE(r.im_from_cache);
}

TEST(WriteImatCache, WritesOnceThenReusesAndBuildImReadsIt) {
  const io::Config config = testing::small_loop_config();
  const auto dir = std::filesystem::temp_directory_path() / ("srtc_pipeline_imat_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const ImatFile first = write_imat_cache(config, (dir / "sub").string());
  EXPECT_FALSE(first.reused);
  EXPECT_EQ(first.path, io::imat_cache_path((dir / "sub").string(), config));
  ASSERT_TRUE(std::filesystem::exists(first.path));
  const ImBuild direct = build_im(config);
  EXPECT_EQ(first.summary.rows, direct.im.v2s.rows());
  EXPECT_EQ(first.summary.cols, direct.im.v2s.cols());
  EXPECT_EQ(first.summary.n_signals, direct.wfs.n_signals());
  EXPECT_EQ(first.summary.n_valid_actuators, direct.vdm.n_valid());
  // The second call finds the file (same hash) and leaves it as it is.
  const auto written = std::filesystem::last_write_time(first.path);
  const ImatFile second = write_imat_cache(config, (dir / "sub").string());
  EXPECT_TRUE(second.reused);
  EXPECT_EQ(second.summary.cols, first.summary.cols);
  EXPECT_EQ(std::filesystem::last_write_time(first.path), written);
  EXPECT_FALSE(write_imat_cache(config, (dir / "sub").string(), true).reused);
  // build_im with the folder reads the cached IM: the same matrix.
  const ImBuild cached = build_im(config, (dir / "sub").string());
  EXPECT_TRUE(cached.from_cache);
  EXPECT_EQ(cached.im.kept, direct.im.kept);
  EXPECT_EQ((cached.im.v2s - direct.im.v2s).cwiseAbs().maxCoeff(), 0.0);
  // A cached IM is a filled report (not "not run"), so calibrate() reusing it passes its im stage.
  EXPECT_TRUE(cached.im.report.ok()) << to_string(cached.im.report.status);
  EXPECT_EQ(cached.im.report.n_kept, static_cast<int>(cached.im.kept.size()));
  CalibrateOptions co;
  co.imat_cache_dir = (dir / "sub").string();
  const CalibrationResult r = calibrate(config, co);
  EXPECT_TRUE(r.im_from_cache);
  EXPECT_TRUE(r.report.stage("im").ok()) << r.report.stage("im").message;
  EXPECT_TRUE(r.report.ok());
  // Another configuration (another IM hash) does not match the file.
  io::Config other = config;
  other.vdm.valid_threshold *= 0.5;
  EXPECT_FALSE(build_im(other, (dir / "sub").string()).from_cache);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace srtc::pipeline
