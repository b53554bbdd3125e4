// `srtc pipeline CONFIG --out DIR`: the main job of tools/run.sh. Runs every stage of the CM
// factory on one configuration, each stage as its own `srtc <stage>` process (so each stage's
// caching, progress, errors and exit codes are exactly those of the subcommand):
//   1. geometry   report + maps             DIR/<name>-<hash>/geometry/
//   2. imat       synthetic IM (cached)     DIR/<name>-<hash>/imat-<hash>.h5
//   3. calibrate  everything angle-free     DIR/<name>-<hash>/calibration/
//   4. cm         CM at the pupil angle     DIR/<name>-<hash>/cm/
//   5. validate   closed-loop summary sheet DIR/<name>-<hash>/validation/
// The first failing stage stops the pipeline and its exit code is returned. With --json the stages'
// own text goes to stderr, so that stdout holds one JSON document: the pipeline's report.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"

namespace {

struct PipelineArgs {
  std::string config_path;
  std::string out_dir = "matrices";
  int frames = 0;  // 0: the configuration's validation.n_frames
  double rotation_deg = 0.0;
  bool skip_validation = false;
  std::vector<std::string> stages_only;
};

std::string angle_tag(double deg) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(2);
  os << deg;
  return os.str();
}

int run_pipeline(const PipelineArgs& args, const srtc::cli::GlobalOptions& global) {
  namespace fs = std::filesystem;
  // Validate the configuration before anything is written.
  const srtc::io::Config config = srtc::io::load_config(args.config_path);
  const std::string hash = srtc::io::config_hash(config);
  const fs::path root = fs::path(args.out_dir) / (config.name + "-" + hash);
  fs::create_directories(root);
  const std::string cm_base = (root / "cm" / ("s2m_rot" + angle_tag(args.rotation_deg))).string();

  struct Stage {
    std::string name;
    std::vector<std::string> argv;
  };
  std::vector<std::string> common;
  if (global.progress) common.push_back("--progress");
  // An angle-table calibration computes its own IMs (one per entry, resumable): no imat stage.
  const bool table = config.calibration.pupil == srtc::calibration::CalibrationPupil::kTable;
  std::vector<Stage> stages = {
      {"geometry", {"geometry", args.config_path, "--out", (root / "geometry").string()}},
      {"imat", {"imat", args.config_path, "--out", root.string()}},
      {"calibrate", {"calibrate", args.config_path, "--out", (root / "calibration").string(), "--imat-cache", root.string()}},
      {"cm", {"cm", args.config_path, "--calibration", (root / "calibration").string(), "--rotation-deg",
              angle_tag(args.rotation_deg), "--out", cm_base + ".fits"}},
      {"cm-h5", {"cm", args.config_path, "--calibration", (root / "calibration").string(), "--rotation-deg",
                 angle_tag(args.rotation_deg), "--out", cm_base + ".h5"}},
  };
  if (!args.skip_validation) {
    Stage v{"validate", {"validate", args.config_path, "--cm", cm_base + ".h5", "--calibration",
                         (root / "calibration").string(), "--rotation-deg", angle_tag(args.rotation_deg),
                         "--out", (root / "validation").string()}};
    if (args.frames > 0) {
      v.argv.push_back("--frames");
      v.argv.push_back(std::to_string(args.frames));
    }
    stages.push_back(v);
  }
  if (table) {
    stages.erase(stages.begin() + 1);  // imat
    stages[1].argv.resize(4);          // calibrate CONFIG --out DIR (no --imat-cache)
  }
  fs::create_directories(root / "cm");

  srtc::io::Json report = srtc::io::Json::object();
  report["config"] = args.config_path;
  report["config_hash"] = hash;
  report["output"] = root.string();
  report["rotation_deg"] = args.rotation_deg;
  report["cm_fits"] = cm_base + ".fits";
  report["cm_h5"] = cm_base + ".h5";
  if (!args.skip_validation) report["validation"] = (root / "validation").string();
  srtc::io::Json stage_reports = srtc::io::Json::array();
  srtc::Timer total;
  for (auto& stage : stages) {
    if (!args.stages_only.empty() &&
        std::find(args.stages_only.begin(), args.stages_only.end(), stage.name) == args.stages_only.end())
      continue;
    std::vector<std::string> argv = common;
    argv.insert(argv.end(), stage.argv.begin(), stage.argv.end());
    std::fprintf(stderr, "== srtc pipeline: %s\n", stage.name.c_str());
    std::fflush(stdout);
    srtc::Timer t;
    std::fflush(stderr);
    // With --json the stage's own text goes to stderr: stdout holds the pipeline's one document.
    srtc::cli::StageIo io;
    io.stdout_to_stderr = global.json;
    const int rc = srtc::cli::run_self(argv, io, "pipeline");
    stage_reports.push_back(srtc::io::Json{{"stage", stage.name}, {"exit_code", rc}, {"wall_time_s", t.elapsed_s()}});
    if (rc != 0) {
      std::fprintf(stderr, "srtc pipeline: stage '%s' failed with exit code %d\n", stage.name.c_str(), rc);
      report["stages"] = stage_reports;
      report["ok"] = false;
      if (global.json) std::cout << srtc::io::json_text(report, 2) << "\n";
      return rc;
    }
  }
  report["stages"] = stage_reports;
  report["ok"] = true;
  report["wall_time_s"] = total.elapsed_s();
  if (global.json)
    std::cout << srtc::io::json_text(report, 2) << "\n";
  else
    std::cout << "srtc pipeline: all stages done in " << total.elapsed_s() << " s; results in " << root.string()
              << "\n";
  return 0;
}

srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto args = std::make_shared<PipelineArgs>();
  auto* cmd = app.add_subcommand("pipeline",
                                 "Run the whole CM factory on a configuration: geometry, IM, calibration, CM, validation");
  cmd->add_option("config", args->config_path, "Configuration file (YAML)")->required();
  cmd->add_option("--out", args->out_dir, "Output folder (results go into <out>/<name>-<config hash>/)");
  cmd->add_option("--frames", args->frames, "Frames of the closed-loop validation (default: the configuration's validation.n_frames)")
      ->default_str("validation.n_frames");
  cmd->add_option("--rotation-deg", args->rotation_deg, "Pupil rotation of the CM and of its validation [deg], within [-360, 360]");
  cmd->add_flag("--skip-validation", args->skip_validation, "Stop after the CM");
  cmd->add_option("--only", args->stages_only, "Run only these stages (geometry, imat, calibrate, cm, cm-h5, validate)")
      ->check(CLI::IsMember({"geometry", "imat", "calibrate", "cm", "cm-h5", "validate"}));
  cmd->callback([args, &global] { srtc::cli::run_guarded(global, [&] { return run_pipeline(*args, global); }); });
});

}  // namespace
