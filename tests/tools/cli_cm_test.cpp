// `srtc calibrate` + `srtc cm` end to end on a tiny system (16 x 16 subapertures, 6 x 28 M4
// actuators): files, batch form, provenance refusal, and the CM recovering M4 modes seen through
// the PWFS.
#include <fitsio.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "testing/cli_runner.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
namespace fs = std::filesystem;

// The sample system of tests/testing/sample_systems: M4 pitch = 1.125 subapertures (2.8125 m for
// 16 across 40 m), actuators per petal round(892 (0.5 / 2.8125)^2) = 28.
std::string tiny_yaml(double alpha) {
  std::ostringstream y;
  y << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
    << "reconstruction:\n  alpha: " << alpha << "\n";
  return y.str();
}

struct Tiny {
  fs::path dir;
  fs::path cfg;
  fs::path cal;
  int calibrate_rc = -1;
  Tiny() {
    dir = fs::temp_directory_path() / ("srtc_cli_cm_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    cfg = dir / "tiny.yaml";
    std::ofstream(cfg) << tiny_yaml(0.1);
    cal = dir / "calibration";
    calibrate_rc = run("calibrate " + cfg.string() + " --out " + cal.string());
  }
  ~Tiny() { fs::remove_all(dir); }
  int run(const std::string& args) const { return srtc::testing::run_cli(SRTC_CLI, args, dir / "out.txt"); }
  std::string output() const { return srtc::testing::read_text(dir / "out.txt"); }
};
const Tiny& tiny() {
  static Tiny t;
  return t;
}

TEST(CliCm, CalibrateWritesTheAngleFreeCalibration) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.output();
  const auto [cal, extras, provenance] = srtc::io::read_calibration(t.cal.string());
  const srtc::io::Config config = srtc::io::load_config(t.cfg.string());
  EXPECT_EQ(cal.config_hash, srtc::io::calibration_hash(config));
  // One hash name: the file's provenance config_hash is the full configuration hash (the one of
  // `srtc config` and of the output folder), the calibration hash is under its own name.
  const srtc::io::Hdf5Reader r((t.cal / srtc::io::kCalibrationFile).string());
  EXPECT_EQ(r.provenance().config_hash, srtc::io::config_hash(config));
  EXPECT_EQ(r.string_attribute("/", "calibration_hash"), srtc::io::calibration_hash(config));
  EXPECT_NE(srtc::io::config_hash(config), srtc::io::calibration_hash(config));
  EXPECT_EQ(cal.calibration_pupil, srtc::calibration::CalibrationPupil::kEnvelope);
  EXPECT_TRUE(extras.v2s);
  EXPECT_EQ(extras.v2s->cols(), cal.n_vdm());
  EXPECT_EQ(cal.n_act(), 6 * 28);
}

TEST(CliCm, SingleAngleFitsAndBatchH5) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path out = t.dir / "cm.fits";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() +
                  " --rotation-deg 12.5 --shift-x-m 0.02 --magnification 1.001 --out " + out.string()),
            0)
      << t.output();
  const srtc::cm::CommandMatrix cm = srtc::io::read_cm(out.string());
  const srtc::cm::Calibration cal = srtc::io::read_calibration(t.cal.string(), srtc::io::CalibrationParts::kCalibration).calibration;
  EXPECT_EQ(cm.rotation_deg, 12.5);
  EXPECT_EQ(cm.misregistration.shift_x_m, 0.02);
  EXPECT_EQ(cm.misregistration.magnification_y, 1.001);
  EXPECT_EQ(cm.data.rows(), cal.n_modes());
  EXPECT_EQ(cm.data.cols(), cal.n_signals());
  EXPECT_TRUE(fs::exists(srtc::io::m2c_fits_path(out.string())));

  const fs::path batch = t.dir / "b.h5";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 0:1:0.5 --out " +
                  batch.string()),
            0)
      << t.output();
  for (const char* name : {"b_rot0.00.h5", "b_rot0.50.h5", "b_rot1.00.h5"}) {
    ASSERT_TRUE(fs::exists(t.dir / name)) << name;
    EXPECT_TRUE(srtc::io::Hdf5Reader((t.dir / name).string()).has("m2c"));
  }
  EXPECT_EQ(srtc::io::read_cm((t.dir / "b_rot0.50.h5").string()).rotation_deg, 0.5);
}

