// Tests of srtc/io/calibration_files.hpp: calibration directory and CM files round trips, the
// FITS CM read back by cfitsio itself with the documented axes and keywords, provenance refusal.
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"

#include <fitsio.h>
#include <gtest/gtest.h>
#include <hdf5.h>

#include <bit>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <string>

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
  // A consistent set: one kept index per VDM actuator (increasing), 20 valid subapertures for the
  // 40 slopes of s2v.
  extras.vdm_kept = std::vector<int>(static_cast<std::size_t>(c.n_vdm()));
  for (std::size_t i = 0; i < extras.vdm_kept->size(); ++i) (*extras.vdm_kept)[i] = static_cast<int>(2 * i + 1);
  Eigen::MatrixXd mask = Eigen::MatrixXd::Ones(5, 5);
  mask.row(0).setZero();
  extras.valid_subapertures = mask;
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash, {{"alpha", "0.1"}}), extras);
  const auto [b, back_extras, prov] = read_calibration(dir.path.string());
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

// Files written before 2026-12-21 held the calibration hash as their provenance config_hash and
// had no calibration_hash attribute: they still read with the same calibration hash.
TEST(CalibrationFiles, OldFilesWithTheSectionHashAsConfigHashStillRead) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  write_calibration(dir.path.string(), c, make_provenance("0123456789abcdef"));
  EXPECT_EQ(read_calibration(dir.path.string()).calibration.config_hash, c.config_hash);  // the attribute wins
  const std::string path = (dir.path / kCalibrationFile).string();
  {
    Hdf5Writer w((dir.path / "old.h5").string());
    w.write("x", Eigen::VectorXd(Eigen::VectorXd::Ones(2)));
    w.set_provenance(make_provenance(c.config_hash));
    w.commit();
  }
  EXPECT_EQ(stored_section_hash(Hdf5Reader((dir.path / "old.h5").string()), "calibration_hash"), c.config_hash);
  EXPECT_EQ(stored_section_hash(Hdf5Reader(path), "calibration_hash"), c.config_hash);
  EXPECT_EQ(Hdf5Reader(path).provenance().config_hash, "0123456789abcdef");
}

TEST(CalibrationFiles, MismatchedCalibrationProvenanceIsRefused) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash));
  const cm::Calibration b = read_calibration(dir.path.string(), CalibrationParts::kCalibration).calibration;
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
  // The atmosphere's random draw is not part of a calibration, its statistics are (the MMSE prior).
  Config a = base;
  a.atmosphere.seed = 99;
  EXPECT_EQ(calibration_hash(a), h);
  a.atmosphere.r0_m = 0.2;
  EXPECT_NE(calibration_hash(a), h);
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


// ---- Self-describing CM files (issue 10): every keyword and dataset read back with the raw APIs.

/// A 6 x 6 mask with 20 valid subapertures (the small CM has 40 signals = 2 x 20 slopes).
Eigen::MatrixXd mask_20() {
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(6, 6);
  int n = 0;
  for (int ix = 0; ix < 6; ++ix)
    for (int iy = 0; iy < 6; ++iy)
      if (n < 20 && (iy + ix) % 3 != 0) m(iy, ix) = 1.0, ++n;
  return m;
}

CmFileContents small_contents(const cm::CommandMatrix& m) {
  CmFileContents c;
  c.valid_subapertures = mask_20();
  c.reference = Eigen::VectorXd::Random(m.n_signals()) * 1e-3;
  (*c.reference)[0] = 1.0 / 3.0;  // not exact in float32: the reference is stored as float64
  return c;
}

constexpr const char* kFullHash = "fedcba9876543210";

std::string fits_string(fitsfile* f, const char* key, int& status) {
  char* text = nullptr;  // long strings: the CONTINUE convention
  fits_read_key_longstr(f, key, &text, nullptr, &status);
  std::string s = text ? text : "";
  if (text) fits_free_memory(text, &status);
  return s;
}

