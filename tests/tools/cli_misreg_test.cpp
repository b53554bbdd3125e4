// `srtc measure-imat` + `srtc misreg` + `srtc cm --misregistration` end to end on the tiny system
// (16 x 16 subapertures, envelope calibration): a mis-registration injected in the simulated
// measurement comes back from the identification, into a YAML section that `srtc cm` uses.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "srtc/io/calibration_files.hpp"
#include "srtc/io/fits.hpp"
#include "testing/cli_runner.hpp"
#include "testing/json_parse.hpp"

namespace {
namespace fs = std::filesystem;

struct Tiny {
  fs::path dir, cfg, cal;
  int calibrate_rc = -1;
  Tiny() {
    dir = fs::temp_directory_path() / ("srtc_cli_misreg_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    cfg = dir / "tiny.yaml";
    std::ofstream(cfg) << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
                       << "calibration:\n  pupil: actual\n";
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

TEST(CliMisreg, MeasuredMisregistrationIsIdentifiedAndMakesTheCm) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.output();
  const fs::path im = t.dir / "im.fits", yaml = t.dir / "misreg.yaml";
  // 0.2 subaperture (2.5 m subapertures) and 0.5 deg, noise-free.
  ASSERT_EQ(t.run("measure-imat " + t.cfg.string() + " --calibration " + t.cal.string() + " --modes 20 --no-noise" +
                  " --shift-x-m 0.5 --rotation-misreg-deg 0.5 --out " + im.string()),
            0)
      << t.output();
  ASSERT_EQ(t.run("--json misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " + im.string() +
                  " --out " + yaml.string()),
            0)
      << t.output();
  const auto j = srtc::testing::parse_json(t.output());
  const auto* m = j.contains("m4_misregistration") ? &j.at("m4_misregistration") : nullptr;
  ASSERT_NE(m, nullptr) << t.output();
  EXPECT_NEAR(m->at("shift_x_m").get<double>(), 0.5, 0.05 * 2.5) << t.output();
  EXPECT_NEAR(m->at("shift_y_m").get<double>(), 0.0, 0.05 * 2.5);
  EXPECT_NEAR(m->at("rotation_deg").get<double>(), 0.5, 0.1);
  EXPECT_EQ(j.at("modes").size(), 20u);
  EXPECT_TRUE(j.at("converged").get<bool>());
  EXPECT_EQ(j.at("jacobian").get<std::string>(), "broyden");  // the default
  // The exact variant (11 model evaluations per iteration) finds the same mis-registration;
  // --fixed-sensitivities alone is --jacobian fixed, and contradicts --jacobian broyden (refused).
  ASSERT_EQ(t.run("--json misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " + im.string() +
                  " --jacobian exact"),
            0)
      << t.output();
  const auto je = srtc::testing::parse_json(t.output());
  EXPECT_EQ(je.at("jacobian").get<std::string>(), "exact");
  EXPECT_TRUE(je.at("converged").get<bool>());
  EXPECT_NEAR(je.at("m4_misregistration").at("shift_x_m").get<double>(), m->at("shift_x_m").get<double>(), 0.01 * 2.5);
  EXPECT_NEAR(je.at("m4_misregistration").at("rotation_deg").get<double>(), m->at("rotation_deg").get<double>(), 0.01);
  ASSERT_EQ(t.run("--json misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " + im.string() +
                  " --fixed-sensitivities"),
            0)
      << t.output();
  EXPECT_EQ(srtc::testing::parse_json(t.output()).at("jacobian").get<std::string>(), "fixed");
  EXPECT_NE(t.run("misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " + im.string() +
                  " --jacobian broyden --fixed-sensitivities"),
            0)
      << t.output();
  // The section is what `srtc cm --misregistration` reads; the CM records it.
  const fs::path cm = t.dir / "cm.h5";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 0 --misregistration " +
                  yaml.string() + " --out " + cm.string()),
            0)
      << t.output();
  const srtc::cm::CommandMatrix c = srtc::io::read_cm(cm.string());
  // (the YAML carries 12 significant digits)
  EXPECT_NEAR(c.misregistration.shift_x_m, m->at("shift_x_m").get<double>(), 1e-10);
  EXPECT_NEAR(c.misregistration.rotation_deg, m->at("rotation_deg").get<double>(), 1e-10);
  // A measurement file that is not one: an I/O error (exit 5) naming it.
  std::ofstream(t.dir / "bad.fits") << "not a FITS file";
  EXPECT_EQ(t.run("misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " +
                  (t.dir / "bad.fits").string()),
            5)
      << t.output();
}

// `srtc misreg --sensitivity-cache DIR`: the first run builds the sensitivities and writes them,
// the second reads them and identifies the same mis-registration to the last digit; another pupil
// angle (another model IM) or another mode set is another key, and a corrupt file is rebuilt.
TEST(CliMisreg, SensitivityCacheIsReusedAndInvalidatedByAChangedInput) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.output();
  const fs::path im = t.dir / "im_cache.fits", im2 = t.dir / "im_cache2.fits", cache = t.dir / "sens-cache";
  const std::string measure = "measure-imat " + t.cfg.string() + " --calibration " + t.cal.string() +
                              " --no-noise --shift-x-m 0.5 --rotation-misreg-deg 0.5 --out ";
  ASSERT_EQ(t.run(measure + im.string() + " --modes 20"), 0) << t.output();
  ASSERT_EQ(t.run(measure + im2.string() + " --modes 21"), 0) << t.output();
  const auto misreg = [&](const fs::path& file, const std::string& extra) {
    const int rc = t.run("--json misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " +
                         file.string() + " --sensitivity-cache " + cache.string() + extra);
    // (a model at another pupil angle than the measurement's may not converge: exit 4, with the JSON)
    if (extra.find("--rotation-deg") == std::string::npos) {
      EXPECT_EQ(rc, 0) << t.output();
    }
    EXPECT_TRUE(rc == 0 || rc == 4) << rc << ": " << t.output();
    return srtc::testing::parse_json(t.output());
  };
  const auto first = misreg(im, "");
  ASSERT_TRUE(first.contains("sensitivity_cache")) << first.dump();
  EXPECT_EQ(first.at("sensitivity_cache").at("outcome").get<std::string>(), "built");
  const std::string path = first.at("sensitivity_cache").at("path").get<std::string>();
  EXPECT_TRUE(fs::exists(path)) << path;
  EXPECT_GT(first.at("time_sensitivities_s").get<double>(), 0.0);
  const auto second = misreg(im, "");
  EXPECT_EQ(second.at("sensitivity_cache").at("outcome").get<std::string>(), "read");
  EXPECT_EQ(second.at("sensitivity_cache").at("path").get<std::string>(), path);
  EXPECT_EQ(second.at("time_sensitivities_s").get<double>(), 0.0);
  for (const char* k : {"m4_misregistration", "std_dev", "gains", "iterations", "residual_rel", "rcond"})
    EXPECT_EQ(second.at(k), first.at(k)) << k;
  // The same file without the cache: the same estimate (the cache changes nothing but the time).
  ASSERT_EQ(t.run("--json misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " + im.string()), 0);
  EXPECT_EQ(srtc::testing::parse_json(t.output()).at("m4_misregistration"), first.at("m4_misregistration"));
  // A changed input: the model at another pupil angle, or another mode set.
  const auto rotated = misreg(im, " --rotation-deg 0.5");
  EXPECT_EQ(rotated.at("sensitivity_cache").at("outcome").get<std::string>(), "built");
  EXPECT_NE(rotated.at("sensitivity_cache").at("path").get<std::string>(), path);
  const auto other_modes = misreg(im2, "");
  EXPECT_EQ(other_modes.at("sensitivity_cache").at("outcome").get<std::string>(), "built");
  EXPECT_NE(other_modes.at("sensitivity_cache").at("path").get<std::string>(), path);
  // A corrupt file of the key is rebuilt, with the same result.
  std::ofstream(path, std::ios::trunc) << "not HDF5";
  const auto rebuilt = misreg(im, "");
  EXPECT_EQ(rebuilt.at("sensitivity_cache").at("outcome").get<std::string>(), "built");
  EXPECT_EQ(rebuilt.at("m4_misregistration"), first.at("m4_misregistration"));
  EXPECT_EQ(misreg(im, "").at("sensitivity_cache").at("outcome").get<std::string>(), "read");
  // No temporary files left beside the cache files.
  for (const auto& e : fs::directory_iterator(cache))
    EXPECT_EQ(e.path().extension(), ".h5") << e.path();
}

