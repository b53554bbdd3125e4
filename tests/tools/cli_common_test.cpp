// What every subcommand shares (tools/cli_common.cpp): defaults in --help, "did you mean"
// suggestions, one exit code per error class, angle checks, the batch size limit, one JSON
// document on stdout under --json, CM inputs that are not CMs, bash completion. On the tiny system
// of cli_cm_test (16 x 16 subapertures, 6 x 28 M4 actuators; its calibration takes about a second).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "srtc/io/fits.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/provenance.hpp"
#include "testing/cli_runner.hpp"
#include "testing/json_parse.hpp"

namespace {
namespace fs = std::filesystem;
using srtc::testing::parse_json;
using srtc::testing::read_text;

// tools/cli_common.hpp
constexpr int kExitUsage = 2;
constexpr int kExitConfig = 3;
constexpr int kExitIo = 5;

struct Result {
  int code = -1;
  std::string out, err;
};

struct Tiny {
  fs::path dir, cfg, cal;
  std::string cm_fits, cm_h5;
  int setup_rc = -1;
  std::string setup_log;
  Tiny() {
    dir = fs::temp_directory_path() / ("srtc_cli_common_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    cfg = dir / "tiny.yaml";
    std::ofstream(cfg) << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
                       << "validation:\n  n_frames: 20\n  warmup_frames: 5\n";
    cal = dir / "calibration";
    cm_fits = (dir / "cm.fits").string();
    cm_h5 = (dir / "cm.h5").string();
    Result r = run("calibrate " + cfg.string() + " --out " + cal.string());
    if (r.code == 0) r = run("cm " + cfg.string() + " --calibration " + cal.string() + " --rotation-deg 12.5 --out " + cm_fits);
    if (r.code == 0) r = run("cm " + cfg.string() + " --calibration " + cal.string() + " --rotation-deg 12.5 --out " + cm_h5);
    setup_rc = r.code;
    setup_log = r.out + r.err;
  }
  ~Tiny() { fs::remove_all(dir); }
  /// `srtc <args>` with stdout and stderr captured apart.
  Result run(const std::string& args) const {
    const fs::path out = dir / "stdout.txt", err = dir / "stderr.txt";
    const std::string cmd = std::string(SRTC_CLI) + " " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(cmd.c_str());
    Result r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = read_text(out);
    r.err = read_text(err);
    return r;
  }
  std::string cm_args(const std::string& rest) const {
    return "cm " + cfg.string() + " --calibration " + cal.string() + " " + rest;
  }
  /// Files in folder sub of dir (0 when it does not exist).
  long count_files(const fs::path& sub) const {
    if (!fs::exists(sub)) return 0;
    long n = 0;
    for (const auto& e : fs::recursive_directory_iterator(sub)) n += e.is_regular_file();
    return n;
  }
};
const Tiny& tiny() {
  static Tiny t;
  return t;
}
bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

/// Every visible subcommand of `srtc --help` ("Subcommands:" section, one name per line).
std::vector<std::string> subcommands() {
  const Result r = tiny().run("--help");
  std::vector<std::string> names;
  std::istringstream in(r.out);
  bool in_section = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("Subcommands:", 0) == 0) {
      in_section = true;
      continue;
    }
    if (!in_section || line.size() < 3 || line[0] != ' ') continue;
    std::istringstream w(line);
    std::string name;
    w >> name;
    names.push_back(name);
  }
  return names;
}

TEST(CliCommon, SetUp) { ASSERT_EQ(tiny().setup_rc, 0) << tiny().setup_log; }