long fits_long(fitsfile* f, const char* key, int& status) {
  long v = -1;
  fits_read_key(f, TLONG, key, &v, nullptr, &status);
  return v;
}

/// FNV-1a 64 over big-endian float32 bytes, written independently of srtc's float32_data_hash.
std::string fnv_big_endian(const std::vector<float>& values) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (float v : values) {
    unsigned char b[4];
    const std::uint32_t u = std::bit_cast<std::uint32_t>(v);
    b[0] = u >> 24; b[1] = (u >> 16) & 0xff; b[2] = (u >> 8) & 0xff; b[3] = u & 0xff;
    for (unsigned char c : b) h = (h ^ c) * 0x100000001b3ULL;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

TEST(CalibrationFiles, FitsCmIsSelfDescribingForCfitsio) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  const cm::CommandMatrix m = small_cm(c);
  const CmFileContents contents = small_contents(m);
  const std::string path = (dir.path / "cm.fits").string();
  write_cm(path, m, c.m2c, make_provenance(kFullHash, {{"alpha", option_text(5e-8)}}), contents);
  fitsfile* f = nullptr;
  int status = 0;
  ASSERT_EQ(fits_open_file(&f, path.c_str(), READONLY, &status), 0);
  EXPECT_EQ(fits_string(f, "BUNIT", status), "m");
  const long nsubap = fits_long(f, "NSUBAP", status), nslopes = fits_long(f, "NSLOPES", status);
  EXPECT_EQ(nsubap, 20);
  EXPECT_EQ(nslopes, 2 * nsubap);
  EXPECT_EQ(nslopes, m.n_signals());
  EXPECT_EQ(fits_long(f, "NSUBSIDE", status), 6);
  EXPECT_EQ(fits_long(f, "NMODES", status), m.n_modes);
  EXPECT_EQ(fits_long(f, "NPETALS", status), 6);
  EXPECT_EQ(fits_string(f, "SIGTYPE", status), "slopes");
  EXPECT_NE(fits_string(f, "SIGORDER", status).find("Sx of the NSUBAP valid subapertures, then Sy"), std::string::npos);
  EXPECT_NE(fits_string(f, "SUBAPNUM", status).find("iy + NSUBSIDE * ix"), std::string::npos);
  EXPECT_NE(fits_string(f, "SUBAPNUM", status).find("np.flatnonzero(mask.T)"), std::string::npos);
  EXPECT_EQ(fits_string(f, "SXFORM", status), "Sx = (I1 - I2 + I4 - I3) / norm - REFSIG");
  EXPECT_EQ(fits_string(f, "SYFORM", status), "Sy = (I1 + I2 - I3 - I4) / norm - REFSIG");
  EXPECT_NE(fits_string(f, "DETLAYOU", status).find("I1 = f[n:, n:]"), std::string::npos);
  EXPECT_NE(fits_string(f, "NORMALIS", status).find("mean_flux"), std::string::npos);
  EXPECT_EQ(fits_string(f, "MODEORD", status), "petal pistons 0..5, tip 6, tilt 7, then KL modes by decreasing variance");
  // One hash name: CFGHASH is the full configuration hash, CALHASH the calibration's.
  EXPECT_EQ(fits_string(f, "CFGHASH", status), kFullHash);
  EXPECT_EQ(fits_string(f, "CALHASH", status), m.config_hash);
  EXPECT_EQ(fits_string(f, "M2CFILE", status), "cm_m2c.fits");
  const std::string m2c_hash = fits_string(f, "M2CHASH", status);
  // The option read back exactly (HIERARCH SRTC OPT ALPHA).
  EXPECT_EQ(fits_string(f, "SRTC OPT ALPHA", status), "5e-08");
  ASSERT_EQ(status, 0);
  // The mask extension: 1 = valid, NAXIS1 = x, count = NSUBAP.
  int hdutype = 0;
  ASSERT_EQ(fits_movnam_hdu(f, IMAGE_HDU, const_cast<char*>("VALIDSUB"), 0, &status), 0);
  int bitpix = 0, naxis = 0;
  long naxes[2] = {0, 0};
  fits_get_img_param(f, 2, &bitpix, &naxis, naxes, &status);
  ASSERT_EQ(naxis, 2);
  EXPECT_EQ(naxes[0], 6);
  EXPECT_EQ(naxes[1], 6);
  std::vector<double> mask(36);
  long first[2] = {1, 1};
  fits_read_pix(f, TDOUBLE, first, 36, nullptr, mask.data(), nullptr, &status);
  long count = 0;
  for (int iy = 0; iy < 6; ++iy)
    for (int ix = 0; ix < 6; ++ix) {
      EXPECT_EQ(mask[iy * 6 + ix], (*contents.valid_subapertures)(iy, ix));  // row = y, NAXIS1 = x
      count += mask[iy * 6 + ix] == 1.0;
    }
  EXPECT_EQ(count, nsubap);
  EXPECT_EQ(fits_string(f, "BUNIT", status), "1");
  // The reference: 1 x NSLOPES float64, exact.
  ASSERT_EQ(fits_movnam_hdu(f, IMAGE_HDU, const_cast<char*>("REFSIG"), 0, &status), 0);
  fits_get_img_param(f, 2, &bitpix, &naxis, naxes, &status);
  EXPECT_EQ(bitpix, DOUBLE_IMG);
  EXPECT_EQ(naxes[0], nslopes);
  EXPECT_EQ(naxes[1], 1);
  std::vector<double> ref(nslopes);
  fits_read_pix(f, TDOUBLE, first, nslopes, nullptr, ref.data(), nullptr, &status);
  for (long i = 0; i < nslopes; ++i) EXPECT_EQ(ref[i], (*contents.reference)[i]);
  EXPECT_EQ(status, 0);
  fits_close_file(f, &status);
  (void)hdutype;
  // The m2c file named by M2CFILE: its data hash is M2CHASH, its unit m/m.
  const std::string m2c_path = (dir.path / "cm_m2c.fits").string();
  ASSERT_EQ(fits_open_file(&f, m2c_path.c_str(), READONLY, &status), 0);
  fits_get_img_param(f, 2, &bitpix, &naxis, naxes, &status);
  std::vector<float> m2c(naxes[0] * naxes[1]);
  fits_read_pix(f, TFLOAT, first, m2c.size(), nullptr, m2c.data(), nullptr, &status);
  EXPECT_EQ(fnv_big_endian(m2c), m2c_hash);
  EXPECT_EQ(float32_data_hash(Eigen::MatrixXf(c.m2c.cast<float>())), m2c_hash);
  EXPECT_EQ(fits_string(f, "BUNIT", status), "m/m");
  EXPECT_EQ(status, 0);
  fits_close_file(f, &status);
  // srtc's reader: cm.config_hash is the calibration hash.
  EXPECT_EQ(read_cm(path).config_hash, m.config_hash);
  EXPECT_EQ(read_fits_extension(path, "REFSIG").data.cols(), nslopes);
  EXPECT_THROW(read_fits_extension(path, "NOSUCH"), IoError);
}