// `measure-imat --modes` takes a list of mode indices and ranges as well as a count: the file
// holds those modes in that order, and a list out of the basis, with a repeat or of bad syntax is
// refused naming the item, before anything is measured.
TEST(CliMisreg, MeasureImatTakesAListOfModes) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.output();
  const fs::path im = t.dir / "im_list.fits";
  const std::string base = "--json measure-imat " + t.cfg.string() + " --calibration " + t.cal.string() + " --no-noise --out ";
  ASSERT_EQ(t.run(base + im.string() + " --modes 9,2,4-6"), 0) << t.output();
  const auto j = srtc::testing::parse_json(t.output());
  EXPECT_EQ(j.at("modes").get<std::vector<int>>(), (std::vector<int>{9, 2, 4, 5, 6}));
  EXPECT_EQ(j.at("mode_selection").get<std::string>(), "list");
  EXPECT_EQ(j.at("n_modes").get<long long>(), 5);
  ASSERT_EQ(t.run(base + im.string() + " --modes 12"), 0) << t.output();
  const auto jc = srtc::testing::parse_json(t.output());
  EXPECT_EQ(jc.at("modes").size(), 12u);
  EXPECT_EQ(jc.at("mode_selection").get<std::string>(), "automatic");
  const fs::path bad = t.dir / "im_bad.fits";
  struct Case {
    std::string modes, says;
  };
  for (const Case& c : {Case{"3,3", "appears twice"}, Case{"1,100000", "100000"}, Case{"5-2,", "descending"},
                        Case{"a,b", "'a'"}, Case{"0", "1 .."}}) {
    EXPECT_EQ(t.run(base + bad.string() + " --modes " + c.modes), 3) << c.modes << ": " << t.output();
    EXPECT_NE(t.output().find(c.says), std::string::npos) << c.modes << ": " << t.output();
    EXPECT_NE(t.output().find("--modes"), std::string::npos) << t.output();
    EXPECT_FALSE(fs::exists(bad)) << c.modes;
  }
}