TEST(CliCm, RefusesAMismatchedCalibrationAndReportsMissingFiles) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path other = t.dir / "other.yaml";
  std::ofstream(other) << tiny_yaml(0.2);  // another reconstructor alpha: another calibration
  EXPECT_EQ(t.run("cm " + other.string() + " --calibration " + t.cal.string() + " --rotation-deg 0 --out " +
                  (t.dir / "x.fits").string()),
            3);
  EXPECT_NE(t.output().find("configuration hash"), std::string::npos) << t.output();
  EXPECT_FALSE(fs::exists(t.dir / "x.fits"));
  // --force-foreign: written, and the CM's provenance says which calibration it was made from;
  // srtc validate then refuses that CM for either configuration unless forced too.
  const fs::path forced = t.dir / "forced.h5";
  ASSERT_EQ(t.run("cm " + other.string() + " --calibration " + t.cal.string() + " --rotation-deg 0 --force-foreign --out " +
                  forced.string()),
            0)
      << t.output();
  EXPECT_NE(t.output().find("warning: --force-foreign"), std::string::npos) << t.output();
  EXPECT_TRUE(srtc::io::Hdf5Reader(forced.string()).has_attribute("/", "option.foreign_calibration"));
  EXPECT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + (t.dir / "nowhere").string() +
                  " --rotation-deg 0 --out " + (t.dir / "y.fits").string()),
            5);
}


/// The reader recipe of libsrtc/doc/file_formats.md ("From a detector frame to commands") on a
/// FITS CM read with cfitsio alone: mask (VALIDSUB), order (column-major iy + n ix, Sx then Sy),
/// quadrant layout (DETLAYOU), mean-flux normaliser, reference (REFSIG), s2m (primary).
Eigen::VectorXd command_from_fits_alone(const std::string& path, const Eigen::ArrayXXd& frame, long* nsubap_out) {
  fitsfile* f = nullptr;
  int status = 0, bitpix = 0, naxis = 0;
  long naxes[2] = {0, 0}, first[2] = {1, 1}, n = 0, nsubap = 0, nslopes = 0;
  fits_open_file(&f, path.c_str(), READONLY, &status);
  fits_read_key(f, TLONG, "NSUBSIDE", &n, nullptr, &status);
  fits_read_key(f, TLONG, "NSUBAP", &nsubap, nullptr, &status);
  fits_read_key(f, TLONG, "NSLOPES", &nslopes, nullptr, &status);
  fits_get_img_param(f, 2, &bitpix, &naxis, naxes, &status);
  std::vector<float> s2m(naxes[0] * naxes[1]);
  fits_read_pix(f, TFLOAT, first, s2m.size(), nullptr, s2m.data(), nullptr, &status);
  const long n_modes = naxes[1];
  std::vector<double> mask(n * n), ref(nslopes);
  fits_movnam_hdu(f, IMAGE_HDU, const_cast<char*>("VALIDSUB"), 0, &status);
  fits_read_pix(f, TDOUBLE, first, mask.size(), nullptr, mask.data(), nullptr, &status);
  fits_movnam_hdu(f, IMAGE_HDU, const_cast<char*>("REFSIG"), 0, &status);
  fits_read_pix(f, TDOUBLE, first, ref.size(), nullptr, ref.data(), nullptr, &status);
  fits_close_file(f, &status);
  EXPECT_EQ(status, 0);
  *nsubap_out = nsubap;
  // mask[iy * n + ix] (FITS row = y); valid subapertures by increasing iy + n ix.
  std::vector<std::array<long, 2>> valid;  // (iy, ix)
  for (long ix = 0; ix < n; ++ix)
    for (long iy = 0; iy < n; ++iy)
      if (mask[iy * n + ix] == 1.0) valid.push_back({iy, ix});
  EXPECT_EQ(static_cast<long>(valid.size()), nsubap);
  double sum = 0;
  for (const auto& [iy, ix] : valid) sum += frame(n + iy, n + ix) + frame(n + iy, ix) + frame(iy, ix) + frame(iy, n + ix);
  const double norm = sum / nsubap;
  Eigen::VectorXd s(nslopes);
  for (std::size_t v = 0; v < valid.size(); ++v) {
    const auto [iy, ix] = valid[v];
    const double i1 = frame(n + iy, n + ix), i2 = frame(n + iy, ix), i3 = frame(iy, ix), i4 = frame(iy, n + ix);
    s[v] = (i1 - i2 + i4 - i3) / norm - ref[v];
    s[nsubap + v] = (i1 + i2 - i3 - i4) / norm - ref[nsubap + v];
  }
  Eigen::VectorXd m = Eigen::VectorXd::Zero(n_modes);
  for (long j = 0; j < n_modes; ++j)
    for (long i = 0; i < nslopes; ++i) m[j] += static_cast<double>(s2m[j * nslopes + i]) * s[i];
  return m;
}

