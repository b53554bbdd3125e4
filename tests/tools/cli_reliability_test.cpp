// Issue 11 regression tests of the CLI: bounded work (angle batches, Zernike counts, M4 layouts),
// batch names that cannot collide, number flags (finite, readable range errors), bad output
// folders (exit 5, not 70), the valid-subaperture set independent of the noise keys, CR-only
// configuration files, and `srtc pipeline` stages that die with their parent. On the tiny system
// of cli_cm_test (16 x 16 subapertures, 6 x 28 M4 actuators).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "srtc/io/fits.hpp"
#include "testing/cli_runner.hpp"

namespace {

namespace fs = std::filesystem;
using srtc::testing::read_text;

constexpr int kExitConfig = 3;  // tools/cli_common.hpp
constexpr int kExitIo = 5;

struct Result {
  int code = -1;
  std::string out, err;
};

const char* const kTinyYaml =
    "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
    "validation:\n  n_frames: 20\n  warmup_frames: 5\n";

struct Tiny {
  fs::path dir, cfg, cal;
  int setup_rc = -1;
  std::string setup_log;
  Tiny() {
    dir = fs::temp_directory_path() / ("srtc_cli_reliability_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    cfg = dir / "tiny.yaml";
    std::ofstream(cfg) << kTinyYaml;
    cal = dir / "calibration";
    const Result r = run("calibrate " + cfg.string() + " --out " + cal.string());
    setup_rc = r.code;
    setup_log = r.out + r.err;
  }
  ~Tiny() { fs::remove_all(dir); }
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
  fs::path file(const std::string& name, const std::string& text) const {
    const fs::path p = dir / name;
    std::ofstream(p) << text;
    return p;
  }
};

const Tiny& tiny() {
  static Tiny t;
  return t;
}

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

/// Seconds a run took.
template <class F>
double timed(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

TEST(CliReliability, SetUp) { ASSERT_EQ(tiny().setup_rc, 0) << tiny().setup_log; }

TEST(CliReliability, BatchNamesCarryTheDigitsOfTheStep) {
  // --rotation-deg 0:1:0.001 wrote 1001 CMs to 101 names (2 decimals): 900 overwritten.
  const fs::path out = tiny().dir / "fine";
  const Result r = tiny().run(tiny().cm_args("--rotation-deg 0:0.02:0.001 --out " + (out / "cm.h5").string()));
  ASSERT_EQ(r.code, 0) << r.err;
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(out)) names.insert(e.path().filename().string());
  EXPECT_EQ(names.size(), 21u);  // one file per angle
  EXPECT_TRUE(names.count("cm_rot0.013.h5")) << *names.begin();
  // Coarse steps keep their two-decimal names.
  const fs::path coarse = tiny().dir / "coarse";
  ASSERT_EQ(tiny().run(tiny().cm_args("--rotation-deg 10:10.5:0.25 --out " + (coarse / "cm.h5").string())).code, 0);
  EXPECT_TRUE(fs::exists(coarse / "cm_rot10.25.h5"));
  // A step no 9-decimal name tells apart is refused before anything is written.
  const fs::path tooFine = tiny().dir / "too_fine";
  const Result f = tiny().run(tiny().cm_args("--rotation-deg 0:1e-9:1e-10 --out " + (tooFine / "cm.h5").string()));
  EXPECT_EQ(f.code, kExitConfig) << f.err;
  EXPECT_TRUE(contains(f.err, "--rotation-deg 0:1e-9:1e-10")) << f.err;
  EXPECT_TRUE(contains(f.err, "file names")) << f.err;
  EXPECT_FALSE(fs::exists(tooFine));
}

TEST(CliReliability, AngleBatchesAreCountedBeforeTheyAreBuilt) {
  // 3.6e302 angles: refused at once (the batch was built angle by angle before being counted).
  Result r;
  const double s = timed([&] { r = tiny().run(tiny().cm_args("--rotation-deg 0:360:1e-300 --out " + (tiny().dir / "x.h5").string())); });
  EXPECT_EQ(r.code, kExitConfig) << r.err;
  EXPECT_TRUE(contains(r.err, "3.6e+302 angles")) << r.err;
  EXPECT_LT(s, 30.0);
  const Result inf = tiny().run(tiny().cm_args("--rotation-deg 0:inf:1 --out " + (tiny().dir / "x.h5").string()));
  EXPECT_EQ(inf.code, kExitConfig) << inf.err;
  EXPECT_TRUE(contains(inf.err, "--rotation-deg")) << inf.err;
}

TEST(CliReliability, NumberFlagsAreFiniteAndTheirErrorsReadable) {
  const std::string cm = (tiny().dir / "n.h5").string();
  // --shift-x-m nan was written into a CM.
  for (const std::string flag : {"--shift-x-m", "--shift-y-m", "--magnification", "--rotation-misreg-deg"})
    for (const std::string v : {"nan", "inf", "-inf"}) {
      const Result r = tiny().run(tiny().cm_args("--rotation-deg 1 " + flag + " " + v + " --out " + cm));
      EXPECT_EQ(r.code, kExitConfig) << flag << " " << v << ": " << r.err;
      EXPECT_TRUE(contains(r.err, flag)) << r.err;
      EXPECT_FALSE(fs::exists(cm));
    }
  // A range error printed DBL_MAX with its 309 digits.
  const Result a = tiny().run("analyze --phase x.fits --pupil y.fits --pixel-scale-m -1e308");
  EXPECT_EQ(a.code, kExitConfig) << a.err;
  EXPECT_TRUE(contains(a.err, "--pixel-scale-m: expected a number > 0, got -1e+308")) << a.err;
  EXPECT_LT(a.err.size(), 200u) << a.err;
  const Result n = tiny().run("analyze --phase x.fits --pupil y.fits --pixel-scale-m nan");
  EXPECT_EQ(n.code, kExitConfig) << n.err;
  EXPECT_TRUE(contains(n.err, "--pixel-scale-m: expected a finite number")) << n.err;
  // A NaN angle names its flag (it reached the pupil as "an all-zero map").
  for (const auto& args : {"validate " + tiny().cfg.string() + " --cm " + cm + " --rotation-deg nan",
                                  tiny().cm_args("--rotation-deg nan --out " + cm),
                                  "pipeline " + tiny().cfg.string() + " --rotation-deg nan --out " + cm}) {
    const Result g = tiny().run(args);
    EXPECT_EQ(g.code, kExitConfig) << args << ": " << g.err;
    EXPECT_TRUE(contains(g.err, "--rotation-deg")) << g.err;
    EXPECT_FALSE(contains(g.err, "all-zero")) << g.err;
  }
}

TEST(CliReliability, ZernikeCountIsBoundedByThePupil) {
  // A 16 x 16 pupil with 100 transmitting pixels, and a 2-frame cube.
  const fs::path pupil = tiny().dir / "zpupil.fits", cube = tiny().dir / "zcube.fits";
  Eigen::MatrixXd p = Eigen::MatrixXd::Zero(16, 16);
  p.block(3, 3, 10, 10).setOnes();
  srtc::io::write_fits_image(pupil.string(), p);
  std::vector<Eigen::ArrayXXd> frames(2, Eigen::ArrayXXd::Zero(16, 16));
  frames[1](5, 5) = 10.0;
  srtc::io::write_fits_cube(cube.string(), frames);
  const std::string base = "analyze --phase " + cube.string() + " --pupil " + pupil.string() + " --pixel-scale-m 0.5 --psf-size 32";
  Result r;
  const double s = timed([&] { r = tiny().run(base + " --n-zernike 100000"); });
  EXPECT_EQ(r.code, kExitConfig) << r.err;
  EXPECT_TRUE(contains(r.err, "--n-zernike")) << r.err;
  EXPECT_TRUE(contains(r.err, "100 transmitting pixels")) << r.err;
  EXPECT_LT(s, 30.0);
  EXPECT_EQ(tiny().run(base + " --n-zernike 101").code, kExitConfig);
  const Result ok = tiny().run(base + " --n-zernike 21");
  EXPECT_EQ(ok.code, 0) << ok.err;
}

TEST(CliReliability, HugeOrTinyM4PitchIsRefusedBySrtcConfig) {
  // srtc geometry never returned for these; now srtc config refuses them.
  for (const std::string v : {"1e308", "1e-300", ".inf"}) {
    const fs::path cfg = tiny().file("pitch.yaml", "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: " + v +
                                                      "\n  actuators_per_petal: 28\n");
    Result r;
    const double s = timed([&] { r = tiny().run("config " + cfg.string()); });
    EXPECT_EQ(r.code, kExitConfig) << v << ": " << r.err;
    EXPECT_TRUE(contains(r.err, "m4.pitch_m")) << r.err;
    const double g = timed([&] { r = tiny().run("geometry " + cfg.string() + " --out " + (tiny().dir / "g").string()); });
    EXPECT_EQ(r.code, kExitConfig) << v << ": " << r.err;
    EXPECT_LT(s + g, 30.0);
  }
}

TEST(CliReliability, ValidSetDoesNotDependOnTheNoiseKeys) {
  // An infinite frame rate or a star with no light made all 256 grid subapertures valid (exit 0);
  // now they are refused, and a faint star or a fast loop leaves the set of the default.
  const auto valid_line = [](const std::string& out) {
    const auto pos = out.find(" valid in the PWFS model");
    return pos == std::string::npos ? std::string() : out.substr(out.rfind(';', pos) + 1, pos - out.rfind(';', pos));
  };
  const fs::path g = tiny().dir / "vg";
  const Result base = tiny().run("geometry " + tiny().cfg.string() + " --out " + g.string());
  ASSERT_EQ(base.code, 0) << base.err;
  const std::string expected = valid_line(base.out);
  ASSERT_FALSE(expected.empty()) << base.out;
  for (const std::string noise : {"  frame_rate_hz: .inf\n", "  noise:\n    throughput: 0\n"}) {
    const fs::path cfg = tiny().file("noise.yaml", "name: tiny\nwfs:\n  n_subapertures: 16\n" + noise +
                                                       "m4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n");
    const Result r = tiny().run("geometry " + cfg.string() + " --out " + g.string());
    EXPECT_EQ(r.code, kExitConfig) << noise << r.out << r.err;
  }
  for (const std::string noise : {"  frame_rate_hz: 1e6\n", "  noise:\n    magnitude: 45\n", "  noise:\n    magnitude: -20\n"}) {
    const fs::path cfg = tiny().file("noise.yaml", "name: tiny\nwfs:\n  n_subapertures: 16\n" + noise +
                                                       "m4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n");
    const Result r = tiny().run("geometry " + cfg.string() + " --out " + g.string());
    ASSERT_EQ(r.code, 0) << noise << r.err;
    EXPECT_EQ(valid_line(r.out), expected) << noise << r.out;
  }
}

TEST(CliReliability, CrOnlyConfigurationIsReadLineByLine) {
  // Starting with a comment, a CR-only file was one comment line: the default full METIS (90 x 90).
  const fs::path cfg = tiny().file("cr.yaml", "# tiny, classic Mac line ends\rname: tiny\rwfs:\r  n_subapertures: 16\r"
                                              "m4:\r  pitch_m: 2.8125\r  actuators_per_petal: 28\r");
  const Result r = tiny().run("config " + cfg.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "n_subapertures: 16")) << r.out;
  EXPECT_TRUE(contains(r.out, "name: \"tiny\"")) << r.out;
}

TEST(CliReliability, BadOutputFoldersAreIoErrors) {
  // A file where a folder is expected, and a folder where a file is expected: exit 5 naming the
  // path, not 70 ("internal error").
  const fs::path file = tiny().file("a_file", "x");
  const fs::path dir_h5 = tiny().dir / "a_dir.h5";
  fs::create_directories(dir_h5);
  const std::string cfg = tiny().cfg.string(), cal = tiny().cal.string(), f = file.string();
  const std::vector<std::string> runs = {
      "geometry " + cfg + " --out " + f,
      "geometry " + cfg + " --out " + f + "/sub",
      "calibrate " + cfg + " --out " + f,
      "imat " + cfg + " --out " + f + "/im.h5",
      tiny().cm_args("--rotation-deg 1 --out " + f + "/cm.h5"),
      tiny().cm_args("--rotation-deg 1 --out " + dir_h5.string()),
      "pipeline " + cfg + " --out " + f,
  };
  for (const auto& args : runs) {
    const Result r = tiny().run(args);
    EXPECT_EQ(r.code, kExitIo) << args << ": " << r.err;
    EXPECT_FALSE(contains(r.err, "internal error")) << args << ": " << r.err;
    EXPECT_TRUE(contains(r.err, "a_file") || contains(r.err, "a_dir.h5")) << args << ": " << r.err;
  }
}

/// State letter of a process ('Z' zombie, 'R', 'S', ...), or 0 when it is gone.
char process_state(pid_t pid) {
  const std::string stat = read_text("/proc/" + std::to_string(pid) + "/stat");
  const auto close = stat.rfind(')');
  return close == std::string::npos || close + 2 >= stat.size() ? 0 : stat[close + 2];
}

/// Live (not zombie) processes whose command line mentions text.
std::vector<pid_t> live_processes_with(const std::string& text) {
  std::vector<pid_t> out;
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::string cmd = read_text(e.path() / "cmdline");
    for (char& c : cmd) c = c == '\0' ? ' ' : c;
    const pid_t pid = static_cast<pid_t>(std::stol(name));
    if (contains(cmd, text) && pid != ::getpid()) {
      const char state = process_state(pid);
      if (state != 0 && state != 'Z') out.push_back(pid);
    }
  }
  return out;
}

