// `srtc sweep` end to end on the tiny system of cli_common_test (16 x 16 subapertures, 20 frames):
// one calibration and one CM for all cases (the varied key is not part of the calibration hash),
// the table's rows equal the cases' own summary.json, a failed case is a row, a second run resumes,
// and 2 MPI ranks give the serial table case by case.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "srtc/io/sweep.hpp"
#include "testing/cli_runner.hpp"
#include "testing/json_parse.hpp"

namespace {
namespace fs = std::filesystem;
using srtc::testing::read_text;
using srtc::testing::run_cli;

struct TinySweep {
  fs::path dir, sweep, log;
  int rc = -1;
  TinySweep() {
    dir = fs::temp_directory_path() / ("srtc_cli_sweep_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    std::ofstream(dir / "tiny.yaml") << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n"
                                     << "  actuators_per_petal: 28\nvalidation:\n  n_frames: 20\n  warmup_frames: 5\n"
                                     << "  use_config_misregistration: false\n";
    sweep = dir / "rot.yaml";
    std::ofstream(sweep) << "base: tiny.yaml\nvary:\n  - {key: validation.m4_misregistration.rotation_deg, "
                         << "values: [0, 3], unit: deg}\nrepetitions: 2\n";
    log = dir / "log.txt";
    rc = run("sweep " + sweep.string() + " --out " + (dir / "serial").string());
  }
  ~TinySweep() { fs::remove_all(dir); }
  /// FFTW_ESTIMATE plans (README, "Bit-reproducible runs"): the same case gives the same loop, bit
  /// for bit, in a rerun and on another rank; with FFTW_MEASURE they drift apart at 1e-3.
  int run(const std::string& args, const std::string& prefix = "") const {
    return run_cli(SRTC_CLI, args, log, "SRTC_FFT_PLANNING=estimate " + prefix);
  }
  std::string output() const { return read_text(log); }
};
const TinySweep& tiny() {
  static TinySweep t;
  return t;
}

std::vector<std::vector<std::string>> csv_rows(const fs::path& path) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(read_text(path));
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> cells;
    std::stringstream l(line);
    for (std::string c; std::getline(l, c, ',');) cells.push_back(c);
    rows.push_back(cells);
  }
  return rows;
}

int column(const std::vector<std::string>& header, const std::string& name) {
  for (std::size_t i = 0; i < header.size(); ++i)
    if (header[i] == name) return static_cast<int>(i);
  return -1;
}

TEST(CliSweep, OneCalibrationAndOneCmServeEveryCaseAndTheTableIsTheirSummaries) {
  const TinySweep& t = tiny();
  ASSERT_EQ(t.rc, 0) << t.output();
  const fs::path out = t.dir / "serial";
  int n_cal = 0, n_cm = 0;
  for (const auto& e : fs::directory_iterator(out / "cache")) {
    const std::string n = e.path().filename().string();
    n_cal += e.is_directory() && n.rfind("cal-", 0) == 0;
    n_cm += n.rfind("cm-", 0) == 0 && e.path().extension() == ".h5";
  }
  EXPECT_EQ(n_cal, 1);
  EXPECT_EQ(n_cm, 1);
  EXPECT_TRUE(fs::exists(out / "sweep.json"));
  EXPECT_TRUE(fs::exists(out / "sweep.png"));
  const auto rows = csv_rows(out / "sweep.csv");
  ASSERT_EQ(rows.size(), 5u) << read_text(out / "sweep.csv");
  const auto& h = rows[0];
  const int status = column(h, "status"), strehl = column(h, "strehl_peak"), seed = column(h, "atmosphere_seed");
  ASSERT_GE(status, 0);
  ASSERT_GE(strehl, 0);
  for (std::size_t r = 1; r < rows.size(); ++r) {
    EXPECT_TRUE(rows[r][status] == "passed" || rows[r][status] == "failed_thresholds") << rows[r][status];
    // The row is the case's own sheet.
    const auto k = srtc::io::read_case_kpps((out / "cases" / rows[r][0] / "validation" / "summary.json").string());
    EXPECT_NEAR(std::stod(rows[r][strehl]), k.at("strehl_peak"), 1e-9 * k.at("strehl_peak"));
  }
  EXPECT_EQ(std::stoi(rows[2][seed]), std::stoi(rows[1][seed]) + 1) << "repetition 1: seed + 1";
  EXPECT_NE(rows[1][strehl], rows[2][strehl]) << "another seed, another loop";
  EXPECT_NE(rows[1][strehl], rows[3][strehl]) << "a 3 deg mis-rotated M4 is another loop";
  EXPECT_NE(t.output().find("ETA"), std::string::npos) << t.output();
}