TEST(CliCm, TheCmFileAloneGoesFromADetectorFrameToTheModalCommand) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path fits = t.dir / "self.fits", h5 = t.dir / "self.h5";
  for (const fs::path& out : {fits, h5})
    ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 12.5 --out " +
                    out.string()),
              0)
        << t.output();
  const srtc::io::Config config = srtc::io::load_config(t.cfg.string());
  const auto [cal, extras, provenance] = srtc::io::read_calibration(t.cal.string());
  ASSERT_TRUE(extras.valid_subapertures && extras.reference);
  // srtc's own path: the PWFS with the calibration's mask and reference, as in `srtc validate`.
  const srtc::geometry::WfsGrid grid(config.wfs.grid);
  srtc::wfs::PyramidWfs wfs(srtc::calibration::calibration_pupil(config.pupil, grid, config.calibration), config.wfs);
  wfs.set_valid_subapertures(extras.valid_subapertures->array() > 0.5);
  wfs.set_reference_signals(*extras.reference);
  const srtc::dm::M4 m4(config.m4);
  const Eigen::SparseMatrix<double> c2p = m4.c2p(grid.pupil_grid(), 12.5, {});
  const int n = grid.pupil_grid().n;
  const Eigen::VectorXd opd = c2p * (cal.m2c.col(10) * 20e-9 + cal.m2c.col(6) * 10e-9);
  const Eigen::ArrayXXd frame = wfs.detector_image(Eigen::Map<const Eigen::ArrayXXd>(opd.data(), n, n));
  const srtc::cm::CommandMatrix cm = srtc::io::read_cm(fits.string());
  const Eigen::VectorXd m_srtc = cm.data.cast<double>() * wfs.signals(frame);
  long nsubap = 0;
  const Eigen::VectorXd m_file = command_from_fits_alone(fits.string(), frame, &nsubap);
  EXPECT_EQ(nsubap, wfs.n_valid_subapertures());
  EXPECT_EQ(2 * nsubap, cm.n_signals());
  // The same arithmetic in another order: equal to double rounding of the float32 products.
  EXPECT_LT((m_file - m_srtc).norm(), 1e-9 * m_srtc.norm()) << m_file.head(12).transpose() << "\n"
                                                             << m_srtc.head(12).transpose();
  EXPECT_GT(m_srtc.norm(), 0.0);
  // The HDF5 CM holds the same mask, reference and description; both name the full configuration hash.
  srtc::io::Hdf5Reader r(h5.string());
  EXPECT_EQ(r.read_matrix("valid_subapertures"), *extras.valid_subapertures);
  EXPECT_EQ(r.read_vector("reference_signals"), *extras.reference);
  EXPECT_EQ(r.int_attribute("/", "n_subapertures"), nsubap);
  EXPECT_EQ(r.int_attribute("/", "n_signals"), 2 * nsubap);
  EXPECT_EQ(r.string_attribute("/", "config_hash"), srtc::io::config_hash(config));
  EXPECT_EQ(r.string_attribute("/", "calibration_hash"), srtc::io::calibration_hash(config));
  EXPECT_EQ(r.string_attribute("s2m", "units"), "m");
  EXPECT_EQ(r.string_attribute("m2c", "units"), "m/m");
  const srtc::io::FitsImage primary = srtc::io::read_fits_image(fits.string());
  EXPECT_EQ(primary.header.get_string("CFGHASH"), srtc::io::config_hash(config));
  EXPECT_EQ(primary.header.get_string("CALHASH"), srtc::io::calibration_hash(config));
  EXPECT_TRUE(fs::exists(t.dir / primary.header.get_string("M2CFILE")));
  EXPECT_EQ(primary.header.get_string("M2CHASH"),
            srtc::io::float32_data_hash(srtc::io::read_fits_image((t.dir / "self_m2c.fits").string()).data.cast<float>()));
  // The stage options read back exactly.
  EXPECT_EQ(std::stod(r.provenance().options.at("alpha")), cm.alpha);
  // The hidden `srtc apply-cm` (srtc's side of tests/python/cm_reader_test.py) is this same path.
  const fs::path frame_path = t.dir / "frame.fits", command_path = t.dir / "command.fits";
  srtc::io::write_fits_image(frame_path.string(), Eigen::MatrixXd(frame.matrix()));
  ASSERT_EQ(t.run("apply-cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --cm " + fits.string() +
                  " --frame " + frame_path.string() + " --out " + command_path.string()),
            0)
      << t.output();
  const srtc::io::FitsImage command = srtc::io::read_fits_image(command_path.string());
  ASSERT_EQ(command.data.cols(), m_srtc.size());
  EXPECT_LT((command.data.row(0).transpose() - m_srtc).norm(), 1e-12 * m_srtc.norm());
  EXPECT_EQ(command.header.get_string("BUNIT"), "m");
}

