// The IM cache of srtc/io/imat_cache.hpp: a written IM reads back bit for bit with its summary;
// it is not reused for another IM hash (another pupil, wfs, vdm or calibration section), for
// another VDM, from a folder without it, or when the file is corrupt.
#include "srtc/io/imat_cache.hpp"

#include <gtest/gtest.h>

#include <fstream>

#include "srtc/geometry/wfs_grid.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

/// A small system (8 x 8 subapertures), its PWFS, VDM and IM.
struct Tiny {
  Config config;
  geometry::WfsGrid grid;
  std::unique_ptr<wfs::PyramidWfs> wfs;
  std::unique_ptr<dm::VirtualDm> vdm;
  calibration::ImResult im;
  explicit Tiny(const Config& c) : config(c), grid(c.wfs.grid) {
    const geometry::Map pupil = calibration::calibration_pupil(config.pupil, grid, config.calibration);
    wfs = std::make_unique<wfs::PyramidWfs>(pupil, config.wfs);
    vdm = std::make_unique<dm::VirtualDm>(grid, pupil, config.vdm);
    im = calibration::compute_interaction_matrix(*wfs, *vdm, config.calibration);
  }
};

Config tiny_config() {
  Config c;
  c.wfs.grid.n_subapertures = 8;
  c.wfs.modulation_radius_lambda_over_d = 3.0;
  c.wfs.n_threads = 1;
  c.calibration.n_threads = 1;
  return c;
}

TEST(ImatCache, AWrittenImReadsBackBitForBitWithItsSummary) {
  testing::TempDir dir;
  const Tiny t(tiny_config());
  const std::string path = imat_cache_path(dir.path().string(), t.config);
  EXPECT_EQ(std::filesystem::path(path).filename().string(), "imat-" + imat_hash(t.config) + ".h5");
  write_imat(path, t.config, t.im, *t.wfs, *t.vdm, 1.5);
  const auto im = read_cached_im(dir.path().string(), t.config, *t.wfs, *t.vdm);
  ASSERT_TRUE(im.has_value());
  EXPECT_EQ(im->v2s, t.im.v2s);
  EXPECT_EQ(im->kept, t.im.kept);
  EXPECT_EQ(im->reference, t.im.reference);
  EXPECT_EQ(im->column_norms, t.im.column_norms);
  EXPECT_EQ(im->report.method, "cached (" + path + ")");
  const auto s = read_imat_summary(path, imat_hash(t.config));
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->rows, t.im.v2s.rows());
  EXPECT_EQ(s->cols, t.im.v2s.cols());
  EXPECT_EQ(s->n_signals, t.wfs->n_signals());
  EXPECT_EQ(s->n_valid_actuators, t.vdm->n_valid());
  EXPECT_EQ(s->time_s, 1.5);
  EXPECT_EQ(s->method, t.im.report.method);
}

TEST(ImatCache, NotReusedForAnotherSectionAnotherVdmOrACorruptFile) {
  testing::TempDir dir;
  const Tiny t(tiny_config());
  const std::string path = imat_cache_path(dir.path().string(), t.config);
  write_imat(path, t.config, t.im, *t.wfs, *t.vdm, 1.0);
  EXPECT_FALSE(read_cached_im("", t.config, *t.wfs, *t.vdm).has_value());
  // Another calibration section: another hash, so another file name (and the stored hash differs).
  Config other = t.config;
  other.calibration.norm_threshold *= 2;
  EXPECT_NE(imat_hash(other), imat_hash(t.config));
  EXPECT_FALSE(read_cached_im(dir.path().string(), other, *t.wfs, *t.vdm).has_value());
  EXPECT_FALSE(read_imat_summary(path, imat_hash(other)).has_value());
  // The same sections but another VDM (its valid actuators): refused.
  Config vdm_config = t.config;
  vdm_config.vdm.valid_threshold = 0.5;
  const geometry::Map pupil = calibration::calibration_pupil(vdm_config.pupil, t.grid, vdm_config.calibration);
  const dm::VirtualDm other_vdm(t.grid, pupil, vdm_config.vdm);
  ASSERT_NE(other_vdm.n_valid(), t.vdm->n_valid());
  EXPECT_FALSE(read_cached_im(dir.path().string(), t.config, *t.wfs, other_vdm).has_value());
  // A corrupt file: recomputed, not an error.
  { std::ofstream(path, std::ios::trunc) << "not hdf5"; }
  EXPECT_FALSE(read_cached_im(dir.path().string(), t.config, *t.wfs, *t.vdm).has_value());
  EXPECT_FALSE(read_imat_summary(path, imat_hash(t.config)).has_value());
}

}  // namespace
}  // namespace srtc::io