std::string h5_string_attribute(hid_t obj, const char* name) {
  const hid_t a = H5Aopen(obj, name, H5P_DEFAULT);
  if (a < 0) return "<missing " + std::string(name) + ">";
  const hid_t t = H5Aget_type(a);
  char* value = nullptr;
  const hid_t mem = H5Tcopy(H5T_C_S1);
  H5Tset_size(mem, H5T_VARIABLE);
  H5Tset_cset(mem, H5T_CSET_UTF8);
  std::string s = H5Aread(a, mem, &value) >= 0 && value ? value : "<unreadable>";
  H5free_memory(value);
  H5Tclose(mem);
  H5Tclose(t);
  H5Aclose(a);
  return s;
}

long long h5_int_attribute(hid_t obj, const char* name) {
  long long v = -1;
  const hid_t a = H5Aopen(obj, name, H5P_DEFAULT);
  if (a < 0) return -1;
  H5Aread(a, H5T_NATIVE_LLONG, &v);
  H5Aclose(a);
  return v;
}

TEST(CalibrationFiles, Hdf5CmIsSelfDescribingForTheHdf5Library) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  const cm::CommandMatrix m = small_cm(c);
  const CmFileContents contents = small_contents(m);
  const std::string path = (dir.path / "cm.h5").string();
  write_cm(path, m, c.m2c, make_provenance(kFullHash, {{"alpha", option_text(1.0 / 3.0)}}), contents);
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const hid_t s2m = H5Dopen2(f, "s2m", H5P_DEFAULT), m2c = H5Dopen2(f, "m2c", H5P_DEFAULT);
  ASSERT_GE(s2m, 0);
  ASSERT_GE(m2c, 0);
  EXPECT_EQ(h5_string_attribute(s2m, "units"), "m");
  EXPECT_EQ(h5_string_attribute(m2c, "units"), "m/m");
  EXPECT_NE(h5_string_attribute(s2m, "units_description").find("m rms OPD"), std::string::npos);
  H5Dclose(s2m);
  H5Dclose(m2c);
  const long long nsubap = h5_int_attribute(f, "n_subapertures"), nsig = h5_int_attribute(f, "n_signals");
  EXPECT_EQ(nsubap, 20);
  EXPECT_EQ(nsig, 2 * nsubap);
  EXPECT_EQ(h5_int_attribute(f, "n_subapertures_side"), 6);
  EXPECT_EQ(h5_int_attribute(f, "n_petals"), 6);
  EXPECT_EQ(h5_string_attribute(f, "signal"), "slopes");
  EXPECT_EQ(h5_string_attribute(f, "config_hash"), kFullHash);
  EXPECT_EQ(h5_string_attribute(f, "calibration_hash"), m.config_hash);
  EXPECT_NE(h5_string_attribute(f, "subaperture_numbering").find("np.flatnonzero(mask.T)"), std::string::npos);
  EXPECT_NE(h5_string_attribute(f, "signal_order").find("then Sy"), std::string::npos);
  EXPECT_EQ(h5_string_attribute(f, "mode_order"), "petal pistons 0..5, tip 6, tilt 7, then KL modes by decreasing variance");
  const std::string alpha = h5_string_attribute(f, "option.alpha");
  EXPECT_EQ(std::strtod(alpha.c_str(), nullptr), 1.0 / 3.0) << alpha;
  // valid_subapertures (6 x 6, count = n_subapertures) and reference_signals (n_signals, exact).
  const hid_t vs = H5Dopen2(f, "valid_subapertures", H5P_DEFAULT);
  ASSERT_GE(vs, 0);
  EXPECT_EQ(h5_string_attribute(vs, "units"), "1");
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> mask;
  ASSERT_GE(H5Dread(vs, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, mask.data()), 0);
  EXPECT_EQ(Eigen::MatrixXd(mask), *contents.valid_subapertures);  // h5py mask[iy, ix]
  EXPECT_EQ(mask.sum(), static_cast<double>(nsubap));
  H5Dclose(vs);
  const hid_t rs = H5Dopen2(f, "reference_signals", H5P_DEFAULT);
  ASSERT_GE(rs, 0);
  Eigen::VectorXd ref(nsig);
  ASSERT_GE(H5Dread(rs, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, ref.data()), 0);
  EXPECT_EQ(ref, *contents.reference);
  EXPECT_EQ(h5_string_attribute(rs, "units"), "1");
  H5Dclose(rs);
  H5Fclose(f);
  EXPECT_EQ(read_cm(path).config_hash, m.config_hash);
}

