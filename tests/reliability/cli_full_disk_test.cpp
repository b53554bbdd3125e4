// Issue 11, acceptance: "A full-disk write (fault injection) of calibrate, cm, imat, validate and
// geometry leaves every previous file byte-identical and exits with a clear error, not a signal."
// Each subcommand first runs normally on a tiny system; then it runs again with
// SRTC_FAULT_INJECT=<stage> for every stage of a write: the exit code is kExitIo (5, not a
// signal), the message names the cause, every file of the earlier runs is byte-identical and no
// temporary file is left anywhere.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "testing/cli_runner.hpp"

namespace {

namespace fs = std::filesystem;

constexpr int kExitIo = 5;  // cli::kExitIo

std::string bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Tiny {
  fs::path dir;
  fs::path cfg;
  mutable std::string setup_log;
  mutable std::size_t n_run = 0;  // commands() run so far, in order

  Tiny() {
    dir = fs::temp_directory_path() / ("srtc_rel_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir / "dump");
    cfg = dir / "tiny.yaml";
    std::ofstream(cfg) << "name: tiny\nwfs:\n  n_subapertures: 16\n  pixels_per_subaperture: 2\n  n_threads: 1\n"
                       << "m4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\nreconstruction:\n  alpha: 0.1\n"
                       << "validation:\n  n_frames: 20\n  warmup_frames: 5\n";
  }
  /// Runs the commands up to and including name without fault (once); false on a failure.
  bool prepare(const std::string& name) const {
    const auto cmds = commands();
    for (std::size_t k = 0; k < n_run; ++k)
      if (cmds[k].first == name) return true;
    for (; n_run < cmds.size(); ++n_run) {
      if (n_run > 0 && cmds[n_run - 1].first == name) break;
      const auto& [n, args] = cmds[n_run];
      const int rc = run(args, "");
      // validate exits 6 when the tiny CM misses a threshold; its files are written all the same.
      if (rc != 0 && !(n == "validate" && rc == 6)) {
        setup_log += n + ": exit " + std::to_string(rc) + "\n" + output() + "\n";
        return false;
      }
    }
    return true;
  }
  ~Tiny() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }

  /// The commands in dependency order: calibrate, cm (HDF5 and FITS), imat, geometry, validate, analyze.
  std::vector<std::pair<std::string, std::string>> commands() const {
    const std::string c = cfg.string(), d = dir.string();
    return {
        {"calibrate", "calibrate " + c + " --out " + d + "/cal"},
        {"cm_h5", "cm " + c + " --calibration " + d + "/cal --rotation-deg 10 --out " + d + "/cm.h5"},
        {"cm_fits", "cm " + c + " --calibration " + d + "/cal --rotation-deg 10 --out " + d + "/cm.fits"},
        {"imat", "imat " + c + " --force --out " + d + "/imat"},
        {"geometry", "geometry " + c + " --out " + d + "/geo"},
        {"validate", "validate " + c + " --cm " + d + "/cm.h5 --calibration " + d + "/cal --out " + d +
                         "/val --dump-residuals " + d + "/dump/r.fits"},
        {"analyze", "analyze --phase " + d + "/dump/r.fits --pupil " + d + "/dump/r_pupil.fits --pixel-scale-m 1.25" +
                        " --json-out " + d + "/analyze.json"},
    };
  }
  std::string args_of(const std::string& name) const {
    for (const auto& [n, a] : commands())
      if (n == name) return a;
    return "";
  }
  int run(const std::string& args, const std::string& env) const {
    return srtc::testing::run_cli(SRTC_CLI, args, dir / "out.txt", env);
  }
  std::string output() const { return bytes(dir / "out.txt"); }

  /// Every file under dir except the log: relative path -> content.
  std::map<std::string, std::string> snapshot() const {
    std::map<std::string, std::string> s;
    for (const auto& e : fs::recursive_directory_iterator(dir))
      if (e.is_regular_file() && e.path().filename() != "out.txt") s[fs::relative(e.path(), dir).string()] = bytes(e.path());
    return s;
  }
};

const Tiny& tiny() {
  static const Tiny t;
  return t;
}

void expect_clean_failure(const std::string& name) {
  const Tiny& t = tiny();
  ASSERT_TRUE(t.prepare(name)) << t.setup_log;
  const auto before = t.snapshot();
  ASSERT_GE(before.size(), 2u);
  std::vector<std::string> stages = {"open", "write", "flush", "close", "fsync", "rename"};
  if (name == "analyze") stages.erase(stages.begin() + 2);  // JSON text: no library flush step
  for (const std::string& stage : stages) {
    SCOPED_TRACE(name + " with SRTC_FAULT_INJECT=" + stage);
    const int rc = t.run(t.args_of(name), "SRTC_FAULT_INJECT=" + stage + " ");
    const std::string out = t.output();
    EXPECT_EQ(rc, kExitIo) << out;  // -1 would be a signal
    EXPECT_NE(out.find("No space left on device"), std::string::npos) << out;
    EXPECT_NE(out.find("is unchanged"), std::string::npos) << out;
    const auto after = t.snapshot();
    for (const auto& [file, content] : after) {
      EXPECT_EQ(file.find(".tmp."), std::string::npos) << "temporary left behind: " << file;
      const auto it = before.find(file);
      if (it == before.end()) ADD_FAILURE() << "new file " << file;
      else EXPECT_TRUE(it->second == content) << file << " was changed";
    }
    EXPECT_EQ(after.size(), before.size());
  }
}

TEST(CliFullDisk, Calibrate) { expect_clean_failure("calibrate"); }
TEST(CliFullDisk, CmHdf5) { expect_clean_failure("cm_h5"); }
TEST(CliFullDisk, CmFits) { expect_clean_failure("cm_fits"); }
TEST(CliFullDisk, Imat) { expect_clean_failure("imat"); }
TEST(CliFullDisk, Geometry) { expect_clean_failure("geometry"); }
TEST(CliFullDisk, Validate) { expect_clean_failure("validate"); }
TEST(CliFullDisk, AnalyzeJson) { expect_clean_failure("analyze"); }

TEST(CliFullDisk, AWrongFaultSpecificationIsAClearError) {
  const Tiny& t = tiny();
  ASSERT_TRUE(t.prepare("cm_h5")) << t.setup_log;
  const int rc = t.run(t.args_of("cm_h5"), "SRTC_FAULT_INJECT=disk ");
  EXPECT_NE(rc, 0);
  EXPECT_NE(rc, -1);
  EXPECT_NE(t.output().find("SRTC_FAULT_INJECT"), std::string::npos) << t.output();
}

}  // namespace
