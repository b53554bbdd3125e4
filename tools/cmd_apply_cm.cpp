// `srtc apply-cm CONFIG --calibration DIR --cm FILE --frame FRAME.fits --out COMMAND.fits`
// (hidden): srtc's own path from a detector frame to the command of a CM, for the tests that check
// a CM file read by someone else's code (tests/python/cm_reader_test.py). The PWFS is the one of
// the closed loop: the calibration pupil, with the calibration's valid subapertures and reference
// signals; s = PyramidWfs::signals(frame), command = CM s (float32 CM, double products). Writes
// the command as a 1 x rows float64 image (BUNIT m: rms OPD per mode, or surface per actuator).
#include <filesystem>
#include <iostream>
#include <memory>

#include "cli_common.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/error.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/json.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

struct ApplyArgs {
  std::string config_path, calibration_dir, cm_path, frame_path, out;
};

int run_apply(const ApplyArgs& args, cli::GlobalOptions& global) {
  const io::Config config = io::load_config(args.config_path);
  cli::require_input("--calibration", args.calibration_dir, true);
  cli::require_input("--cm", args.cm_path);
  cli::require_input("--frame", args.frame_path);
  const io::CalibrationFile file = io::read_calibration(args.calibration_dir, io::CalibrationParts::kNoIm);
  const cm::Calibration& cal = file.calibration;
  const io::CalibrationExtras& extras = file.extras;
  const std::string expected_hash = io::calibration_hash(config);
  cli::check_input_provenance("--calibration " + args.calibration_dir, expected_hash, cal.config_hash, false);
  if (!extras.valid_subapertures || !extras.reference)
    throw IoError(expected_got("calibration " + args.calibration_dir, "valid_subapertures and reference", "none",
                               "recalibrate with this srtc"));
  const cm::CommandMatrix cm = io::read_cm(args.cm_path);
  cli::check_input_provenance("--cm " + args.cm_path, expected_hash, cm.config_hash, false);
  const geometry::WfsGrid grid(config.wfs.grid);
  wfs::PyramidWfs wfs(calibration::calibration_pupil(config.pupil, grid, config.calibration), config.wfs);
  wfs.set_valid_subapertures(extras.valid_subapertures->array() > 0.5);
  wfs.set_reference_signals(*extras.reference);
  if (cm.n_signals() != wfs.n_signals())
    throw DimensionMismatch(expected_got("--cm " + args.cm_path + " signals", std::to_string(wfs.n_signals()),
                                         std::to_string(cm.n_signals()), "the CM must be of this calibration"));
  const io::FitsImage frame = io::read_fits_image(args.frame_path);
  const Eigen::VectorXd s = wfs.signals(frame.data.array());
  const Eigen::VectorXd command = cm.data.cast<double>() * s;
  io::FitsHeader h = io::provenance_header(io::make_provenance(io::config_hash(config), {{"cm", args.cm_path}}));
  h.set("BUNIT", "m", cm.kind == cm::CmKind::kModal ? "modal coefficients [m rms OPD]" : "M4 commands [m of surface]");
  if (const auto parent = std::filesystem::path(args.out).parent_path(); !parent.empty())
    std::filesystem::create_directories(parent);
  io::write_fits_image(args.out, Eigen::MatrixXd(command.transpose()), h);
  if (global.json)
    std::cout << srtc::io::json_text(io::Json{{"out", args.out}, {"rows", static_cast<long long>(command.size())}})
              << "\n";
  else
    std::cout << args.out << ": command of " << command.size() << " rows\n";
  return cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<ApplyArgs>();
  auto* cmd = app.add_subcommand("apply-cm", "Apply a CM to a detector frame with srtc's PWFS path (tests)");
  cmd->group("");  // hidden from `srtc --help`
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--calibration", args->calibration_dir, "Calibration directory (mask and reference)")->required();
  cmd->add_option("--cm", args->cm_path, "CM file (.fits or .h5)")->required();
  cmd->add_option("--frame", args->frame_path, "Detector frame FITS, 2 n_sub x 2 n_sub (srtc wfs's wfs_image.fits)")
      ->required();
  cmd->add_option("--out", args->out, "Output FITS: the command, 1 x rows")->required();
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_apply(*args, global); }); });
});
}  // namespace
