// Runs the srtc binary: `srtc config` (validation, exit codes, --json), `srtc inspect`.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <cmath>
#include <fstream>
#include <sstream>
#include <string>

#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "testing/json_parse.hpp"

namespace {

namespace fs = std::filesystem;

struct Result {
  int code = -1;
  std::string out;
  std::string err;
};

class CliConfig : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("srtc_cli_config_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string file(const std::string& name, const std::string& text = "") const {
    const std::string p = (dir_ / name).string();
    if (!text.empty()) std::ofstream(p) << text;
    return p;
  }
  static std::string slurp(const fs::path& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  /// Runs `srtc <args>` with stdout and stderr captured.
  Result run(const std::string& args) const {
    const fs::path out = dir_ / "stdout.txt", err = dir_ / "stderr.txt";
    const std::string cmd = std::string(SRTC_CLI) + " " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(cmd.c_str());
    Result r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(out);
    r.err = slurp(err);
    fs::remove(out);
    fs::remove(err);
    return r;
  }
  fs::path dir_;
};

constexpr int kExitConfig = 3;  // tools/cli_common.hpp
constexpr int kExitIo = 5;

TEST_F(CliConfig, PrintsTheResolvedConfiguration) {
  const Result r = run("config " + file("c.yaml", "wfs:\n  n_subapertures: 40\n"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("  n_subapertures: 40"), std::string::npos);
  EXPECT_NE(r.out.find("  pitch_m: 0.5"), std::string::npos) << "defaults are printed";
  EXPECT_NE(r.out.find("# config_hash: "), std::string::npos);

  const Result j = run("config " + file("c.yaml") + " --json");
  ASSERT_EQ(j.code, 0) << j.err;
  EXPECT_EQ(j.out.front(), '{');
  EXPECT_NE(j.out.find("\"n_subapertures\": 40"), std::string::npos);

  // The printed YAML is itself a valid configuration with the same content.
  const std::string resolved = file("resolved.yaml", r.out);
  const Result again = run("config " + resolved);
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_EQ(again.out, r.out);
}

TEST_F(CliConfig, BrokenFileListsEveryProblemAndWritesNothing) {
  const std::string cfg = file("bad.yaml",
                               "wfs:\n  n_subapertures: -3\n  pixels: 2\npupil:\n  gap_m: \"abc\"\n"
                               "m4:\n  coupling: 2\n");
  const fs::path out_dir = dir_ / "never";
  const Result r = run("config " + cfg + " --out " + (out_dir / "resolved.yaml").string());
  EXPECT_EQ(r.code, kExitConfig);
  EXPECT_NE(r.err.find("4 problems"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("wfs.n_subapertures: -3 (must be >= 2)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("wfs.pixels: \"2\" (unknown key"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("pupil.gap_m: \"abc\" (must be a number)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("m4.coupling: 2"), std::string::npos) << r.err;
  EXPECT_TRUE(r.out.empty());
  EXPECT_FALSE(fs::exists(out_dir)) << "nothing is written for a broken configuration";

  // The same holds for a stage that writes matrices.
  const Result g = run("geometry " + cfg + " --out " + out_dir.string());
  EXPECT_EQ(g.code, kExitConfig) << g.err;
  EXPECT_FALSE(fs::exists(out_dir));
}

// The maps of `srtc geometry --out` carry metric axes: a linear world coordinate per axis whose
// pixel centres put the pupil's outer rim at the outer radius the report states, the optical axis
// inside the central obstruction, and the VDM grid (n + 1 actuators of one subaperture) centred.
TEST_F(CliConfig, GeometryMapsHaveMetricAxes) {
  const std::string cfg = file("g.yaml", "name: g\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n"
                                         "  actuators_per_petal: 28\n");
  const fs::path out = dir_ / "geo";
  const Result r = run("--json geometry " + cfg + " --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  // The number after "key": in the report (no <regex>: gcc 12 warns inside it under -O1 + ASan).
  const auto number = [&](const std::string& key) {
    const std::size_t at = r.out.find("\"" + key + "\": ");
    EXPECT_NE(at, std::string::npos) << key << " in " << r.out;
    return at == std::string::npos ? std::nan("") : std::stod(r.out.substr(at + key.size() + 4));
  };
  const double r_outer_m = 0.5 * number("outer_diameter_m");
  const double r_inner_m = 0.5 * number("central_obstruction_m");
  const double sub_m = number("subaperture_m");
  ASSERT_TRUE(std::isfinite(r_outer_m) && std::isfinite(r_inner_m) && std::isfinite(sub_m));

  const srtc::io::FitsImage pupil = srtc::io::read_fits_matrix((out / "pupil.fits").string());
  const double dx = pupil.header.get_double("CDELT1"), dy = pupil.header.get_double("CDELT2");
  EXPECT_EQ(pupil.header.get_string("CUNIT1"), "m");
  EXPECT_EQ(pupil.header.get_string("CTYPE2"), "Y");
  EXPECT_EQ(pupil.header.get_string("BUNIT"), "1");
  EXPECT_DOUBLE_EQ(dx, pupil.header.get_double("PIXSIZE"));
  EXPECT_DOUBLE_EQ(pupil.header.get_double("CRPIX1"), 0.5 * double(pupil.data.cols() + 1));
  // World coordinate of pixel (ix, iy), 0-based: (ix + 1 - CRPIX) CDELT + CRVAL.
  const auto x_m = [&](Eigen::Index ix) {
    return (double(ix) + 1 - pupil.header.get_double("CRPIX1")) * dx + pupil.header.get_double("CRVAL1");
  };
  const auto y_m = [&](Eigen::Index iy) {
    return (double(iy) + 1 - pupil.header.get_double("CRPIX2")) * dy + pupil.header.get_double("CRVAL2");
  };
  double r_max = 0, r_min = 1e9;
  for (Eigen::Index iy = 0; iy < pupil.data.rows(); ++iy)
    for (Eigen::Index ix = 0; ix < pupil.data.cols(); ++ix)
      if (pupil.data(iy, ix) > 0.5) {
        const double rr = std::hypot(x_m(ix), y_m(iy));
        r_max = std::max(r_max, rr);
        r_min = std::min(r_min, rr);
      }
  const double half_diag = dx / std::sqrt(2.0);
  EXPECT_LE(r_max, r_outer_m + half_diag);
  EXPECT_GE(r_max, r_outer_m - 2 * dx);
  EXPECT_GE(r_min, r_inner_m - half_diag);
  EXPECT_LE(r_min, r_inner_m + 2 * dx);

  const srtc::io::FitsImage vdm = srtc::io::read_fits_matrix((out / "vdm_actuators.fits").string());
  EXPECT_EQ(vdm.data.cols(), 17);
  EXPECT_DOUBLE_EQ(vdm.header.get_double("CDELT1"), sub_m);
  EXPECT_DOUBLE_EQ(vdm.header.get_double("CRPIX2"), 9.0);  // the middle actuator sits on the axis
  EXPECT_FALSE(vdm.header.find_string("BUNIT").has_value());
  EXPECT_TRUE(fs::exists(out / "pupil.png"));
}

TEST_F(CliConfig, WritesResolvedFileWhenValid) {
  const std::string out = (dir_ / "sub" / "resolved.json").string();
  const Result r = run("config " + file("c.yaml", "name: lite\n") + " --out " + out);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(slurp(out).find("\"name\": \"lite\""), std::string::npos);
  // With the global --json: JSON on stdout, the file still in the format of its extension.
  const std::string yaml = (dir_ / "resolved.yaml").string();
  const Result j = run("--json config " + file("c.yaml") + " --out " + yaml);
  ASSERT_EQ(j.code, 0) << j.err;
  EXPECT_EQ(j.out.front(), '{');
  EXPECT_NE(slurp(yaml).find("name: \"lite\""), std::string::npos) << slurp(yaml);
  EXPECT_EQ(slurp(yaml).find("{"), std::string::npos) << "YAML, not JSON";
}

TEST_F(CliConfig, MissingFileAndUsageErrors) {
  const Result r = run("config " + (dir_ / "missing.yaml").string());
  EXPECT_EQ(r.code, kExitIo);
  EXPECT_NE(r.err.find("missing.yaml"), std::string::npos);
  EXPECT_EQ(run("config --no-such-flag x.yaml").code, 2);
  const Result ref = run("config --reference");
  EXPECT_EQ(ref.code, 0);
  EXPECT_NE(ref.out.find("| `wfs.n_subapertures` | integer | `90` |"), std::string::npos);
}

TEST_F(CliConfig, ExamplesValidate) {
  // Every configuration in examples/ (metis, metis-lite, the super hero pair, ...).
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(std::string(SRTC_SOURCE_DIR) + "/examples")) {
    if (e.path().extension() != ".yaml") continue;
    const Result r = run("config " + e.path().string());
    EXPECT_EQ(r.code, 0) << e.path() << ": " << r.err;
    ++n;
  }
  EXPECT_GE(n, 4);
}

TEST_F(CliConfig, InspectListsDatasetsAndProvenance) {
  const std::string h5 = file("m.h5");
  {
    srtc::io::Hdf5Writer w(h5);
    w.write("v2s", Eigen::MatrixXf::Zero(6, 4).eval());
    w.set_provenance(srtc::io::make_provenance("0123456789abcdef", {{"alpha", "0.1"}}));
    w.commit();
  }
  const Result r = run("inspect " + h5);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("v2s  dense float32 (6, 4)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("@config_hash = 0123456789abcdef"), std::string::npos) << r.out;
  const Result j = run("inspect " + h5 + " --json");
  ASSERT_EQ(j.code, 0) << j.err;
  bool shape_found = false;  // the v2s dataset's shape, [6, 4]
  const srtc::testing::JsonValue doc = srtc::testing::parse_json(j.out);
  for (const auto& d : doc.at("datasets"))
    if (d.at("name") == "v2s") shape_found = d.at("shape") == srtc::testing::JsonValue::array({6, 4});
  EXPECT_TRUE(shape_found) << j.out;
  EXPECT_NE(j.out.find("\"option.alpha\": \"0.1\""), std::string::npos) << j.out;

  EXPECT_EQ(run("inspect " + (dir_ / "none.h5").string()).code, kExitIo);
  EXPECT_EQ(run("inspect " + file("t.txt", "text")).code, kExitIo);
}

TEST_F(CliConfig, TemplateForANewSystemLoadsBackAsTheDefaults) {
  const Result r = run("config --template");
  ASSERT_EQ(r.code, 0) << r.err;
  // Every section and every key, each key with a comment line (description, units, type) above it.
  const srtc::io::Config defaults{};
  const std::string resolved = srtc::io::to_yaml(defaults);
  std::istringstream lines(resolved);
  int n_keys = 0;
  for (std::string line; std::getline(lines, line);) {
    if (line.empty() || line[0] == '#') continue;
    const std::string key = line.substr(0, line.find(':') + 1);  // "  n_subapertures:"
    EXPECT_NE(r.out.find("\n" + key), std::string::npos) << key;
    ++n_keys;
  }
  EXPECT_GT(n_keys, 50);
  EXPECT_NE(r.out.find("  # Subapertures across"), std::string::npos) << "descriptions";
  EXPECT_NE(r.out.find("[m]"), std::string::npos) << "units";
  EXPECT_NE(r.out.find("(integer)"), std::string::npos) << "types";
  EXPECT_NE(r.out.find("config_hash " + srtc::io::config_hash(defaults)), std::string::npos);
  // Loaded back: the default configuration, the same hash.
  const std::string path = file("template.yaml", r.out);
  EXPECT_EQ(srtc::io::config_hash(srtc::io::load_config(path)), srtc::io::config_hash(defaults));
  const Result check = run("config " + path);
  ASSERT_EQ(check.code, 0) << check.err;
  EXPECT_NE(check.out.find("# config_hash: " + srtc::io::config_hash(defaults)), std::string::npos);
  // It cannot be mixed up with a CONFIG to resolve.
  EXPECT_EQ(run("config --template " + path).code, kExitConfig);
}

}  // namespace
