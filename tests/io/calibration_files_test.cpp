// Tests of srtc/io/calibration_files.hpp: calibration directory and CM files round trips, the
// FITS CM read back by cfitsio itself with the documented axes and keywords, provenance refusal.
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"

#include <fitsio.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "../fitting/synthetic_system.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"

namespace srtc::io {
namespace {
namespace fs = std::filesystem;

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("srtc_calfiles_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

cm::Calibration small_calibration() {
  testing_fit::SyntheticSystem sys(0.2, 28);
  cm::Calibration c;
  sys.kl_basis(c.m2c, c.lambda);
  c.v2p = sys.v2p();
  c.pupil_grid = sys.grid;
  c.s2v = Eigen::MatrixXd::Random(sys.n_vdm(), 40);
  c.alpha = 0.1;
  c.config_hash = "00112233aabbccdd";
  c.fitting = fitting::build_fitting_cache(sys.c2p(0), sys.pupil(0), c.m2c, c.lambda, fitting::FittingOptions{});
  return c;
}

cm::CommandMatrix small_cm(const cm::Calibration& c) {
  cm::CommandMatrix m;
  m.data = Eigen::MatrixXf::Random(c.n_modes(), c.n_signals());
  m.rotation_deg = 12.5;
  m.misregistration = {0.02, -0.01, 0.25, 1.01, 0.99};
  m.alpha = 0.1;
  m.alpha_f = 0.1;
  m.n_modes = static_cast<int>(c.n_modes());
  m.config_hash = c.config_hash;
  m.srtc_version = "0.1.0";
  return m;
}

TEST(CalibrationFiles, CalibrationRoundTripIsExact) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  CalibrationExtras extras;
  extras.vdm_kept = std::vector<int>{1, 2, 5};
  extras.valid_subapertures = Eigen::MatrixXd::Ones(4, 4);
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash, {{"alpha", "0.1"}}), extras);
  CalibrationExtras back_extras;
  Provenance prov;
  const cm::Calibration b = read_calibration(dir.path.string(), &back_extras, &prov);
  EXPECT_EQ(b.s2v, c.s2v);
  EXPECT_EQ(b.m2c, c.m2c);
  EXPECT_EQ(b.lambda, c.lambda);
  EXPECT_EQ(b.fitting.q, c.fitting.q);
  EXPECT_EQ(b.fitting.penalty, c.fitting.penalty);
  EXPECT_EQ((Eigen::MatrixXd(b.v2p) - Eigen::MatrixXd(c.v2p)).norm(), 0.0);
  EXPECT_EQ(b.pupil_grid.n, c.pupil_grid.n);
  EXPECT_EQ(b.pupil_grid.pixel_m, c.pupil_grid.pixel_m);
  EXPECT_EQ(b.config_hash, c.config_hash);
  EXPECT_EQ(prov.options.at("alpha"), "0.1");
  ASSERT_TRUE(back_extras.vdm_kept);
  EXPECT_EQ(*back_extras.vdm_kept, *extras.vdm_kept);
  EXPECT_FALSE(back_extras.v2s);
  EXPECT_THROW(read_calibration((dir.path / "missing").string()), IoError);
}

TEST(CalibrationFiles, MismatchedCalibrationProvenanceIsRefused) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash));
  const cm::Calibration b = read_calibration(dir.path.string());
  EXPECT_NO_THROW(cm::check_provenance("calibration", c.config_hash, b.config_hash));
  EXPECT_THROW(cm::check_provenance("calibration", "ffffffffffffffff", b.config_hash), ConfigError);
}

// The calibration hash follows what calibration.h5 depends on: the per-CM fitting choices do not
// change it, the fitting regularisation (which is in Q) and the basis do.
TEST(CalibrationFiles, CalibrationHashIgnoresPerCmChoicesOnly) {
  const Config base;
  const std::string h = calibration_hash(base);
  Config c = base;
  c.fitting.petal_correction = fitting::PetalModes::kPiston;
  c.fitting.misregistration_mode = fitting::FittingMode::kExact;
  c.fitting.projector_drop_tolerance = 1e-3;
  c.name = "other";
  EXPECT_EQ(calibration_hash(c), h);
  c.fitting.alpha_f = 0.2;
  EXPECT_NE(calibration_hash(c), h);
  Config b = base;
  b.basis.min_actuator_overlap = 0.5;
  EXPECT_NE(calibration_hash(b), h);
}