TEST(CliSweep, ASecondRunResumesAndRerunsOnlyTheMissingCase) {
  const TinySweep& t = tiny();
  ASSERT_EQ(t.rc, 0) << t.output();
  const fs::path out = t.dir / "serial";
  const std::string before = read_text(out / "sweep.csv");
  const auto stamp = fs::last_write_time(out / "cases" / "case-0000" / "result.json");
  fs::remove(out / "cases" / "case-0003" / "result.json");
  ASSERT_EQ(t.run("sweep " + t.sweep.string() + " --out " + out.string()), 0) << t.output();
  EXPECT_NE(t.output().find("3 cases already done"), std::string::npos) << t.output();
  EXPECT_NE(t.output().find("case-0003"), std::string::npos) << t.output();
  EXPECT_EQ(fs::last_write_time(out / "cases" / "case-0000" / "result.json"), stamp);
  // Same KPPs (the wall time of the rerun case differs).
  const auto a = csv_rows(out / "sweep.csv");
  std::istringstream in(before);
  const int wall = column(a[0], "wall_time_s");
  std::size_t r = 0;
  for (std::string line; std::getline(in, line); ++r) {
    std::vector<std::string> cells;
    std::stringstream l(line);
    for (std::string c; std::getline(l, c, ',');) cells.push_back(c);
    ASSERT_LT(r, a.size());
    for (std::size_t c = 0; c < cells.size(); ++c) {
      if (static_cast<int>(c) == wall) continue;
      EXPECT_EQ(cells[c], a[r][c]) << "row " << r << " column " << a[0][c];
    }
  }
}

TEST(CliSweep, JsonIsOneDocumentOnStdout) {
  const TinySweep& t = tiny();
  ASSERT_EQ(t.rc, 0) << t.output();
  // Every case is done: this run only writes the table (the stages' text would go to their logs).
  const fs::path out = t.dir / "json_out.txt", err = t.dir / "json_err.txt";
  const std::string cmd = "SRTC_FFT_PLANNING=estimate " + std::string(SRTC_CLI) + " --json sweep " + t.sweep.string() +
                          " --out " + (t.dir / "serial").string() + " > " + out.string() + " 2> " + err.string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text(err);
  const auto doc = srtc::testing::parse_json(read_text(out));
  ASSERT_TRUE(doc.contains("ok")) << read_text(out);
  EXPECT_TRUE(doc.at("ok").get<bool>());
  EXPECT_EQ(doc.at("cases").get<int>(), 4);
  EXPECT_NE(read_text(err).find("already done"), std::string::npos) << "progress on stderr";
}

TEST(CliSweep, AFailedCaseIsARowAndBadKeysAreRefused) {
  const TinySweep& t = tiny();
  const fs::path s = t.dir / "ncpa.yaml";
  std::ofstream(s) << "base: tiny.yaml\nvary:\n  - {key: validation.ncpa_fits, values: [\"\", "
                   << (t.dir / "no-such-map.fits").string() << "]}\n";
  ASSERT_EQ(t.run("sweep " + s.string() + " --out " + (t.dir / "ncpa").string()), 0) << t.output();
  const auto rows = csv_rows(t.dir / "ncpa" / "sweep.csv");
  ASSERT_EQ(rows.size(), 3u);
  const int status = column(rows[0], "status");
  EXPECT_NE(rows[1][status], "error");
  EXPECT_EQ(rows[2][status], "error") << read_text(t.dir / "ncpa" / "sweep.csv");
  const fs::path bad = t.dir / "bad.yaml";
  std::ofstream(bad) << "base: tiny.yaml\nvary:\n  - {key: validation.rotaton_deg, values: [0]}\n";
  EXPECT_EQ(t.run("sweep " + bad.string() + " --out " + (t.dir / "bad").string()), 3);
  EXPECT_NE(t.output().find("did you mean validation.rotation_deg"), std::string::npos) << t.output();
  EXPECT_FALSE(fs::exists(t.dir / "bad" / "cases"));
}

