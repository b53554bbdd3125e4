// `srtc measure-imat CONFIG --calibration DIR --modes N|LIST --out IM.fits`: a simulated measurement
// of the modal IM of N M4 modes (the identification's automatic selection) or of the listed ones
// (indices and ranges, "2,5,9-14"), push-pull through the
// simulator's true system: the PWFS of the simulated pupil at validation.rotation_deg (or
// --rotation-deg) with the configuration's magnitude and noise, the true M4 (validation.
// true_m4_coupling) mis-registered by the validation's mis-registration (or the --shift-x-m ...
// flags), and every other true-system error of the validation (mis-modulation, pupil offset, IF
// model error, missing segments: sim/true_system.hpp), built by the same library calls as the
// closed loop's. With --residuals CUBE (the residual cube of `srtc validate --dump-residuals`) the pushes
// are about closed-loop residual frames, so the measured IM carries the PWFS's optical gain on
// residual turbulence, and the gain of each mode against a noise-free flat-wavefront measurement
// is written beside it (extension OPTGAIN). libsrtc/doc/misregistration.md; file format in
// libsrtc/doc/file_formats.md.
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>

#include "cli_common.hpp"
#include "misreg_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/misreg/modal_im_measurement.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/scenarios.hpp"
#include "srtc/sim/true_system.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

struct MeasureArgs {
  std::string config_path, calibration_dir, out;
  /// A count (the automatic selection) or a list of mode indices (misreg::parse_mode_request).
  std::string modes = std::to_string(misreg::IdentificationOptions{}.n_modes);
  int n_candidates = misreg::IdentificationOptions{}.n_candidate_modes;
  std::optional<double> rotation_deg, shift_x_m, shift_y_m, rotation_misreg_deg, magnification_x, magnification_y;
  double opd_rms_nm = misreg::MeasurementOptions{}.opd_rms_m / units::kNanometre;
  std::optional<int> n_average;
  std::string residuals;  ///< Residual cube [nm] (srtc validate --dump-residuals); empty: flat wavefront.
  int residual_first = 0, residual_count = 16;
  bool no_noise = false;
  std::optional<double> magnitude;
  double optical_gain = 1.0;
  int seed = 1234;
  bool force_foreign = false;
};

struct ResidualFrames {
  Eigen::MatrixXd opd_m;  ///< N_pix x planes [m]
  double mean_rms_nm = 0.0;
};

/// Planes residual_first .. + residual_count of the residual cube, checked against the PWFS pupil
/// grid (its size and the cube's PIXSCALE) and its unit (BUNIT nm), as OPD columns [m]; the mean
/// rms is pupil-weighted (transmission `pupil`).
ResidualFrames read_residuals(const MeasureArgs& args, const geometry::SquareGrid& grid, const geometry::Map& pupil) {
  const std::string& path = args.residuals;
  const std::vector<io::FitsHduInfo> hdus = io::list_fits_hdus(path);
  const io::FitsHeader& header = hdus.front().header;
  const auto bunit = header.find_string("BUNIT");
  if (!bunit || *bunit != "nm")
    throw IoError(expected_got("--residuals " + path + " BUNIT", "'nm' (a residual cube of srtc validate --dump-residuals)",
                               bunit ? "'" + *bunit + "'" : "no BUNIT"));
  if (const auto pix = header.find_double("PIXSCALE"); !pix || std::abs(*pix - grid.pixel_m) > 1e-9 * grid.pixel_m)
    throw IoError(expected_got("--residuals " + path + " PIXSCALE", value_text(grid.pixel_m) + " m (the PWFS pupil pixel)",
                               pix ? value_text(*pix) + " m" : "no PIXSCALE"));
  io::FitsCubeReader reader(path);
  if (reader.rows() != grid.n || reader.cols() != grid.n)
    throw IoError(expected_got("--residuals " + path + " planes", std::to_string(grid.n) + " x " + std::to_string(grid.n) +
                                                                      " (the PWFS pupil grid)",
                               std::to_string(reader.rows()) + " x " + std::to_string(reader.cols())));
  if (static_cast<long>(args.residual_first) + args.residual_count > reader.n_frames())
    throw InvalidArgument(expected_got("--residual-first " + std::to_string(args.residual_first) + " --residual-count " +
                                           std::to_string(args.residual_count),
                                       "planes within the cube's " + std::to_string(reader.n_frames()),
                                       "planes up to " + std::to_string(args.residual_first + args.residual_count)));
  ResidualFrames out;
  const Eigen::Index n_pix = Eigen::Index(grid.n) * grid.n;
  out.opd_m.resize(n_pix, args.residual_count);
  geometry::Map plane;
  for (int f = 0; f < args.residual_count; ++f) {
    reader.read(args.residual_first + f, plane);
    const Eigen::Map<const Eigen::VectorXd> v(plane.data(), n_pix);
    if (!v.allFinite())  // named by the file's plane (the library names its column)
      throw IoError("--residuals " + path + ": plane " + std::to_string(args.residual_first + f) +
                    " holds a non-finite value (NaN or Inf)");
    out.opd_m.col(f) = v * units::kNanometre;
    out.mean_rms_nm += sim::ClosedLoop::weighted_rms(plane, pupil);  // piston removed, the loop's own rms
  }
  out.mean_rms_nm /= args.residual_count;
  return out;
}