TEST(CalibrationFiles, Hdf5CmRoundTrip) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  const cm::CommandMatrix m = small_cm(c);
  const std::string path = (dir.path / "cm.h5").string();
  write_cm(path, m, c.m2c, make_provenance(m.config_hash));
  const cm::CommandMatrix b = read_cm(path);
  EXPECT_EQ(b.data, m.data);
  EXPECT_EQ(b.kind, m.kind);
  EXPECT_EQ(b.rotation_deg, m.rotation_deg);
  EXPECT_EQ(b.misregistration.shift_y_m, m.misregistration.shift_y_m);
  EXPECT_EQ(b.misregistration.magnification_x, m.misregistration.magnification_x);
  EXPECT_EQ(b.n_modes, m.n_modes);
  EXPECT_EQ(b.config_hash, m.config_hash);
  Hdf5Reader r(path);
  EXPECT_EQ(r.read_matrix_f32("m2c"), Eigen::MatrixXf(c.m2c.cast<float>()));
  EXPECT_THROW(write_cm((dir.path / "cm.txt").string(), m, c.m2c, make_provenance(m.config_hash)), IoError);
}

TEST(CalibrationFiles, FitsCmHasTheDocumentedAxesAndKeywordsForCfitsio) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  const cm::CommandMatrix m = small_cm(c);
  const std::string path = (dir.path / "cm.fits").string();
  write_cm(path, m, c.m2c, make_provenance(m.config_hash));
  // Read with cfitsio directly, independent of srtc's reader.
  fitsfile* f = nullptr;
  int status = 0;
  ASSERT_EQ(fits_open_file(&f, path.c_str(), READONLY, &status), 0);
  int bitpix = 0, naxis = 0;
  long naxes[2] = {0, 0};
  fits_get_img_param(f, 2, &bitpix, &naxis, naxes, &status);
  EXPECT_EQ(bitpix, FLOAT_IMG);
  EXPECT_EQ(naxis, 2);
  EXPECT_EQ(naxes[0], m.data.cols());  // NAXIS1 = signals
  EXPECT_EQ(naxes[1], m.data.rows());  // NAXIS2 = modes
  std::vector<float> pix(naxes[0] * naxes[1]);
  long first[2] = {1, 1};
  fits_read_pix(f, TFLOAT, first, pix.size(), nullptr, pix.data(), nullptr, &status);
  ASSERT_EQ(status, 0);
  // FITS is row-major with NAXIS1 fastest: pixel (i = signal, j = mode) at j * NAXIS1 + i.
  for (int j : {0, 3, static_cast<int>(m.data.rows()) - 1})
    for (int i : {0, 7, static_cast<int>(m.data.cols()) - 1}) EXPECT_EQ(pix[j * naxes[0] + i], m.data(j, i));
  double v = 0;
  fits_read_key(f, TDOUBLE, "ROTATION", &v, nullptr, &status);
  EXPECT_EQ(v, 12.5);
  fits_read_key(f, TDOUBLE, "SHIFTX", &v, nullptr, &status);
  EXPECT_EQ(v, 0.02);
  fits_read_key(f, TDOUBLE, "MISROT", &v, nullptr, &status);
  EXPECT_EQ(v, 0.25);
  fits_read_key(f, TDOUBLE, "MAGY", &v, nullptr, &status);
  EXPECT_EQ(v, 0.99);
  fits_read_key(f, TDOUBLE, "ALPHAF", &v, nullptr, &status);
  EXPECT_EQ(v, 0.1);
  long n = 0;
  fits_read_key(f, TLONG, "NMODES", &n, nullptr, &status);
  EXPECT_EQ(n, m.n_modes);
  char text[FLEN_VALUE] = {0};
  fits_read_key(f, TSTRING, "CFGHASH", text, nullptr, &status);
  EXPECT_EQ(std::string(text), m.config_hash);
  fits_read_key(f, TSTRING, "CMKIND", text, nullptr, &status);
  EXPECT_EQ(std::string(text), "modal");
  EXPECT_EQ(status, 0);
  fits_close_file(f, &status);
  // m2c beside it: NAXIS1 = modes, NAXIS2 = actuators.
  const FitsImage m2c = read_fits_image(m2c_fits_path(path));
  EXPECT_EQ(m2c.data.rows(), c.n_act());
  EXPECT_EQ(m2c.data.cols(), c.n_modes());
  // And srtc's own reader returns every field.
  const cm::CommandMatrix b = read_cm(path);
  EXPECT_EQ(b.data, m.data);
  EXPECT_EQ(b.misregistration.magnification_y, 0.99);
  EXPECT_EQ(b.config_hash, m.config_hash);
}

}  // namespace
}  // namespace srtc::io