TEST(CliCm, CmRecoversM4ModesSeenThroughThePwfs) {
  // Synthetic signals of known M4 modes at the CM's angle: s = PWFS(c2p(theta) m2c a e_k) on the
  // calibration pupil, s2m s ~ a e_k for the well-sensed low-order modes.
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const double theta = 12.5;
  const fs::path out = t.dir / "e2e.h5";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 12.5 --out " +
                  out.string()),
            0)
      << t.output();
  const srtc::io::Config config = srtc::io::load_config(t.cfg.string());
  const srtc::cm::CommandMatrix cm = srtc::io::read_cm(out.string());
  const srtc::cm::Calibration cal = srtc::io::read_calibration(t.cal.string(), srtc::io::CalibrationParts::kCalibration).calibration;
  const srtc::geometry::WfsGrid grid(config.wfs.grid);
  srtc::wfs::PyramidWfs wfs(srtc::calibration::calibration_pupil(config.pupil, grid, config.calibration), config.wfs);
  const srtc::dm::M4 m4(config.m4);
  const Eigen::SparseMatrix<double> c2p = m4.c2p(grid.pupil_grid(), theta, {});
  // Amplitude of 20 nm rms-per-unit-mode: well inside the PWFS linear range at 2.2 um.
  constexpr double kAmplitude = 20e-9;
  const int n = grid.pupil_grid().n;
  // The first modes of the force-aware basis are petal pistons and tip/tilt (not all well sensed
  // by a modulated PWFS on a coarse grid); test the next KL modes.
  for (int k : {8, 10, 12, 15}) {
    const Eigen::VectorXd opd = c2p * (cal.m2c.col(k) * kAmplitude);
    const srtc::geometry::Map map = Eigen::Map<const Eigen::ArrayXXd>(opd.data(), n, n);
    const Eigen::VectorXd s = wfs.signals(wfs.detector_image(map));
    const Eigen::VectorXd m = cm.data.cast<double>() * s / kAmplitude;
    Eigen::VectorXd others = m;
    others[k] = 0;
    // Stated accuracy: the regularised two-step estimate returns the mode within 25 % and
    // leaks less than 25 % (rms over all modes) into the others.
    EXPECT_NEAR(m[k], 1.0, 0.25) << "mode " << k;
    EXPECT_LT(others.norm(), 0.25) << "mode " << k;
  }
}

}  // namespace