int run_measure(const MeasureArgs& args, cli::GlobalOptions& global) {
  if (std::filesystem::path(args.out).extension() != ".fits")
    throw InvalidArgument("--out " + args.out + ": expected a .fits file name");
  const io::Config config0 = io::load_config(args.config_path);
  const sim::SimOptions& v = config0.validation;
  const double rotation = args.rotation_deg ? *args.rotation_deg : v.rotation_deg;
  const misreg::ModeRequest request = misreg::parse_mode_request(args.modes, "--modes");
  misreg::IdentificationOptions io_opts;
  if (request.count > 0) io_opts.n_modes = request.count;
  io_opts.n_candidate_modes = std::max(args.n_candidates, io_opts.n_modes);
  Timer timer;
  cli::MisregModel model = cli::load_misreg_model(args.config_path, args.calibration_dir, rotation, io_opts, args.force_foreign);
  std::vector<int> modes = request.modes;
  if (modes.empty())
    modes = misreg::select_modes(model.identifier->model(), io_opts);
  else
    misreg::check_mode_set(modes, model.identifier->model().n_modes(), "--modes");
  const double t_select = timer.elapsed_s();

  // The true system (as `srtc validate` simulates it).
  geometry::Misregistration truth = v.use_config_misregistration ? config0.m4_misregistration : v.m4_misregistration;
  if (args.shift_x_m) truth.shift_x_m = *args.shift_x_m;
  if (args.shift_y_m) truth.shift_y_m = *args.shift_y_m;
  if (args.rotation_misreg_deg) truth.rotation_deg = *args.rotation_misreg_deg;
  if (args.magnification_x) truth.magnification_x = *args.magnification_x;
  if (args.magnification_y) truth.magnification_y = *args.magnification_y;
  Problems problems;
  truth.validate(problems, "true mis-registration");
  problems.throw_if_any("measure-imat");
  dm::M4Options m4o = config0.m4;
  if (v.true_m4_coupling > 0) m4o.coupling = v.true_m4_coupling;
  const dm::M4 m4_true = io::load_m4(m4o, std::filesystem::path(args.config_path).parent_path().string());
  const geometry::SquareGrid grid = geometry::WfsGrid(config0.wfs.grid).pupil_grid();
  wfs::PyramidOptions wo = config0.wfs;
  if (args.no_noise) wo.noise.enabled = false;
  if (args.magnitude) wo.noise.magnitude = *args.magnitude;
  // The validation's true-system errors (mis-modulation, pupil offset, IF model error, missing
  // segments: sim/true_system.hpp), drawn and applied as the closed loop does.
  sim::LoopInputs true_in;
  true_in.pupil = config0.pupil;
  true_in.wfs = wo;
  true_in.m4 = m4o;
  true_in.m2c.resize(m4_true.n_actuators(), 0);  // the IF errors are drawn for this M4's actuators
  sim::apply_true_system(v, true_in);
  const geometry::Map pupil = sim::simulated_pupil(true_in.pupil, rotation, grid);
  const wfs::BoolMap valid =
      model.extras.valid_subapertures ? wfs::BoolMap(model.extras.valid_subapertures->array() > 0.5) : wfs::BoolMap();
  const std::unique_ptr<wfs::PyramidWfs> true_pwfs = sim::make_true_pwfs(pupil, wo, true_in.true_errors, valid);
  wfs::PyramidWfs& pwfs = *true_pwfs;
  if (pwfs.n_signals() != model.identifier->model().n_signals())
    throw IoError(expected_got("--calibration " + args.calibration_dir + " signals", std::to_string(pwfs.n_signals()) +
                                                                                      " (the PWFS of this configuration)",
                               std::to_string(model.identifier->model().n_signals())));
  const Eigen::SparseMatrix<double> c2p =
      sim::true_c2p(m4_true, grid, config0.pupil.rotation_deg + rotation, truth, true_in.true_errors);
  misreg::MeasurementOptions mo;
  mo.opd_rms_m = args.opd_rms_nm * 1e-9;
  const ResidualFrames background = args.residuals.empty() ? ResidualFrames{} : read_residuals(args, grid, pupil);
  mo.n_average = args.n_average ? *args.n_average : std::max<int>(1, static_cast<int>(background.opd_m.cols()));
  std::mt19937_64 rng(static_cast<std::uint64_t>(args.seed));
  Timer tm;
  mo.optical_gain = args.optical_gain;
  const misreg::MeasuredIm im = misreg::measure_modal_im(pwfs, c2p, model.calibration.m2c, modes, mo, rng,
                                                         cli::make_progress(global), background.opd_m);
  // On a residual: each mode's optical gain against a noise-free measurement about a flat wavefront.
  Eigen::VectorXd gains;
  if (background.opd_m.cols() > 0) {
    wfs::PyramidOptions clean_o = wo;
    clean_o.noise.enabled = false;
    const std::unique_ptr<wfs::PyramidWfs> clean_pwfs =
        sim::make_true_pwfs(pupil, clean_o, true_in.true_errors, pwfs.valid_subapertures());
    wfs::PyramidWfs& clean = *clean_pwfs;
    misreg::MeasurementOptions flat_o = mo;
    flat_o.n_average = 1;
    flat_o.optical_gain = 1.0;
    gains = misreg::modal_optical_gains(im, misreg::measure_modal_im(clean, c2p, model.calibration.m2c, modes, flat_o, rng));
  }
  const double t_measure = tm.elapsed_s();

  io::FitsHeader h;
  h.set("NOISE", wo.noise.enabled, "photon and read noise in the push-pull frames");
  h.set("MAGNITUD", wo.noise.magnitude, "guide-star magnitude");
  h.set("OPDRMS", mo.opd_rms_m, "rms OPD of each push [m]");
  h.set("NAVERAGE", mo.n_average, "push-pull pairs per mode");
  h.set("OPTGAIN", args.optical_gain, "optical gain applied to the measured signals");
  h.set("TSHIFTX", truth.shift_x_m, "true M4 shift x [m] (simulation)");
  h.set("TSHIFTY", truth.shift_y_m, "true M4 shift y [m] (simulation)");
  h.set("TROTDEG", truth.rotation_deg, "true M4 rotation [deg] (simulation)");
  h.set("TMAGX", truth.magnification_x, "true M4 magnification x (simulation)");
  h.set("TMAGY", truth.magnification_y, "true M4 magnification y (simulation)");
  h.set("TMODERR", v.modulation_error_lambda_over_d, "true modulation radius error [lambda/D] (simulation)");
  h.set("TFACESH", v.pupil_face_shift_px, "true common pupil-image shift [px] (simulation)");
  h.set("TIFGRMS", v.true_m4_gain_error_rms, "true M4 IF gain error rms (simulation)");
  h.set("TIFSRMS", v.true_m4_shape_error_rms, "true M4 IF width error rms (simulation)");
  h.set("TMISSEG", static_cast<std::int64_t>(v.true_missing_segments.size()), "true missing segments listed (simulation)");
  h.set("TMISFLW", static_cast<std::int64_t>(v.true_missing_flowers.size()), "true missing flowers listed (simulation)");
  if (background.opd_m.cols() > 0) {
    h.set("RESIDUAL", std::filesystem::path(args.residuals).filename().string(), "residual cube the pushes are about");
    h.set("RESFIRST", static_cast<std::int64_t>(args.residual_first), "first residual plane used (0-based)");
    h.set("RESCOUNT", static_cast<std::int64_t>(background.opd_m.cols()), "residual planes used (pair r: plane r mod RESCOUNT)");
    h.set("RESRMSNM", background.mean_rms_nm, "mean pupil-weighted rms of the residual planes [nm]");
  }
  if (const auto parent = std::filesystem::path(args.out).parent_path(); !parent.empty())
    std::filesystem::create_directories(parent);
  cli::write_measured_im(args.out, im, rotation, h, io::config_hash(config0), gains);
  if (global.json) {
    io::Json j = io::Json::object();
    j["file"] = args.out;
    j["n_signals"] = static_cast<long long>(im.d.rows());
    j["n_modes"] = static_cast<long long>(im.d.cols());
    j["modes"] = io::Json(modes);
    j["rotation_deg"] = rotation;
    j["noise"] = wo.noise.enabled;
    j["mode_selection"] = request.count > 0 ? "automatic" : "list";
    j["time_select_s"] = t_select;
    j["time_measure_s"] = t_measure;
    if (gains.size() > 0) {
      j["residual_planes"] = static_cast<long long>(background.opd_m.cols());
      j["residual_rms_nm"] = background.mean_rms_nm;
      j["optical_gains"] = io::Json(std::vector<double>(gains.data(), gains.data() + gains.size()));
    }
    std::cout << srtc::io::json_text(j) << "\n";
  } else {
    std::cout << "wrote " << args.out << ": modal IM " << im.d.rows() << " x " << im.d.cols() << " at pupil angle "
              << rotation << " deg (" << (wo.noise.enabled ? "noisy" : "noise-free") << ", magnitude "
              << wo.noise.magnitude << "), modes selected in " << t_select << " s, measured in " << t_measure << " s\n";
    if (gains.size() > 0) {
      std::cout << "about " << background.opd_m.cols() << " residual planes of " << background.mean_rms_nm
                << " nm rms: optical gain per mode (mode:gain)";
      for (Eigen::Index k = 0; k < gains.size(); ++k) std::cout << " " << modes[k] << ":" << gains(k);
      std::cout << "\n";
    }
  }
  return cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<MeasureArgs>();
  auto* cmd = app.add_subcommand("measure-imat",
                                 "Simulated push-pull measurement of a modal IM through the true system (for srtc misreg)");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--calibration", args->calibration_dir, "Calibration directory of `srtc calibrate`")->required();
  cmd->add_option("--out", args->out, "Output IM.fits")->required();
  cmd->add_option("--modes", args->modes,
                  "Modes measured: a count N (the identification's automatic selection of N modes) or mode "
                  "indices of the calibration's basis and ranges separated by commas (2,5,9-14; one index alone: 7,)");
  cmd->add_option("--candidates", args->n_candidates, "Modes 0 .. N-1 are the candidates of the automatic selection")
      ->check(CLI::Range(1, 100 * misreg::kMaxIdentificationModes));
  cmd->add_option("--rotation-deg", args->rotation_deg, "Pupil angle of the measurement, extra to pupil.rotation_deg [deg] "
                                                        "(default: validation.rotation_deg)");
  cmd->add_option("--shift-x-m", args->shift_x_m, "True M4 shift x [m] (default: the validation's mis-registration)");
  cmd->add_option("--shift-y-m", args->shift_y_m, "True M4 shift y [m]");
  cmd->add_option("--rotation-misreg-deg", args->rotation_misreg_deg, "True M4 rotation [deg]");
  cmd->add_option("--magnification-x", args->magnification_x, "True M4 magnification x");
  cmd->add_option("--magnification-y", args->magnification_y, "True M4 magnification y");
  cmd->add_option("--opd-rms-nm", args->opd_rms_nm, "rms OPD of each push [nm]")->check(CLI::Range(1e-3, 1000.0));
  cmd->add_option("--average", args->n_average,
                  "Push-pull pairs averaged per mode (default 1; with --residuals: one per residual plane)")
      ->check(CLI::Range(1, 100000));
  cmd->add_option("--residuals", args->residuals,
                  "Residual cube [nm] of `srtc validate --dump-residuals`: push-pull about its planes (pair r about "
                  "plane r mod count), and write each mode's optical gain against a flat wavefront");
  cmd->add_option("--residual-first", args->residual_first, "First plane of --residuals used (0-based)")
      ->check(CLI::Range(0, 100000000));
  cmd->add_option("--residual-count", args->residual_count, "Planes of --residuals used")->check(CLI::Range(1, 100000));
  cmd->add_option("--magnitude", args->magnitude, "Guide-star magnitude (default: wfs.noise.magnitude)");
  cmd->add_option("--optical-gain", args->optical_gain,
                  "Optical gain of the simulated PWFS relative to the model (signals x G, noise unchanged), as on residual turbulence")
      ->check(CLI::Range(0.01, 10.0));
  cmd->add_flag("--no-noise", args->no_noise, "Noise-free frames (default: the configuration's wfs.noise)");
  cmd->add_option("--seed", args->seed, "Seed of the frame noise");
  cmd->add_flag("--force-foreign", args->force_foreign, "Use a calibration made for another configuration");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_measure(*args, global); }); });
});

}  // namespace