TEST(CalibrationFiles, WriteCmRefusesAMaskOrReferenceThatDoesNotFitTheCm) {
  TempDir dir;
  const cm::Calibration c = small_calibration();
  const cm::CommandMatrix m = small_cm(c);
  const std::string path = (dir.path / "cm.fits").string();
  CmFileContents bad = small_contents(m);
  (*bad.valid_subapertures)(0, 1) = 1.0 - (*bad.valid_subapertures)(0, 1);  // 19 or 21 valid
  try {
    write_cm(path, m, c.m2c, make_provenance(kFullHash), bad);
    FAIL() << "a mask of the wrong count was accepted";
  } catch (const DimensionMismatch& e) {
    EXPECT_NE(std::string(e.what()).find("valid subapertures"), std::string::npos) << e.what();
  }
  bad = small_contents(m);
  bad.reference = Eigen::VectorXd::Zero(39);
  EXPECT_THROW(write_cm(path, m, c.m2c, make_provenance(kFullHash), bad), DimensionMismatch);
  bad = small_contents(m);
  bad.signal = "intensities";
  EXPECT_THROW(write_cm(path, m, c.m2c, make_provenance(kFullHash), bad), InvalidArgument);
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(m2c_fits_path(path)));
}

}  // namespace
}  // namespace srtc::io