TEST(CliReliability, PipelineStagesDieWithThePipeline) {
  // kill -9 of `srtc pipeline` left its running stage alive and writing.
  const fs::path out = tiny().dir / "pipe_out_dir";
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string log = (tiny().dir / "pipe.log").string();
    if (!freopen(log.c_str(), "w", stdout) || !freopen(log.c_str(), "a", stderr)) _exit(99);
    execl(SRTC_CLI, SRTC_CLI, "pipeline", tiny().cfg.c_str(), "--out", out.c_str(), static_cast<char*>(nullptr));
    _exit(98);
  }
  // Wait for a stage process: a child of the pipeline (its command line names the output folder).
  bool seen = false;
  for (int i = 0; i < 1000 && !seen; ++i) {
    for (const pid_t p : live_processes_with(out.string())) seen = seen || p != pid;
    if (!seen) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_TRUE(seen) << "no stage process seen";
  ASSERT_EQ(::kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  // Every stage is gone (or a zombie waiting for init) within a second.
  std::vector<pid_t> left = live_processes_with(out.string());
  for (int i = 0; i < 100 && !left.empty(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    left = live_processes_with(out.string());
  }
  EXPECT_TRUE(left.empty()) << left.size() << " stage process(es) still running after the pipeline was killed";
  for (const pid_t p : left) ::kill(p, SIGKILL);
}

}  // namespace