TEST(CliCommon, HelpOfEverySubcommandShowsTheDefaults) {
  const Tiny& t = tiny();
  const std::vector<std::string> subs = subcommands();
  ASSERT_GE(subs.size(), 12u) << "srtc --help lists the subcommands";
  for (const auto& s : subs) {
    const Result r = t.run(s + " --help");
    EXPECT_EQ(r.code, 0) << s;
    EXPECT_TRUE(contains(r.out, "Usage:")) << s;
  }
  // One default per subcommand that has one (CLI11 prints NAME TYPE=DEFAULT).
  const std::vector<std::pair<std::string, std::string>> defaults = {
      {"cm", "--max-files INT:POSITIVE=1000"},     {"validate", "--out TEXT=validation"},
      {"pipeline", "--out TEXT=matrices"},          {"pipeline", "--rotation-deg FLOAT"},
      {"analyze", "--psf-size INT"},                {"analyze", "--unit TEXT"},
      {"wfs", "--out TEXT=."}};
  for (const auto& [sub, text] : defaults) EXPECT_TRUE(contains(t.run(sub + " --help").out, text)) << sub << ": " << text;
  const std::string analyze = t.run("analyze --help").out;
  EXPECT_TRUE(contains(analyze, "=512")) << analyze;
  EXPECT_TRUE(contains(analyze, "=3.7e-06")) << analyze;
  EXPECT_TRUE(contains(analyze, "=nm")) << analyze;
  EXPECT_TRUE(contains(t.run("pipeline --help").out, "FLOAT=0")) << "the pipeline's default angle is shown";
}

TEST(CliCommon, CmNeedsItsAngle) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const fs::path out = t.dir / "no_angle.fits";
  const Result r = t.run(t.cm_args("--out " + out.string()));
  EXPECT_EQ(r.code, kExitUsage);
  EXPECT_TRUE(contains(r.err, "--rotation-deg is required")) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // The angle a CM was made for is printed on its output line.
  const Result ok = t.run(t.cm_args("--rotation-deg -7.25 --out " + (t.dir / "neg.h5").string()));
  ASSERT_EQ(ok.code, 0) << ok.err;
  EXPECT_TRUE(contains(ok.out, "at -7.25 deg")) << ok.out;
}

TEST(CliCommon, ValidateSaysWhereItWrites) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  // Without --out the sheet goes to ./validation of the current directory: run from dir.
  const std::string cmd = "cd " + t.dir.string() + " && " + std::string(SRTC_CLI) + " validate " + t.cfg.string() +
                          " --cm " + t.cm_h5 + " --frames 12 > " + (t.dir / "v.txt").string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  const std::string log = read_text(t.dir / "v.txt");
  ASSERT_TRUE(WIFEXITED(status)) << log;
  EXPECT_TRUE(WEXITSTATUS(status) == 0 || WEXITSTATUS(status) == 6) << log;
  EXPECT_TRUE(contains(log, "summary in validation (" + (t.dir / "validation").string() + ")")) << log;
  EXPECT_TRUE(contains(log, "pupil angle 12.5 deg (the CM's angle)")) << log;
  EXPECT_TRUE(fs::exists(t.dir / "validation" / "summary.json"));
}

TEST(CliCommon, MisspeltSubcommandsAndOptionsGetASuggestion) {
  const Tiny& t = tiny();
  const Result sub = t.run("clibrate " + t.cfg.string());
  EXPECT_EQ(sub.code, kExitUsage);
  EXPECT_TRUE(contains(sub.err, "unknown subcommand 'clibrate'; did you mean 'calibrate'?")) << sub.err;
  const Result opt = t.run(t.cm_args("--rotaton-deg 3 --out x.fits"));
  EXPECT_EQ(opt.code, kExitUsage);
  EXPECT_TRUE(contains(opt.err, "srtc cm: unknown option '--rotaton-deg'; did you mean '--rotation-deg'?")) << opt.err;
  const Result eq = t.run("validate " + t.cfg.string() + " --cm " + t.cm_h5 + " --frams=3");
  EXPECT_EQ(eq.code, kExitUsage);
  EXPECT_TRUE(contains(eq.err, "did you mean '--frames'?")) << eq.err;
  // The old `srtc analyze --json FILE`: --json is the global flag now, and the error says so.
  const Result old_json = t.run("analyze --phase a.fits --pupil b.fits --pixel-scale-m 0.5 --json out.json");
  EXPECT_EQ(old_json.code, kExitUsage);
  EXPECT_TRUE(contains(old_json.err, "--json-out FILE")) << old_json.err;
  const Result global = t.run("--jsn info");
  EXPECT_EQ(global.code, kExitUsage);
  EXPECT_TRUE(contains(global.err, "did you mean '--json'?")) << global.err;
  // Global flags are known after the subcommand too; an unrelated name gets the list, no guess.
  const Result unrelated = t.run("frobnicate");
  EXPECT_EQ(unrelated.code, kExitUsage);
  EXPECT_FALSE(contains(unrelated.err, "did you mean")) << unrelated.err;
  EXPECT_TRUE(contains(unrelated.err, "subcommands: ")) << unrelated.err;
  EXPECT_TRUE(contains(unrelated.err, "calibrate")) << unrelated.err;
}

