// `srtc validate` on a tiny system: a CM built through the library (16 x 16 subapertures, coarse
// M4) written to HDF5, a matching YAML configuration, a few frames. Checks the summary sheet, the
// exit code of the thresholds gate and the residual dump.
#include <fitsio.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "srtc/io/config.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/provenance.hpp"
#include "testing/small_loop.hpp"

namespace {

namespace fs = std::filesystem;

/// Exit code of `srtc validate` when a threshold fails (cli::kExitValidationFailed).
constexpr int kExitValidationFailed = 6;

struct Tiny {
  fs::path dir;
  std::string cm;
  int n_modes = 0, n_act = 0;
};

std::string config_text(double min_strehl);
/// The calibration hash of the tiny configuration (its thresholds are not part of it).
std::string tiny_calibration_hash() { return srtc::io::calibration_hash(srtc::io::parse_config(config_text(0.5))); }

const Tiny& tiny() {
  static const Tiny t = [] {
    Tiny t;
    t.dir = fs::temp_directory_path() / ("srtc_cli_validate_" + std::to_string(::getpid()));
    fs::create_directories(t.dir);
    const auto loop = srtc::testing::make_small_loop();
    t.cm = (t.dir / "cm.h5").string();
    srtc::cm::CommandMatrix cm;
    cm.data = loop->s2m;
    cm.n_modes = static_cast<int>(loop->s2m.rows());
    // Made for the configuration of config_text (its calibration hash), as `srtc cm` would.
    cm.config_hash = tiny_calibration_hash();
    srtc::io::write_cm(t.cm, cm, loop->m2c.cast<double>(), srtc::io::make_provenance("test"));
    t.n_modes = static_cast<int>(loop->s2m.rows());
    t.n_act = static_cast<int>(loop->m2c.rows());
    return t;
  }();
  return t;
}

std::string config_text(double min_strehl) {
  const auto o = srtc::testing::sample_options(16);
  std::ostringstream y;
  y.precision(17);
  y << "name: tiny\n"
    << "wfs:\n  n_subapertures: 16\n  pixels_per_subaperture: 2\n  modulation_radius_lambda_over_d: 3.0\n"
    << "  n_threads: 1\n  noise:\n    magnitude: 4.537\n"
    << "m4:\n  pitch_m: " << o.m4.pitch_m << "\n  actuators_per_petal: " << o.m4.actuators_per_petal << "\n"
    << "calibration:\n  pupil: actual\n"  // the small loop calibrates on the actual pupil
    << "validation:\n  n_frames: 40\n  warmup_frames: 10\n"
    << "  thresholds:\n    min_strehl: " << min_strehl << "\n    max_petal_piston_nm: 0\n";
  return y.str();
}

int run(const std::string& args) {
  const std::string cmd = std::string(SRTC_CLI) + " " + args + " > " + (tiny().dir / "out.txt").string() + " 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string read(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

/// The number after "key": in a JSON text (first occurrence).
double number(const std::string& json, const std::string& key) {
  const std::size_t p = json.find("\"" + key + "\"");
  if (p == std::string::npos) return NAN;
  return std::strtod(json.c_str() + json.find(':', p) + 1, nullptr);
}

TEST(CliValidate, WritesTheSummarySheetAndGatesOnThresholds) {
  const Tiny& t = tiny();
  const fs::path cfg = t.dir / "tiny.yaml";
  std::ofstream(cfg) << config_text(0.01);
  const fs::path out = t.dir / "pass";
  const fs::path dump = t.dir / "residuals.fits";
  const int rc = run("validate " + cfg.string() + " --cm " + t.cm + " --out " + out.string() + " --frames 40" +
                     " --dump-residuals " + dump.string());
  ASSERT_EQ(rc, 0) << read(t.dir / "out.txt");
  for (const char* f : {"summary.txt", "summary.json", "psf.png", "residual_map.png", "strehl.png", "tiptilt.png",
                        "petal_piston.png", "modal_variance.png"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  const std::string json = read(out / "summary.json");
  for (const char* key : {"\"strehl_peak\"", "\"strehl_wavefront\"", "\"tt_jitter_wf_mas\"", "\"wavefront_rms_nm\"",
                          "\"fragments\"", "\"ccs\"", "\"dropped_frames\"", "\"modal_variance_nm2\"", "\"passed\": true"})
    EXPECT_NE(json.find(key), std::string::npos) << key;
  // The dump holds the 30 measured frames of the 32 x 32 pupil grid.
  const srtc::io::FitsCube cube = srtc::io::read_fits_cube(dump.string());
  EXPECT_EQ(cube.frames.size(), 30u);
  EXPECT_EQ(cube.frames.front().rows(), 32);
  // ... with its unit, pixel scale, wavelength, frame rate and provenance (issue 10).
  const std::string hash = srtc::io::config_hash(srtc::io::load_config(cfg.string()));
  EXPECT_EQ(cube.header.get_string("BUNIT"), "nm");
  EXPECT_EQ(cube.header.get_double("PIXSCALE"), 1.25);
  EXPECT_EQ(cube.header.get_double("WAVELEN"), srtc::io::load_config(cfg.string()).validation.science_wavelength_m);
  EXPECT_EQ(cube.header.get_double("FRATE"), srtc::io::load_config(cfg.string()).wfs.frame_rate_hz);
  EXPECT_EQ(cube.header.get_string("CFGHASH"), hash);
  EXPECT_EQ(srtc::io::read_fits_image((t.dir / "residuals_pupil.fits").string()).header.get_double("PIXSCALE"), 1.25);
  // actuators.fits: a binary table with TTYPE / TUNIT, one row per M4 actuator, read by cfitsio.
  {
    fitsfile* f = nullptr;
    int status = 0;
    const std::string path = (out / "actuators.fits").string();
    ASSERT_EQ(fits_open_file(&f, path.c_str(), READONLY, &status), 0);
    char text[FLEN_VALUE] = {0};
    fits_read_key(f, TSTRING, "CFGHASH", text, nullptr, &status);
    EXPECT_EQ(std::string(text), hash);
    ASSERT_EQ(fits_movnam_hdu(f, BINARY_TBL, const_cast<char*>("ACTUATORS"), 0, &status), 0);
    const char* names[] = {"ACTUATOR", "POS_RMS", "POS_MAX", "FORCE_RMS", "FORCE_MAX"};
    const char* units[] = {"", "m", "m", "N", "N"};
    for (int c = 0; c < 5; ++c) {
      const std::string k = std::to_string(c + 1);
      fits_read_key(f, TSTRING, ("TTYPE" + k).c_str(), text, nullptr, &status);
      EXPECT_EQ(std::string(text), names[c]);
      if (units[c][0]) {
        fits_read_key(f, TSTRING, ("TUNIT" + k).c_str(), text, nullptr, &status);
        EXPECT_EQ(std::string(text), units[c]) << names[c];
      }
    }
    long rows = 0, nact = 0;
    fits_get_num_rows(f, &rows, &status);
    fits_read_key(f, TLONG, "NACT", &nact, nullptr, &status);
    EXPECT_EQ(rows, nact);
    EXPECT_GT(rows, 0);
    std::vector<double> force(rows);
    fits_read_col(f, TDOUBLE, 4, 1, 1, rows, nullptr, force.data(), nullptr, &status);
    EXPECT_TRUE(std::all_of(force.begin(), force.end(), [](double v) { return std::isfinite(v) && v >= 0; }));
    EXPECT_EQ(status, 0);
    fits_close_file(f, &status);
  }

  // `srtc analyze` on the dumped cube reproduces the validate metrics (same definitions, same
  // module); the cube is float32 nm, so they agree to a few float32 epsilons relative.
  const fs::path analyzed = t.dir / "analyze.json";
  ASSERT_EQ(run("analyze --phase " + dump.string() + " --pupil " + (t.dir / "residuals_pupil.fits").string() +
                " --pixel-scale-m 1.25 --unit nm --wavelength-m 3.7e-6 --psf-size 512 --loop-hz 1000 --json-out " +
                analyzed.string()),
            0)
      << read(t.dir / "out.txt");
  const std::string a = read(analyzed);
  for (const char* key : {"strehl_peak", "strehl_wavefront", "wavefront_rms_nm", "tt_jitter_wf_mas"}) {
    const double v = number(json, key), w = number(a, key);
    EXPECT_NEAR(v, w, 1e-5 * std::abs(v) + 1e-9) << key;
  }

  // An impossible Strehl requirement fails the gate with exit code 6 and says why.
  const fs::path cfg2 = t.dir / "strict.yaml";
  std::ofstream(cfg2) << config_text(1.0);
  const fs::path out2 = t.dir / "fail";
  EXPECT_EQ(run("validate " + cfg2.string() + " --cm " + t.cm + " --out " + out2.string() + " --frames 20"),
            kExitValidationFailed);
  EXPECT_NE(read(out2 / "summary.txt").find("min_strehl"), std::string::npos);
}

// --seeds N: N atmosphere/noise seeds (base + k), a sheet per run in DIR/seed_<atm>_<noise>/,
// the worst run's sheet in DIR with every run's figures, their spread and the thresholds applied.
TEST(CliValidate, SeveralSeedsWriteEveryRunAndGateOnAll) {
  const Tiny& t = tiny();
  const fs::path cfg = t.dir / "seeds.yaml";
  std::ofstream(cfg) << config_text(0.01) << "atmosphere:\n  seed: 300\n";
  const fs::path out = t.dir / "seeds";
  ASSERT_EQ(run("--json validate " + cfg.string() + " --cm " + t.cm + " --out " + out.string() + " --frames 30 --seeds 3"), 0)
      << read(t.dir / "out.txt");
  const std::string stdout_json = read(t.dir / "out.txt");
  const std::string json = read(out / "summary.json");
  EXPECT_EQ(number(json, "n_seeds"), 3.0);
  EXPECT_EQ(number(stdout_json, "n_seeds"), 3.0) << stdout_json.substr(0, 400);
  std::vector<double> strehl;
  for (int k = 0; k < 3; ++k) {
    const fs::path d = out / ("seed_" + std::to_string(300 + k) + "_" + std::to_string(4321 + k));
    ASSERT_TRUE(fs::exists(d / "summary.json")) << d;
    strehl.push_back(number(read(d / "summary.json"), "strehl_peak"));
  }
  // The top sheet is the worst run's (its own figures follow the "run" object with the seeds
  // table); its thresholds are stated in the text.
  const std::string top = json.substr(json.find("\"warmup_worst_frame\""));
  EXPECT_DOUBLE_EQ(number(top, "strehl_peak"), *std::min_element(strehl.begin(), strehl.end()));
  const std::string text = read(out / "summary.txt");
  EXPECT_NE(text.find("thresholds applied"), std::string::npos);
  EXPECT_NE(text.find("min_strehl 0.01"), std::string::npos) << text.substr(0, 600);
  // A gate between the worst and the best run fails the whole set (exit 6).
  const double mid = 0.5 * (*std::min_element(strehl.begin(), strehl.end()) + *std::max_element(strehl.begin(), strehl.end()));
  ASSERT_LT(*std::min_element(strehl.begin(), strehl.end()), mid);
  const fs::path cfg2 = t.dir / "seeds_strict.yaml";
  std::ofstream(cfg2) << config_text(mid) << "atmosphere:\n  seed: 300\n";
  EXPECT_EQ(run("validate " + cfg2.string() + " --cm " + t.cm + " --out " + (t.dir / "seeds2").string() +
                " --frames 30 --seeds 3"),
            kExitValidationFailed);
  EXPECT_NE(read(t.dir / "out.txt").find("seeds 30"), std::string::npos) << read(t.dir / "out.txt");
  // A residual cube is one seed's.
  EXPECT_NE(run("validate " + cfg.string() + " --cm " + t.cm + " --out " + (t.dir / "seeds3").string() +
                " --seeds 2 --dump-residuals " + (t.dir / "r.fits").string()),
            0);
}

TEST(CliValidate, ScenarioKeysReachTheLoopAndTheSheet) {
  // The issue-15 scenarios through the CLI: an initial petal error (recorded at the start and the
  // end in summary.json), a vibration line and a water-vapour NCPA; a petal the pupil has not
  // and a line above the Nyquist frequency are refused with the key named (exit 3).
  constexpr int kExitConfig = 3;
  const Tiny& t = tiny();
  const fs::path cfg = t.dir / "scenarios.yaml";
  std::ofstream(cfg) << config_text(0.0) << "  initial_petal_pattern: single\n  initial_petal: 3\n"
                     << "  initial_petal_amplitude_nm: 200\n  vibration_frequency_hz: [40]\n"
                     << "  vibration_amplitude_mas: [2]\n  ncpa_water_vapour_rms_nm: 50\n"
                     << "  ncpa_water_vapour_n_zernike: 20\n";
  const fs::path out = t.dir / "scenarios";
  ASSERT_EQ(run("validate " + cfg.string() + " --cm " + t.cm + " --out " + out.string() + " --frames 40"), 0)
      << read(t.dir / "out.txt");
  const std::string json = read(out / "summary.json");
  EXPECT_EQ(number(json, "driven_petal"), 3.0);
  EXPECT_NEAR(number(json, "driven_petal_initial_nm"), 200.0, 1e-6);
  const double final_nm = number(json, "driven_petal_final_nm");
  EXPECT_TRUE(std::isfinite(final_nm));  // what the loop leaves: physics in tests/sim/scenarios_test.cpp
  EXPECT_NE(json.find("\"final_petal_piston_nm\""), std::string::npos);
  for (const auto& [bad, key] : std::vector<std::pair<std::string, std::string>>{
           {"  initial_petal_pattern: single\n  initial_petal: 9\n  initial_petal_amplitude_nm: 100\n",
            "validation.initial_petal"},
           {"  vibration_frequency_hz: [600]\n  vibration_amplitude_mas: [1]\n", "validation.vibration_frequency_hz[0]"}}) {
    const fs::path b = t.dir / "scenario_bad.yaml";
    std::ofstream(b) << config_text(0.0) << bad;
    EXPECT_EQ(run("validate " + b.string() + " --cm " + t.cm + " --out " + (t.dir / "scenario_bad").string() +
                  " --frames 20"),
              kExitConfig)
        << read(t.dir / "out.txt");
    EXPECT_NE(read(t.dir / "out.txt").find(key), std::string::npos) << read(t.dir / "out.txt");
  }
}

TEST(CliValidate, ACmOfAnotherSystemIsRejected) {
  const Tiny& t = tiny();
  const fs::path cfg = t.dir / "other.yaml";
  std::string text = config_text(0.01);
  text.replace(text.find("n_subapertures: 16"), 18, "n_subapertures: 20");
  std::ofstream(cfg) << text;
  const int rc = run("validate " + cfg.string() + " --cm " + t.cm + " --out " + (t.dir / "x").string());
  EXPECT_NE(rc, 0);
  EXPECT_NE(rc, kExitValidationFailed);
}

// A FITS CM names its m2c by the hash of its data: the m2c of another CM beside it is refused.
TEST(CliValidate, AFitsCmWithAnotherCmsM2cIsRefused) {
  const Tiny& t = tiny();
  const fs::path cfg = t.dir / "m2c.yaml";
  std::ofstream(cfg) << config_text(0.01);
  const srtc::cm::CommandMatrix cm = srtc::io::read_cm(t.cm);
  const Eigen::MatrixXd m2c = srtc::io::Hdf5Reader(t.cm).read_matrix_f32("m2c").cast<double>();
  const std::string fits = (t.dir / "swap.fits").string();
  srtc::io::write_cm(fits, cm, m2c, srtc::io::make_provenance("test"));
  EXPECT_EQ(run("validate " + cfg.string() + " --cm " + fits + " --out " + (t.dir / "swap").string() + " --frames 20"), 0)
      << read(t.dir / "out.txt");
  srtc::io::write_fits_image(srtc::io::m2c_fits_path(fits), Eigen::MatrixXf((1.01 * m2c).cast<float>()));
  EXPECT_EQ(run("validate " + cfg.string() + " --cm " + fits + " --out " + (t.dir / "swap").string() + " --frames 20"), 5);
  EXPECT_NE(read(t.dir / "out.txt").find("belongs to another CM"), std::string::npos) << read(t.dir / "out.txt");
}

// Provenance (issue 11, failure 2): a CM of another configuration with the same shape (another
// alpha, another M4 coupling) validated and PASSED with exit 0. It is refused (exit 3, both
// hashes named) unless --force-foreign, and then the sheet says so.
TEST(CliValidate, ACmOfAnotherConfigurationOfTheSameShapeIsRefusedUnlessForced) {
  const Tiny& t = tiny();
  constexpr int kExitConfig = 3;
  const std::string own_hash = tiny_calibration_hash();
  const fs::path own_cfg = t.dir / "own.yaml";
  std::ofstream(own_cfg) << config_text(0.01);
  for (const bool coupling : {false, true}) {
    std::string text = config_text(0.01);
    if (coupling)
      text.replace(text.find("m4:\n"), 4, "m4:\n  coupling: 0.25\n");
    else
      text += "reconstruction:\n  alpha: 3.0\n";
    const fs::path cfg = t.dir / "foreign.yaml";
    std::ofstream(cfg) << text;
    const std::string other_hash = srtc::io::calibration_hash(srtc::io::load_config(cfg.string()));
    ASSERT_NE(other_hash, own_hash) << coupling;
    const fs::path out = t.dir / "foreign";
    EXPECT_EQ(run("validate " + cfg.string() + " --cm " + t.cm + " --out " + out.string() + " --frames 20"), kExitConfig)
        << coupling;
    const std::string err = read(t.dir / "out.txt");
    EXPECT_NE(err.find(own_hash), std::string::npos) << err;
    EXPECT_NE(err.find(other_hash), std::string::npos) << err;
    EXPECT_NE(err.find("--force-foreign"), std::string::npos) << err;
    // --initial-cm of another configuration: refused the same way.
    srtc::cm::CommandMatrix foreign = srtc::io::read_cm(t.cm);
    foreign.config_hash = other_hash;
    const std::string foreign_cm = (t.dir / "foreign_cm.h5").string();
    srtc::io::write_cm(foreign_cm, foreign, srtc::io::Hdf5Reader(t.cm).read_matrix_f32("m2c").cast<double>(),
                       srtc::io::make_provenance("test"));
    EXPECT_EQ(run("validate " + own_cfg.string() + " --cm " + t.cm + " --initial-cm " + foreign_cm + " --out " +
                  out.string() + " --frames 20"),
              kExitConfig);
    // Forced: validated, and the sheet names the foreign input.
    ASSERT_EQ(run("validate " + cfg.string() + " --cm " + t.cm + " --out " + out.string() + " --frames 20 --force-foreign"), 0)
        << read(t.dir / "out.txt");
    EXPECT_NE(read(out / "summary.txt").find("WARNING: inputs of another configuration"), std::string::npos);
    EXPECT_NE(read(out / "summary.json").find("\"foreign_inputs\""), std::string::npos);
  }
}

}  // namespace