// `measure-imat` measures through the validation's whole true system, as `srtc validate`
// simulates it: a mis-modulated true PWFS (4 -> 5 lambda/D) reads every mode with less gain
// (the PWFS's slope gain falls with the modulation radius), an IF gain error of 20 % rms changes
// each mode's columns by about that much, and the header records both.
TEST(CliMisreg, MeasureImatUsesTheValidationsTrueSystemErrors) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.output();
  const std::string base_cfg = srtc::testing::read_text(t.cfg);
  const auto measure = [&](const std::string& name, const std::string& validation) {
    const fs::path cfg = t.dir / (name + ".yaml"), im = t.dir / (name + ".fits");
    std::ofstream(cfg) << base_cfg << validation;
    EXPECT_EQ(t.run("measure-imat " + cfg.string() + " --calibration " + t.cal.string() +
                    " --force-foreign --no-noise --modes 0-11 --out " + im.string()),
              0)
        << name << ": " << t.output();
    return srtc::io::read_fits_image(im.string());
  };
  const srtc::io::FitsImage nominal = measure("true_none", "");
  const srtc::io::FitsImage modulated = measure("true_mod", "validation:\n  modulation_error_lambda_over_d: 1.0\n");
  const srtc::io::FitsImage if_error = measure("true_if", "validation:\n  true_m4_gain_error_rms: 0.2\n");
  ASSERT_EQ(nominal.data.rows(), modulated.data.rows());
  ASSERT_EQ(nominal.data.cols(), modulated.data.cols());
  // Least-squares gain of the mis-modulated IM on the nominal one: below 1 by about r / (r + e)
  // (4 / 5 for a tilt well inside the linear range; the higher modes lose less).
  const double gain = (modulated.data.cwiseProduct(nominal.data)).sum() / nominal.data.squaredNorm();
  std::printf("[ measured ] mis-modulated (5 for 4 lambda/D) IM gain %.4f\n", gain);
  EXPECT_GT(gain, 0.6);
  EXPECT_LT(gain, 0.95);
  EXPECT_DOUBLE_EQ(modulated.header.get_double("TMODERR"), 1.0);
  EXPECT_DOUBLE_EQ(nominal.header.get_double("TMODERR"), 0.0);
  const double change = (if_error.data - nominal.data).norm() / nominal.data.norm();
  std::printf("[ measured ] IF gain error 0.2 rms: IM changed by %.4f (relative)\n", change);
  EXPECT_GT(change, 0.05);
  EXPECT_LT(change, 0.5);
  EXPECT_DOUBLE_EQ(if_error.header.get_double("TIFGRMS"), 0.2);
}