TEST(CliCommon, AMissingInputExitsFiveInEverySubcommand) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const std::string missing = (t.dir / "missing.yaml").string();
  const std::string nofile = (t.dir / "nothing_here.fits").string();
  const std::string cfg = t.cfg.string(), cal = t.cal.string(), out = (t.dir / "never").string();
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"config " + missing, missing},
      {"geometry " + missing, missing},
      {"imat " + missing + " --out " + out, missing},
      {"wfs " + missing + " --phase " + nofile, missing},
      {"wfs " + cfg + " --phase " + nofile + " --out " + out, nofile},
      {"calibrate " + missing + " --out " + out, missing},
      {"cm " + missing + " --calibration " + cal + " --rotation-deg 0 --out " + out + ".fits", missing},
      {"cm " + cfg + " --calibration " + out + " --rotation-deg 0 --out " + out + ".fits", out},
      {"table-check " + cfg + " --calibration " + out + " --rotation-deg 1", out},
      {"validate " + missing + " --cm " + t.cm_h5 + " --out " + out, missing},
      {"validate " + cfg + " --cm " + nofile + " --out " + out, nofile},
      {"validate " + cfg + " --cm " + t.cm_h5 + " --calibration " + out + " --out " + out, out},
      {"analyze --phase " + nofile + " --pupil " + nofile + " --pixel-scale-m 0.5", nofile},
      {"inspect " + nofile, nofile},
      {"pipeline " + missing + " --out " + out, missing},
  };
  for (const auto& [args, name] : cases) {
    const Result r = t.run(args);
    EXPECT_EQ(r.code, kExitIo) << args << "\n" << r.err;
    EXPECT_TRUE(contains(r.err, "srtc: error: ")) << args << "\n" << r.err;
    EXPECT_TRUE(contains(r.err, name)) << args << "\n" << r.err;
  }
  EXPECT_FALSE(fs::exists(out)) << "nothing is written when an input is missing";
  // A file of the wrong shape is an I/O error too (README: 5 = ... of the wrong shape).
  const std::string small = (t.dir / "small.fits").string();
  srtc::io::write_fits_image(small, Eigen::MatrixXd(Eigen::MatrixXd::Zero(3, 3)));
  const Result shape = t.run("wfs " + cfg + " --phase " + small + " --out " + out);
  EXPECT_EQ(shape.code, kExitIo) << shape.err;
  // The other classes: command line 2, value 3.
  EXPECT_EQ(t.run("validate " + cfg).code, kExitUsage) << "missing --cm";
  EXPECT_EQ(t.run("validate " + cfg + " --cm " + t.cm_h5 + " --frames -4").code, kExitConfig) << "value out of its rule";
  EXPECT_EQ(t.run("validate " + cfg + " --cm " + t.cm_h5 + " --frames many").code, kExitConfig) << "not a number";
  EXPECT_EQ(t.run("analyze --phase a --pupil b --pixel-scale-m 0.5 --unit furlong").code, kExitConfig);
  EXPECT_EQ(t.run("cm " + cfg + " --calibration " + cal + " --rotation-deg 0 --out x.txt").code, kExitConfig);
}