TEST(CliSweep, LinkedKeysReachEachCasesLoop) {
  // The magnitude schedule end to end: the frame rate and the HO gain linked to the magnitude are
  // in each case's configuration and in its loop (the summary's frame period), and in the table.
  const TinySweep& t = tiny();
  const fs::path s = t.dir / "mag.yaml";
  std::ofstream(s) << "base: tiny.yaml\nvary:\n  - {key: wfs.noise.magnitude, values: [4.5, 13], unit: mag,\n"
                   << "     with: {wfs.frame_rate_hz: [1000, 200], controller.ho_gain_i: [0.45, 0.3]}}\n";
  ASSERT_EQ(t.run("sweep " + s.string() + " --out " + (t.dir / "mag").string()), 0) << t.output();
  const auto rows = csv_rows(t.dir / "mag" / "sweep.csv");
  ASSERT_EQ(rows.size(), 3u) << "linked keys add no cases";
  const int rate = column(rows[0], "wfs.frame_rate_hz"), gain = column(rows[0], "controller.ho_gain_i");
  ASSERT_GE(rate, 0);
  ASSERT_GE(gain, 0);
  const double rates[] = {1000, 200}, gains[] = {0.45, 0.3};
  for (int r = 1; r <= 2; ++r) {
    EXPECT_DOUBLE_EQ(std::stod(rows[r][rate]), rates[r - 1]);
    EXPECT_DOUBLE_EQ(std::stod(rows[r][gain]), gains[r - 1]);
    const fs::path c = t.dir / "mag" / "cases" / rows[r][0];
    const srtc::io::Config config = srtc::io::load_config((c / "config.yaml").string());
    EXPECT_DOUBLE_EQ(config.wfs.frame_rate_hz, rates[r - 1]);
    EXPECT_DOUBLE_EQ(config.controller.ho_gain_i, gains[r - 1]);
    const auto summary = srtc::testing::parse_json(read_text(c / "validation" / "summary.json"));
    EXPECT_DOUBLE_EQ(summary.at("frame_period_s").get<double>(), 1.0 / rates[r - 1]) << "the loop ran at the linked rate";
  }
}

TEST(CliSweep, TwoMpiRanksGiveTheSerialTable) {
  const TinySweep& t = tiny();
  ASSERT_EQ(t.rc, 0) << t.output();
  if (std::system("command -v mpirun > /dev/null 2>&1") != 0) GTEST_SKIP() << "mpirun not installed";
  if (t.run("info") != 0 || t.output().find("MPI: yes") == std::string::npos) GTEST_SKIP() << "srtc built without MPI";
#if defined(__SANITIZE_ADDRESS__)
  const std::string no_leaks = "ASAN_OPTIONS=${ASAN_OPTIONS}:detect_leaks=0 ";  // see cli_table_test
#else
  const std::string no_leaks;
#endif
  const fs::path mpi = t.dir / "mpi";
  ASSERT_EQ(t.run("sweep " + t.sweep.string() + " --out " + mpi.string(),
                  no_leaks + "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun --oversubscribe --bind-to none -np 2 "),
            0)
      << t.output();
  EXPECT_NE(t.output().find("rank 1 of 2"), std::string::npos) << t.output();
  const auto a = csv_rows(t.dir / "serial" / "sweep.csv"), b = csv_rows(mpi / "sweep.csv");
  ASSERT_EQ(a.size(), b.size());
  const int wall = column(a[0], "wall_time_s"), detail = column(a[0], "detail");
  for (std::size_t r = 0; r < a.size(); ++r) {
    ASSERT_EQ(a[r].size(), b[r].size()) << r;
    for (std::size_t c = 0; c < a[r].size(); ++c) {
      if (static_cast<int>(c) == wall || static_cast<int>(c) == detail) continue;
      // The same loops, bit for bit: FFTW_ESTIMATE plans and the same thread count (measured:
      // with Open MPI's default binding of each rank to one core, the stages run single-threaded
      // and the Strehl differs at 4e-3 relative, as a serial `taskset -c 0` run does).
      EXPECT_EQ(a[r][c], b[r][c]) << "row " << r << " column " << a[0][c];
    }
  }
}

}  // namespace