// `measure-imat --residuals`: the push-pulls about planes of a closed-loop residual cube of
// `srtc validate --dump-residuals`; each mode's optical gain against a flat wavefront is in the
// JSON and in the file's OPTGAIN extension; a cube of another grid or unit, or planes beyond it,
// are refused naming them.
TEST(CliMisreg, MeasureImatAboutAClosedLoopResidual) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.output();
  const fs::path cm = t.dir / "cm_res.h5", res = t.dir / "res.fits", val = t.dir / "val_res";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 0 --out " + cm.string()), 0)
      << t.output();
  const int vrc = t.run("validate " + t.cfg.string() + " --cm " + cm.string() + " --calibration " + t.cal.string() +
                        " --frames 40 --dump-residuals " + res.string() + " --out " + val.string());
  ASSERT_TRUE(vrc == 0 || vrc == 6) << t.output();  // the gate does not matter here, the cube does
  const fs::path im = t.dir / "im_res.fits";
  const std::string base = "--json measure-imat " + t.cfg.string() + " --calibration " + t.cal.string() +
                           " --no-noise --modes 0-3 --residuals " + res.string();
  ASSERT_EQ(t.run(base + " --residual-first 5 --residual-count 4 --out " + im.string()), 0) << t.output();
  const auto j = srtc::testing::parse_json(t.output());
  EXPECT_EQ(j.at("modes").get<std::vector<int>>(), (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(j.at("residual_planes").get<long long>(), 4);
  // The tiny loop (2.5 m subapertures at METIS's r0) leaves ~1 um rms: far outside the PWFS's
  // linear range, where it keeps a fraction of its small-signal gain (K band: 2.9 rad rms).
  ASSERT_GT(j.at("residual_rms_nm").get<double>(), 300.0) << t.output();
  const auto gains = j.at("optical_gains").get<std::vector<double>>();
  ASSERT_EQ(gains.size(), 4u);
  double mean = 0;
  for (double g : gains) {
    EXPECT_TRUE(std::isfinite(g)) << t.output();
    EXPECT_LT(g, 1.0) << t.output();
    mean += g / 4;
  }
  EXPECT_LT(mean, 0.9) << t.output();
  const srtc::io::FitsImage og = srtc::io::read_fits_extension(im.string(), "OPTGAIN");
  ASSERT_EQ(og.data.cols(), 4);
  EXPECT_NEAR(og.data(0, 2), gains[2], 1e-12);
  const srtc::io::FitsImage primary = srtc::io::read_fits_image(im.string());
  EXPECT_EQ(primary.header.get_int("RESCOUNT"), 4);
  EXPECT_EQ(primary.header.get_int("NAVERAGE"), 4);  // one pair per plane by default
  // Refused: planes beyond the cube, a 2-D image of another unit (the cube's pupil), a cube of
  // another grid.
  const fs::path bad = t.dir / "im_res_bad.fits";
  EXPECT_NE(t.run(base + " --residual-first 29 --residual-count 4 --out " + bad.string()), 0);
  EXPECT_NE(t.output().find("planes within the cube's 30"), std::string::npos) << t.output();
  const std::string pupil = (t.dir / "res_pupil.fits").string();
  EXPECT_NE(t.run("measure-imat " + t.cfg.string() + " --calibration " + t.cal.string() + " --no-noise --modes 0-3 " +
                  "--residuals " + pupil + " --out " + bad.string()),
            0);
  EXPECT_NE(t.output().find("BUNIT"), std::string::npos) << t.output();
  srtc::io::FitsHeader h;
  h.set("BUNIT", "nm", "");
  h.set("PIXSCALE", srtc::io::read_fits_cube(res.string()).header.get_double("PIXSCALE"), "");
  const fs::path small = t.dir / "small_cube.fits";
  srtc::io::write_fits_cube(small.string(), std::vector<Eigen::ArrayXXd>(3, Eigen::ArrayXXd::Zero(8, 8)), h,
                            srtc::io::FitsPixel::kFloat32);
  EXPECT_NE(t.run("measure-imat " + t.cfg.string() + " --calibration " + t.cal.string() + " --no-noise --modes 0-3 " +
                  "--residuals " + small.string() + " --out " + bad.string()),
            0);
  EXPECT_NE(t.output().find("(the PWFS pupil grid)"), std::string::npos) << t.output();
  EXPECT_FALSE(fs::exists(bad));
}

}  // namespace
