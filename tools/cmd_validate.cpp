// `srtc validate CONFIG --cm FILE [--calibration DIR] [--initial-cm FILE] [--frames N]
//  [--rotation-deg R] [--out DIR] [--dump-residuals FILE]`: closes the loop in simulation with a
// CM and writes the summary sheet (summary.txt, summary.json, PNG plots) into DIR. Exits with
// kExitValidationFailed (6) when the CM fails validation.thresholds, so it can gate an upload.
// The loop is set up by the library (pipeline::load_loop_cm, pipeline::make_loop_inputs); this
// file maps the flags, checks the inputs' provenance and writes the sheet.
#include <algorithm>
#include <cmath>
#include <limits>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/summary.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/pipeline/loop_inputs.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/validation.hpp"

namespace {

namespace fs = std::filesystem;


struct ValidateArgs {
  std::string config_path, cm_path, calibration_dir, initial_cm_path, out_dir = "validation", dump_path;
  int frames = 0;
  int seeds = 0;  ///< 0: validation.n_seeds.
  std::optional<double> rotation_deg;
  bool force_foreign = false;  ///< Validate inputs of another configuration (the sheet says so).
};

int run_validate(const ValidateArgs& args, const srtc::cli::GlobalOptions& global) {
  using namespace srtc;
  // Inputs first, each named by its option: a missing file is an IoError (exit 5) as everywhere.
  cli::require_input("CONFIG", args.config_path);
  cli::require_cm_file("--cm", args.cm_path);
  if (!args.initial_cm_path.empty()) cli::require_cm_file("--initial-cm", args.initial_cm_path);
  if (!args.calibration_dir.empty()) cli::require_input("--calibration", args.calibration_dir, true);
  io::Config config = io::load_config(args.config_path);
  sim::SimOptions& opts = config.validation;
  if (args.seeds > 0) opts.n_seeds = args.seeds;
  if (opts.n_seeds > 1 && !args.dump_path.empty())
    throw ConfigError(expected_got("--dump-residuals", "a single-seed validation", std::to_string(opts.n_seeds) + " seeds",
                                   "dump the residuals of one seed (--seeds 1)"));
  if (args.frames > 0) {
    opts.n_frames = args.frames;
    // Keep the configured warm-up unless it would leave fewer than 3/4 of the frames to measure.
    opts.warmup_frames = std::min(opts.warmup_frames, args.frames / 4);
  }
  {
    Problems p;
    opts.validate(p, "validation");
    p.throw_if_any(args.config_path);
  }

  const pipeline::LoopCm cm = pipeline::load_loop_cm(args.cm_path, args.calibration_dir);
  // Provenance: the CM, the initial CM and the calibration must all come from this
  // configuration's calibration (io::calibration_hash), unless --force-foreign.
  const std::string expected_hash = io::calibration_hash(config);
  std::vector<std::string> foreign;
  cli::check_input_provenance("--cm " + args.cm_path, expected_hash, cm.calibration_hash, args.force_foreign, &foreign);
  if (!args.calibration_dir.empty()) {
    const std::string cal_file = (fs::path(args.calibration_dir) / io::kCalibrationFile).string();
    if (fs::exists(cal_file))
      cli::check_input_provenance("--calibration " + args.calibration_dir, expected_hash,
                                  io::stored_section_hash(io::Hdf5Reader(cal_file), "calibration_hash"), args.force_foreign,
                                  &foreign);
  }
  pipeline::LoopOptions loop_options;
  loop_options.rotation_deg = args.rotation_deg;
  if (!args.initial_cm_path.empty()) {
    const pipeline::LoopCm initial = pipeline::load_loop_cm(args.initial_cm_path, args.calibration_dir);
    cli::check_input_provenance("--initial-cm " + args.initial_cm_path, expected_hash, initial.calibration_hash,
                                args.force_foreign, &foreign);
    if (initial.s2m.rows() != cm.s2m.rows() || initial.s2m.cols() != cm.s2m.cols())
      throw IoError(expected_got("--initial-cm " + args.initial_cm_path,
                                 "the shape of --cm, " + std::to_string(cm.s2m.rows()) + " x " + std::to_string(cm.s2m.cols()),
                                 std::to_string(initial.s2m.rows()) + " x " + std::to_string(initial.s2m.cols())));
    loop_options.s2m_initial = initial.s2m;
  }
  const pipeline::LoopSetup setup = pipeline::make_loop_inputs(config, cm, loop_options);
  const sim::LoopInputs& in = setup.inputs;

  // What every sheet records of the run (the single-seed one adds the loop's sizes and the dump).
  pipeline::ValidationFiles where;
  where.config_path = args.config_path;
  where.cm_path = args.cm_path;
  where.out_dir = args.out_dir;
  where.rotation_option = "--rotation-deg";
  where.foreign_inputs = foreign;
  const io::Json base = pipeline::validation_record(config, cm, setup, where);
  const std::string rotation_source = pipeline::rotation_source_text(setup.rotation_source, where);
  const ProgressFn progress = cli::make_progress(global);
  const std::string label = opts.n_seeds > 1 ? "validate (" + std::to_string(opts.n_seeds) + " seeds)" : "validate";
  const sim::FrameProgress fp = progress ? sim::FrameProgress([&](long done, long total) {
    progress(label, static_cast<double>(done) / total);
  })
                                         : sim::FrameProgress();

  if (opts.n_seeds > 1) {
    // Several atmosphere/noise seeds: each run's sheet in DIR/seed_<atmosphere>_<noise>/, the
    // worst run's (lowest Strehl) in DIR with the verdict over all runs and every run's figures.
    const pipeline::MultiSeedSheet ms = pipeline::run_multi_seed_sheet(config, in, opts, base, args.out_dir, fp);
    const sim::MultiSeedValidation& mv = ms.validation;
    const sim::SeedRun& worst = mv.runs[static_cast<std::size_t>(mv.worst)];
    const sim::ValidationResult& sheet = ms.sheet;
    const io::Json& run = ms.record;
    if (global.json) {
      std::cout << srtc::io::json_text(io::summary_json(sheet, run)) << "\n";
    } else {
      for (const auto& r : mv.runs)
        std::cout << "seeds " << r.atmosphere_seed << "/" << r.noise_seed << ": strehl_peak " << r.result.metrics.strehl_peak
                  << ", max petal piston rms " << r.result.max_petal_piston_rms_nm() << " nm, tt jitter "
                  << r.result.metrics.tt_jitter_wf_mas << " mas" << (r.result.passed ? "" : "  FAILED") << "\n";
      std::cout << "strehl_peak min/mean/max " << mv.strehl_peak.min << " / " << mv.strehl_peak.mean << " / "
                << mv.strehl_peak.max << ", petal rms max " << mv.max_petal_piston_rms_nm.max << " nm over "
                << opts.n_seeds << " seeds\n";
      std::cout << (mv.passed ? "PASSED" : "FAILED") << " (every seed must pass): summary of the worst seed ("
                << worst.atmosphere_seed << "/" << worst.noise_seed << ") in " << args.out_dir << "\n";
      for (const auto& f : mv.failures) std::cout << "  " << f << "\n";
    }
    return mv.passed ? cli::kExitOk : cli::kExitValidationFailed;
  }

  io::CommitGroup outputs;  // the dump and the whole sheet, or none: a failure leaves every previous file
  const pipeline::SingleSeedSheet sheet =
      pipeline::run_single_seed_sheet(config, in, opts, base, args.dump_path, args.config_path, args.cm_path, fp);
  const sim::ValidationResult& result = sheet.result;
  const io::Json& run = sheet.record;
  const std::vector<std::string> files = io::write_summary(args.out_dir, result, run);
  outputs.commit();

  if (global.json) {
    std::cout << srtc::io::json_text(io::summary_json(result, run)) << "\n";
  } else {
    std::cout << "strehl_peak " << result.metrics.strehl_peak << " at " << opts.science_wavelength_m * 1e6
              << " um, wavefront rms " << result.metrics.wavefront_rms_nm << " nm, max petal piston rms "
              << result.max_petal_piston_rms_nm() << " nm, tt jitter " << result.metrics.tt_jitter_wf_mas << " mas ("
              << result.frames_per_second << " frames/s)\n";
    std::cout << "pupil angle " << in.rotation_deg << " deg (" << rotation_source << ")\n";
    if (cm.zonal_residual)
      std::cout << "zonal CM validated through its modes s2m = (m2c^T m2c)^-1 m2c^T s2c (relative residual "
                << *cm.zonal_residual << ")\n";
    std::cout << (result.passed ? "PASSED" : "FAILED") << ": summary in " << args.out_dir << " ("
              << fs::absolute(args.out_dir).lexically_normal().string() << ")\n";
    for (const auto& f : result.failures) std::cout << "  " << f << "\n";
  }
  return result.passed ? cli::kExitOk : cli::kExitValidationFailed;
}

srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto args = std::make_shared<ValidateArgs>();
  auto* cmd = app.add_subcommand("validate", "Close the loop in simulation with a CM and write the summary sheet");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--cm", args->cm_path, "CM file from `srtc cm` (.h5 or .fits; not its _m2c.fits)")->required();
  cmd->add_option("--calibration", args->calibration_dir, "Calibration directory (m2c, valid subapertures)");
  cmd->add_option("--initial-cm", args->initial_cm_path,
                  "A more regularised CM for the first validation.initial_cm_frames frames");
  cmd->add_option("--frames", args->frames, "Frames to simulate (default: the configuration's validation.n_frames)")
      ->check(srtc::cli::positive_number())
      ->default_str("validation.n_frames");
  cmd->add_option("--rotation-deg", args->rotation_deg,
                  "Simulated pupil angle added to pupil.rotation_deg (default: the CM's angle) [deg]");
  cmd->add_option("--seeds", args->seeds,
                  "Atmosphere/noise seeds to run (run k: atmosphere.seed + k, validation.noise_seed + k); every run "
                  "must pass; the sheet is the worst run's")
      ->check(CLI::Range(1, 1000))
      ->default_str("validation.n_seeds");
  cmd->add_option("--out", args->out_dir, "Output directory of the summary sheet (relative to the current directory)");
  cmd->add_flag("--force-foreign", args->force_foreign,
                "Validate a CM, initial CM or calibration made for another configuration (refused by default, exit 3); "
                "the sheet lists them under foreign_inputs");
  cmd->add_option("--dump-residuals", args->dump_path,
                  "Write the science residual cube (nm, after the warm-up) to this FITS file, and its pupil");
  cmd->callback([args, &global] { srtc::cli::run_guarded(global, [&] { return run_validate(*args, global); }); });
});

}  // namespace