TEST(CliCommon, AnglesAreFiniteAndWithinOneTurn) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const fs::path out_dir = t.dir / "angles";
  const std::string out = (out_dir / "a.fits").string();
  struct Case {
    std::string args, value, rule;
  };
  const std::vector<Case> cases = {
      {t.cm_args("--rotation-deg nan --out " + out), "'nan'", "finite"},
      {t.cm_args("--rotation-deg inf --out " + out), "'inf'", "finite"},
      {t.cm_args("--rotation-deg 372 --out " + out), "'372'", "within [-360, 360] deg"},
      {t.cm_args("--rotation-deg -361 --out " + out), "'-361'", "within [-360, 360] deg"},
      {t.cm_args("--rotation-deg 0:nan:1 --out " + out), "STOP 'nan'", "finite"},
      {t.cm_args("--rotation-deg 0:400:10 --out " + out), "STOP '400'", "within [-360, 360] deg"},
      {t.cm_args("--rotation-deg 0:10:0 --out " + out), "STEP '0'", "step > 0"},
      {t.cm_args("--rotation-deg 10:0:1 --out " + out), "'10:0:1'", "STOP >= START"},
      {t.cm_args("--rotation-deg 1:2 --out " + out), "'1:2'", "START:STOP:STEP"},
      {t.cm_args("--rotation-misreg-deg nan --rotation-deg 0 --out " + out), "'nan'", "finite"},
      {"validate " + t.cfg.string() + " --cm " + t.cm_h5 + " --rotation-deg nan --out " + out_dir.string(), "'nan'", "finite"},
      {"pipeline " + t.cfg.string() + " --rotation-deg 372 --out " + out_dir.string(), "'372'", "within"},
      {"calibrate " + t.cfg.string() + " --pupil actual --rotation-deg nan --out " + out_dir.string(), "'nan'", "finite"},
      {"calibrate " + t.cfg.string() + " --angle-table 0:30:nan --out " + out_dir.string(), "STEP 'nan'", "finite"},
      {"table-check " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 1 nan", "'nan'", "finite"},
  };
  for (const auto& c : cases) {
    const Result r = t.run(c.args);
    EXPECT_EQ(r.code, kExitConfig) << c.args << "\n" << r.err;
    const std::string option = contains(c.args, "misreg") ? "--rotation-misreg-deg" : contains(c.args, "angle-table") ? "--angle-table" : "--rotation-deg";
    EXPECT_TRUE(contains(r.err, option + ": ")) << "names the option: " << r.err;
    EXPECT_TRUE(contains(r.err, c.value)) << "names the value: " << r.err;
    EXPECT_TRUE(contains(r.err, c.rule)) << "states the rule: " << r.err;
    EXPECT_FALSE(contains(r.err, "projector")) << r.err;
  }
  EXPECT_TRUE(contains(t.run(t.cm_args("--rotation-deg 372 --out " + out)).err, "give 12")) << "the equivalent angle";
  EXPECT_FALSE(fs::exists(out_dir)) << "nothing is written for a refused angle";
  // The ends of the range are angles.
  EXPECT_EQ(t.run(t.cm_args("--rotation-deg -360 --out " + (t.dir / "m360.h5").string())).code, 0);
  EXPECT_EQ(t.run(t.cm_args("--rotation-deg 360 --out " + (t.dir / "p360.h5").string())).code, 0);
}

TEST(CliCommon, ABatchOverTheFileLimitIsRefusedBeforeWritingAnything) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const fs::path out_dir = t.dir / "batch";
  // 36,001 angles (the runaway batch, within one turn) against the default 1000 files.
  const Result big = t.run(t.cm_args("--rotation-deg 0:360:0.01 --out " + (out_dir / "b.h5").string()));
  EXPECT_EQ(big.code, kExitConfig) << big.err;
  EXPECT_TRUE(contains(big.err, "--rotation-deg 0:360:0.01 (36001 angles)")) << big.err;
  EXPECT_TRUE(contains(big.err, "at most --max-files 1000 files, got 36001 files")) << big.err;
  EXPECT_EQ(t.count_files(out_dir), 0);
  // FITS: 2 files per CM (the CM and its _m2c). 5 angles = 10 files: refused at 9, written at 10.
  const Result nine = t.run(t.cm_args("--rotation-deg 0:1:0.25 --max-files 9 --out " + (out_dir / "f.fits").string()));
  EXPECT_EQ(nine.code, kExitConfig) << nine.err;
  EXPECT_TRUE(contains(nine.err, "got 10 files (about ")) << "with the calibration read, the size is estimated: " << nine.err;
  EXPECT_EQ(t.count_files(out_dir), 0);
  const Result ten = t.run(t.cm_args("--rotation-deg 0:1:0.25 --max-files 10 --out " + (out_dir / "f.fits").string()));
  EXPECT_EQ(ten.code, 0) << ten.err;
  EXPECT_EQ(t.count_files(out_dir), 10);
}