namespace srtc::io {
namespace {

// ---------------------------------------------------------------------------------------------
// Readers validate what they read (issue 11, failures 3 and 5): each corrupted calibration or CM
// below was accepted before and gave a CM (or a CM of NaNs) with exit 0.

/// Writes c (with extras) and expects read_calibration to refuse it with an IoError whose text
/// names `field`.
void expect_refused(const cm::Calibration& c, const CalibrationExtras& extras, const std::string& field) {
  TempDir dir;
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash), extras);
  try {
    read_calibration(dir.path.string(), CalibrationParts::kCalibration);
    // Without extras the optional datasets are not read: read them too.
    read_calibration(dir.path.string(), CalibrationParts::kAll);
    ADD_FAILURE() << "accepted a calibration with a bad " << field;
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
  }
}

TEST(CalibrationFiles, ReadRefusesANonFiniteMatrixNamingTheDatasetAndIndex) {
  cm::Calibration c = small_calibration();
  c.s2v(3, 7) = std::numeric_limits<double>::quiet_NaN();
  TempDir dir;
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash));
  try {
    read_calibration(dir.path.string());
    ADD_FAILURE() << "a NaN in s2v was accepted";
  } catch (const IoError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("s2v"), std::string::npos) << m;
    EXPECT_NE(m.find("(3, 7)"), std::string::npos) << m;
  }
  cm::Calibration q = small_calibration();
  q.fitting.q(1, 2) = std::numeric_limits<float>::infinity();
  expect_refused(q, {}, "dataset q");
  cm::Calibration v = small_calibration();
  v.v2p.makeCompressed();
  v.v2p.valuePtr()[v.v2p.nonZeros() / 2] = std::numeric_limits<double>::quiet_NaN();
  expect_refused(v, {}, "v2p/data");
}

TEST(CalibrationFiles, ReadRefusesAttributesOutsideTheirRange) {
  cm::Calibration c = small_calibration();
  c.pupil_grid.pixel_m = -c.pupil_grid.pixel_m;  // silently changed the CM before
  expect_refused(c, {}, "pupil_grid_pixel_m");
  c = small_calibration();
  c.alpha = -0.1;
  expect_refused(c, {}, "alpha");
  c = small_calibration();
  c.fitting.scale_s = 0.0;
  expect_refused(c, {}, "scale_s");
}