// `srtc calibrate --imat-cache DIR` takes the IM that `srtc imat` left in DIR when its provenance
// matches, and recomputes it otherwise. To tell reuse from recomputation, the cached v2s is
// replaced by 2 v2s (same provenance): a calibration that reused it must hold exactly 2 v2s.
TEST(CliCm, CalibrateReusesTheImOfSrtcImat) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path cache = t.dir / "imat_cache";
  ASSERT_EQ(t.run("imat " + t.cfg.string() + " --out " + cache.string()), 0) << t.output();
  fs::path imat_file;
  for (const auto& e : fs::directory_iterator(cache))
    if (e.path().extension() == ".h5") imat_file = e.path();
  ASSERT_FALSE(imat_file.empty());

  Eigen::MatrixXd v2s;
  {
    const srtc::io::Hdf5Reader r(imat_file.string());
    v2s = r.read_matrix("v2s");
    srtc::io::Hdf5Writer w(imat_file.string());
    w.set_provenance(r.provenance());
    w.set_attribute("", "imat_hash", r.string_attribute("/", "imat_hash"));  // the cache key
    w.write("v2s", Eigen::MatrixXd(2.0 * v2s));
    w.write("kept", r.read_vector_int("kept"));
    w.write("column_norms", r.read_vector("column_norms"));
    w.write("reference", r.read_vector("reference"));
    w.write("vdm_valid_indices", r.read_vector_int("vdm_valid_indices"));
    w.commit();
  }
  const fs::path cal2 = t.dir / "calibration_reused";
  ASSERT_EQ(t.run("calibrate " + t.cfg.string() + " --out " + cal2.string() + " --imat-cache " + cache.string()), 0)
      << t.output();
  const srtc::io::CalibrationExtras reused = srtc::io::read_calibration(cal2.string()).extras;
  ASSERT_TRUE(reused.v2s);
  EXPECT_EQ((*reused.v2s - 2.0 * v2s).cwiseAbs().maxCoeff(), 0.0);

  // An actual-pupil calibration has other calibration sections: the envelope IM is not reused.
  const fs::path cal3 = t.dir / "calibration_actual";
  ASSERT_EQ(t.run("calibrate " + t.cfg.string() + " --pupil actual --out " + cal3.string() + " --imat-cache " +
                  cache.string()),
            0)
      << t.output();
  const srtc::io::CalibrationExtras actual = srtc::io::read_calibration(cal3.string()).extras;
  ASSERT_TRUE(actual.v2s);
  // Recomputed: another valid set (other shape), or the same shape with values far from 2 v2s.
  const bool same_shape = actual.v2s->rows() == v2s.rows() && actual.v2s->cols() == v2s.cols();
  EXPECT_TRUE(!same_shape ||
              (*actual.v2s - 2.0 * v2s).cwiseAbs().maxCoeff() > 0.1 * v2s.cwiseAbs().maxCoeff());
}