TEST(CliCommon, AnM2cOrCalibrationGivenAsCmIsRefusedAtOnce) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const std::string m2c = (t.dir / "cm_m2c.fits").string();
  ASSERT_TRUE(fs::exists(m2c));
  const Result r = t.run("validate " + t.cfg.string() + " --cm " + m2c + " --calibration " + t.cal.string());
  EXPECT_EQ(r.code, kExitIo) << r.err;
  EXPECT_TRUE(contains(r.err, "--cm " + m2c + ": expected a CM written by `srtc cm`")) << r.err;
  EXPECT_TRUE(contains(r.err, "the modal basis m2c (168 actuators x ")) << r.err;
  EXPECT_TRUE(contains(r.err, "give the CM itself, " + t.cm_fits)) << r.err;
  // The same m2c renamed: recognised by its shape (NAXIS1 = NMODES of a modal header).
  const std::string renamed = (t.dir / "basis.fits").string();
  fs::copy_file(m2c, renamed, fs::copy_options::overwrite_existing);
  const Result ren = t.run("validate " + t.cfg.string() + " --cm " + renamed);
  EXPECT_EQ(ren.code, kExitIo) << ren.err;
  EXPECT_TRUE(contains(ren.err, "the modal basis m2c")) << ren.err;
  EXPECT_TRUE(contains(ren.err, "give the CM file written with it")) << ren.err;
  // A real CM named like an m2c is a CM (its shape says so).
  const std::string named = (t.dir / "odd_m2c.fits").string();
  fs::copy_file(t.cm_fits, named, fs::copy_options::overwrite_existing);
  fs::copy_file(m2c, (t.dir / "odd_m2c_m2c.fits").string(), fs::copy_options::overwrite_existing);
  const Result real = t.run("validate " + t.cfg.string() + " --cm " + named + " --frames 12 --out " + (t.dir / "v_named").string());
  EXPECT_TRUE(real.code == 0 || real.code == 6) << real.err;
  const Result c = t.run("validate " + t.cfg.string() + " --initial-cm " + (t.cal / "calibration.h5").string() + " --cm " + t.cm_h5);
  EXPECT_EQ(c.code, kExitIo) << c.err;
  EXPECT_TRUE(contains(c.err, "--initial-cm")) << c.err;
  EXPECT_TRUE(contains(c.err, "a calibration file")) << c.err;
  // The FITS CM with the calibration directory (issue 10's first case) is validated.
  const Result fits = t.run("validate " + t.cfg.string() + " --cm " + t.cm_fits + " --calibration " + t.cal.string() +
                            " --frames 12 --out " + (t.dir / "v_fits").string());
  EXPECT_TRUE(fits.code == 0 || fits.code == 6) << fits.err;
  EXPECT_TRUE(fs::exists(t.dir / "v_fits" / "summary.json")) << fits.err;
}