/// Replaces the string attribute name of the root of the HDF5 file path by value (raw HDF5 API).
void set_root_string_attribute(const std::string& path, const char* name, const std::string& value) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  if (H5Aexists(f, name) > 0) H5Adelete(f, name);
  const hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, H5T_VARIABLE);
  H5Tset_cset(t, H5T_CSET_UTF8);
  const hid_t space = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(f, name, t, space, H5P_DEFAULT, H5P_DEFAULT);
  const char* text = value.c_str();
  EXPECT_GE(H5Awrite(a, t, &text), 0);
  H5Aclose(a);
  H5Sclose(space);
  H5Tclose(t);
  H5Fclose(f);
}

TEST(CalibrationFiles, ReadRefusesAnUnknownCalibrationPupilOrFittingMode) {
  // In memory both are enumerations; the text exists only in the file, and an unknown text there
  // is refused naming the attribute.
  TempDir dir;
  const cm::Calibration c = small_calibration();
  write_calibration(dir.path.string(), c, make_provenance(c.config_hash));
  const std::string cal = (dir.path / kCalibrationFile).string();
  set_root_string_attribute(cal, "calibration_pupil", "sideways");
  for (const auto& read : {std::function<void()>([&] { (void)read_calibration(dir.path.string()); }),
                           std::function<void()>([&] { (void)calibration_pupil_of(dir.path.string()); })}) {
    try {
      read();
      ADD_FAILURE() << "accepted calibration_pupil 'sideways'";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("calibration_pupil"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("sideways"), std::string::npos) << e.what();
    }
  }
  const std::string cm_path = (dir.path / "cm.h5").string();
  write_cm(cm_path, small_cm(c), c.m2c, make_provenance(kFullHash));
  EXPECT_EQ(read_cm(cm_path).fitting_mode, fitting::FittingMode::kFast);
  set_root_string_attribute(cm_path, "fitting_mode", "approximate");
  try {
    (void)read_cm(cm_path);
    ADD_FAILURE() << "accepted fitting_mode 'approximate'";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("fitting_mode"), std::string::npos) << e.what();
  }
}

TEST(CalibrationFiles, ReadRefusesDatasetsOfInconsistentSizes) {
  // A penalty vector of the wrong length.
  cm::Calibration c = small_calibration();
  c.fitting.penalty.conservativeResize(c.n_modes() - 1);
  expect_refused(c, {}, "penalty");
  // s2v one signal short of the calibration's mask and reference (gave a 120 x 335 CM for a
  // 336-signal sensor): 20 valid subapertures make 40 slopes, s2v has 39 columns.
  c = small_calibration();
  Eigen::MatrixXd mask = Eigen::MatrixXd::Ones(5, 5);
  mask.row(0).setZero();
  CalibrationExtras extras;
  extras.valid_subapertures = mask;
  extras.reference = Eigen::VectorXd::Zero(40);
  c.s2v.conservativeResize(Eigen::NoChange, 39);
  expect_refused(c, extras, "valid_subapertures");
  // A mask of values other than 0 and 1.
  c = small_calibration();
  extras = {};
  mask(2, 2) = 0.5;
  extras.valid_subapertures = mask;
  expect_refused(c, extras, "valid_subapertures");
  // Kept VDM indices that are not increasing.
  c = small_calibration();
  extras = {};
  extras.vdm_kept = std::vector<int>(static_cast<std::size_t>(c.n_vdm()), 3);
  expect_refused(c, extras, "vdm_kept");
}

TEST(CalibrationFiles, ReadCmRefusesNonFiniteOrOutOfRangeFields) {
  const cm::Calibration c = small_calibration();
  TempDir dir;
  const std::string path = (dir.path / "cm.h5").string();
  cm::CommandMatrix m = small_cm(c);
  m.misregistration.shift_x_m = std::numeric_limits<double>::quiet_NaN();  // `--shift-x-m nan` was written
  write_cm(path, m, c.m2c, make_provenance(c.config_hash));
  try {
    read_cm(path);
    ADD_FAILURE() << "a NaN shift was accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("shift_x_m"), std::string::npos) << e.what();
  }
  m = small_cm(c);
  m.misregistration.magnification_y = 0.0;
  write_cm(path, m, c.m2c, make_provenance(c.config_hash));
  EXPECT_THROW(read_cm(path), IoError);
  // A modal CM whose rows are not its modes.
  m = small_cm(c);
  m.n_modes += 1;
  write_cm((dir.path / "cm.fits").string(), m, Eigen::MatrixXd::Zero(c.n_act(), m.n_modes), make_provenance(c.config_hash));
  EXPECT_THROW(read_cm((dir.path / "cm.fits").string()), IoError);
}

