// `srtc --json pipeline` on the tiny system (16 x 16 subapertures, 20 validation frames; about
// 4 s): stdout is one JSON document, the pipeline's report; the stages' own text is on stderr.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "testing/cli_runner.hpp"
#include "testing/json_parse.hpp"

namespace {
namespace fs = std::filesystem;
using srtc::testing::JsonValue;
using srtc::testing::read_text;

TEST(CliPipeline, JsonIsOneParseableDocument) {
  const fs::path dir = fs::temp_directory_path() / ("srtc_cli_pipeline_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path cfg = dir / "tiny.yaml";
  // Thresholds at zero: the tiny system is not a good AO system, the point here is the output.
  std::ofstream(cfg) << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
                     << "validation:\n  n_frames: 20\n  warmup_frames: 5\n  thresholds:\n    min_strehl: 0\n    max_petal_piston_nm: 0\n";
  const fs::path out = dir / "stdout.json", err = dir / "stderr.txt";
  const std::string cmd = std::string(SRTC_CLI) + " --json pipeline " + cfg.string() + " --out " + (dir / "m").string() +
                          " >" + out.string() + " 2>" + err.string();
  const int status = std::system(cmd.c_str());
  const std::string text = read_text(out), log = read_text(err);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << log;
  JsonValue doc;
  try {
    doc = srtc::testing::parse_json(text);
  } catch (const std::exception& e) {
    FAIL() << e.what() << "\nstdout:\n" << text;
  }
  ASSERT_TRUE(doc.is_object());
  ASSERT_TRUE(doc.contains("ok"));
  EXPECT_TRUE(doc.at("ok").get<bool>()) << text;
  ASSERT_TRUE(doc.contains("stages"));
  EXPECT_EQ(doc.at("stages").size(), 6u) << "geometry, imat, calibrate, cm, cm-h5, validate";
  for (const auto& s : doc.at("stages")) EXPECT_EQ(s.at("exit_code").get<int>(), 0) << s.at("stage").get<std::string>();
  ASSERT_TRUE(doc.contains("cm_h5"));
  EXPECT_TRUE(fs::exists(doc.at("cm_h5").get<std::string>()));
  // The stages' human text went to stderr.
  EXPECT_NE(log.find("== srtc pipeline: validate"), std::string::npos) << log;
  EXPECT_NE(log.find("PASSED: summary in "), std::string::npos) << log;
  EXPECT_EQ(text.find("PASSED"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