TEST(CliCommon, AZonalCmIsValidatedAsItsModalCm) {
  // s2c = m2c s2m: validate turns it back into modes (least squares on m2c) and closes the same loop.
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const std::string zonal = (t.dir / "zonal.h5").string();
  ASSERT_EQ(t.run(t.cm_args("--zonal --rotation-deg 12.5 --out " + zonal)).code, 0);
  const auto metrics = [&](const std::string& cm, const std::string& out) {
    const Result r = t.run("--json validate " + t.cfg.string() + " --cm " + cm + " --frames 12 --out " + (t.dir / out).string());
    EXPECT_TRUE(r.code == 0 || r.code == 6) << r.err;
    const auto doc = parse_json(r.out);
    return std::make_pair(doc.at("strehl_peak").get<double>(), doc.at("wavefront_rms_nm").get<double>());
  };
  // FFTW plans chosen by timing round differently from run to run and the loops drift apart at
  // the 1e-3 level (seen under load): estimate plans make both runs reproducible.
  ::setenv("SRTC_FFT_PLANNING", "estimate", 1);
  const auto modal = metrics(t.cm_h5, "v_modal");
  const auto from_zonal = metrics(zonal, "v_zonal");
  const auto again = metrics(t.cm_h5, "v_modal2");
  ::unsetenv("SRTC_FFT_PLANNING");
  EXPECT_EQ(again.first, modal.first);  // bit-reproducible
  EXPECT_EQ(again.second, modal.second);
  // The modes of the zonal CM are the modal CM to float precision (the float32 round trip of s2c):
  // s2m = (m2c^T m2c)^-1 m2c^T s2c, computed here as validate does.
  {
    const srtc::io::Hdf5Reader zr(zonal), mr(t.cm_h5);
    const Eigen::MatrixXd m2c = zr.read_matrix_f32("m2c").cast<double>();
    const Eigen::MatrixXd s2c = zr.read_matrix_f32("s2c").cast<double>();
    const Eigen::MatrixXd s2m = mr.read_matrix_f32("s2m").cast<double>();
    const Eigen::MatrixXd back = (m2c.transpose() * m2c).ldlt().solve(m2c.transpose() * s2c);
    EXPECT_LT((back - s2m).norm() / s2m.norm(), 1e-5);
  }
  // The same loop: this tiny loop runs at Strehl ~0.08, where the PWFS is far from linear and a
  // 1e-7 change of s2m moves the 12-frame Strehl by ~5e-3 relative (measured 4.9e-3 with
  // reproducible FFT plans), so the loops agree to 2 %, not to float precision.
  EXPECT_NEAR(from_zonal.first, modal.first, 2e-2 * modal.first);
  EXPECT_NEAR(from_zonal.second, modal.second, 2e-2 * modal.second);
  // A zonal CM outside the span of m2c is not silently projected.
  const std::string odd = (t.dir / "odd.h5").string();
  srtc::cm::CommandMatrix c = srtc::io::read_cm(zonal);
  const Eigen::MatrixXf m2c = srtc::io::Hdf5Reader(zonal).read_matrix_f32("m2c");
  {
    // Add a command pattern orthogonal to every mode: r - m2c (m2c^T m2c)^-1 m2c^T r for a fixed r.
    const Eigen::MatrixXd m = m2c.cast<double>();
    std::mt19937 rng(7);
    std::normal_distribution<double> normal;
    Eigen::VectorXd r(m.rows());
    for (auto& v : r) v = normal(rng);
    const Eigen::VectorXd outside = r - m * (m.transpose() * m).ldlt().solve(m.transpose() * r);
    ASSERT_GT(outside.norm(), 0.1 * r.norm()) << "m2c has fewer modes than actuators";
    c.data += (outside.normalized() * Eigen::RowVectorXd::Ones(c.data.cols()) * c.data.norm() /
               std::sqrt(double(c.data.cols()))).cast<float>();
  }
  srtc::io::write_cm(odd, c, m2c.cast<double>(), srtc::io::make_provenance(c.config_hash));
  const Result r = t.run("validate " + t.cfg.string() + " --cm " + odd + " --frames 12 --out " + (t.dir / "v_odd").string());
  EXPECT_EQ(r.code, kExitConfig) << r.err;
  EXPECT_TRUE(contains(r.err, "in the span of m2c")) << r.err << r.out;
}