// A CM of NaNs used to be validated (petal piston "0 nm"): one NaN written into a good file's s2m
// (with the raw HDF5 API, which also updates the Fletcher-32 checksum) makes the file refused.
TEST(CalibrationFiles, ReadCmRefusesACmWithANaN) {
  const cm::Calibration c = small_calibration();
  TempDir dir;
  const std::string path = (dir.path / "cm.h5").string();
  write_cm(path, small_cm(c), c.m2c, make_provenance(c.config_hash));
  ASSERT_NO_THROW(read_cm(path));
  {
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    const hid_t ds = H5Dopen2(f, "s2m", H5P_DEFAULT);
    const hid_t space = H5Dget_space(ds);
    const hsize_t start[2] = {2, 5}, count[2] = {1, 1};
    H5Sselect_hyperslab(space, H5S_SELECT_SET, start, nullptr, count, nullptr);
    const hid_t mem = H5Screate_simple(2, count, nullptr);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    ASSERT_GE(H5Dwrite(ds, H5T_NATIVE_FLOAT, mem, space, H5P_DEFAULT, &nan), 0);
    H5Sclose(mem);
    H5Sclose(space);
    H5Dclose(ds);
    H5Fclose(f);
  }
  try {
    read_cm(path);
    ADD_FAILURE() << "a CM with a NaN was read";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("(2, 5)"), std::string::npos) << e.what();
  }
  // And srtc never writes one.
  cm::CommandMatrix bad = small_cm(c);
  bad.data(0, 0) = std::numeric_limits<float>::infinity();
  EXPECT_THROW(write_cm((dir.path / "bad.fits").string(), bad, c.m2c, make_provenance(c.config_hash)), NumericalError);
  EXPECT_FALSE(fs::exists(dir.path / "bad.fits"));
}

TEST(CalibrationFiles, ReadCmContentsGivesTheFilesOwnMaskAndReference) {
  const cm::Calibration c = small_calibration();
  TempDir dir;
  const cm::CommandMatrix m = small_cm(c);
  CmFileContents contents;
  Eigen::MatrixXd mask = Eigen::MatrixXd::Ones(5, 5);
  mask.row(0).setZero();
  contents.valid_subapertures = mask;
  contents.reference = Eigen::VectorXd::LinSpaced(40, -1.0, 1.0);
  for (const char* name : {"cm.h5", "cm.fits"}) {
    const std::string path = (dir.path / name).string();
    write_cm(path, m, c.m2c, make_provenance(c.config_hash), contents);
    const CmFileContents back = read_cm_contents(path, read_cm(path));
    ASSERT_TRUE(back.valid_subapertures) << name;
    EXPECT_EQ(*back.valid_subapertures, mask) << name;
    ASSERT_TRUE(back.reference) << name;
    EXPECT_EQ(*back.reference, *contents.reference) << name;
    if (std::string(name) == "cm.fits") {
      EXPECT_EQ(back.m2c_hash, float32_data_hash(c.m2c.cast<float>()));
      EXPECT_EQ(back.m2c_file, "cm_m2c.fits");
    }
    // The mask of another sensor (another count) does not fit this CM.
    cm::CommandMatrix other = m;
    other.data = Eigen::MatrixXf::Zero(m.data.rows(), 38);
    EXPECT_THROW(read_cm_contents(path, other), IoError) << name;
  }
}

}  // namespace
}  // namespace srtc::io
