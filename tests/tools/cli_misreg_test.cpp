// `srtc measure-imat` + `srtc misreg` + `srtc cm --misregistration` end to end on the tiny system
// (16 x 16 subapertures, envelope calibration): a mis-registration injected in the simulated
// measurement comes back from the identification, into a YAML section that `srtc cm` uses.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "srtc/io/calibration_files.hpp"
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
  EXPECT_EQ(j.at("jacobian").get<std::string>(), "exact");
  // The Broyden variant (one model evaluation per iteration) finds the same mis-registration;
  // --fixed-sensitivities contradicts it and is refused as a usage error.
  ASSERT_EQ(t.run("--json misreg " + t.cfg.string() + " --calibration " + t.cal.string() + " --measured " + im.string() +
                  " --jacobian broyden"),
            0)
      << t.output();
  const auto jb = srtc::testing::parse_json(t.output());
  EXPECT_EQ(jb.at("jacobian").get<std::string>(), "broyden");
  EXPECT_TRUE(jb.at("converged").get<bool>());
  EXPECT_NEAR(jb.at("m4_misregistration").at("shift_x_m").get<double>(), m->at("shift_x_m").get<double>(), 0.01 * 2.5);
  EXPECT_NEAR(jb.at("m4_misregistration").at("rotation_deg").get<double>(), m->at("rotation_deg").get<double>(), 0.01);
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

}  // namespace