TEST(CliCommon, JsonIsOneDocumentOnStdoutEverywhere) {
  const Tiny& t = tiny();
  ASSERT_EQ(t.setup_rc, 0);
  const std::string cfg = t.cfg.string();
  // An OPD map on the pupil grid for `srtc wfs` (its size from `srtc --json geometry`).
  const Result g = t.run("--json geometry " + cfg);
  ASSERT_EQ(g.code, 0) << g.err;
  const int n = static_cast<int>(parse_json(g.out).at("wfs").at("pupil_grid_pixels").get<int>());
  const std::string phase = (t.dir / "phase.fits").string();
  srtc::io::write_fits_image(phase, Eigen::MatrixXd(Eigen::MatrixXd::Zero(n, n)));
  const std::vector<std::string> commands = {
      "wfs " + cfg + " --phase " + phase + " --out " + (t.dir / "wfs_json").string(),
      "config " + cfg,
      "config --template",
      "config --reference",
      "geometry " + cfg,
      "imat " + cfg + " --out " + (t.dir / "imat").string(),
      "calibrate " + cfg + " --out " + (t.dir / "cal_json").string(),
      t.cm_args("--rotation-deg 3 --out " + (t.dir / "j.h5").string()),
      t.cm_args("--rotation-deg 0:1:0.5 --out " + (t.dir / "jb.h5").string()),
      "inspect " + t.cm_h5,
      "inspect " + t.cm_fits,
      "validate " + cfg + " --cm " + t.cm_h5 + " --frames 12 --out " + (t.dir / "v_json").string(),
      "info",
      "completion bash",
      // Errors too: {"ok": false, ...}.
      "config " + (t.dir / "missing.yaml").string(),
      t.cm_args("--rotation-deg nan --out x.fits"),
      "clibrate",
  };
  for (const auto& c : commands) {
    const Result r = t.run("--json " + c);
    try {
      const auto doc = parse_json(r.out);
      if (r.code != 0 && r.code != 6) {
        ASSERT_TRUE(doc.contains("exit_code")) << c << "\n" << r.out;
        EXPECT_EQ(doc.at("exit_code").get<int>(), r.code) << c;
        EXPECT_FALSE(doc.at("ok").get<bool>()) << c;
        EXPECT_FALSE(doc.at("error").get<std::string>().empty()) << c;
      }
    } catch (const std::exception& e) {
      ADD_FAILURE() << "srtc --json " << c << ": " << e.what() << "\nstdout:\n" << r.out << "\nstderr:\n" << r.err;
    }
  }
  // The parser is strict: text before the document (what `srtc --json pipeline` used to print).
  EXPECT_THROW(parse_json("== srtc pipeline: geometry\n{\"ok\": true}"), std::runtime_error);
  EXPECT_THROW(parse_json("{\"a\": 1}\n{\"b\": 2}"), std::runtime_error);
  EXPECT_THROW(parse_json("{\"a\": nan}"), std::runtime_error);
  EXPECT_NO_THROW(parse_json(" {\"a\": [1, -2.5e-3, true, null, \"x\\n\"]}\n"));
}

TEST(CliCommon, BashCompletionComesFromTheCli) {
  const Tiny& t = tiny();
  const Result r = t.run("completion bash");
  ASSERT_EQ(r.code, 0) << r.err;
  for (const auto& s : subcommands()) EXPECT_TRUE(contains(r.out, " " + s + ") flags=")) << s;
  EXPECT_TRUE(contains(r.out, "complete -o default -F _srtc srtc"));
  const fs::path script = t.dir / "srtc.bash";
  std::ofstream(script) << r.out;
  // Valid bash, and it completes: subcommands, then the options of the chosen one.
  const auto complete = [&](const std::string& words, int cword) {
    const fs::path out = t.dir / "complete.txt";
    const std::string cmd = "bash -c 'source " + script.string() + " && COMP_WORDS=(" + words +
                            ") && COMP_CWORD=" + std::to_string(cword) + " && _srtc && echo \"${COMPREPLY[*]}\"' > " +
                            out.string() + " 2>&1";
    EXPECT_EQ(std::system(cmd.c_str()), 0) << read_text(out);
    return read_text(out);
  };
  EXPECT_EQ(complete("srtc cal", 1), "calibrate\n");
  EXPECT_EQ(complete("srtc cm --rot", 2), "--rotation-deg --rotation-misreg-deg\n");
  EXPECT_EQ(complete("srtc --json valid", 2), "validate\n");
  EXPECT_EQ(complete("srtc cm --out \"\"", 3), "\n") << "after an option with a value: file names (bash default)";
  EXPECT_TRUE(contains(complete("srtc analyze --js", 2), "--json-out")) << "and the global flags";
}

}  // namespace
