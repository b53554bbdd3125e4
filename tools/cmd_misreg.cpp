// `srtc misreg CONFIG --calibration DIR --measured IM.fits [--json] [--out misreg.yaml]`: the M4
// mis-registration identified from a measured modal IM (misreg::Identifier,
// libsrtc/doc/misregistration.md), printed and written as the `m4_misregistration` section that
// `srtc cm --misregistration misreg.yaml` reads.
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <optional>
#include <sstream>

#include "cli_common.hpp"
#include "misreg_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/json.hpp"

namespace {
using namespace srtc;

struct MisregArgs {
  std::string config_path, calibration_dir, measured, out, sensitivity_cache;
  std::string gain{misreg::to_string(misreg::IdentificationOptions{}.gain)};
  std::optional<std::string> jacobian;  ///< Default: IdentificationOptions{}.jacobian.
  std::optional<double> rotation_deg;
  bool fixed_sensitivities = false, force_foreign = false;
  int max_iterations = misreg::IdentificationOptions{}.max_iterations;
};

std::string section_yaml(const geometry::Misregistration& m, const std::string& comment) {
  std::ostringstream os;
  os << std::setprecision(12);
  os << "# " << comment << "\n";
  os << "m4_misregistration:\n"
     << "  shift_x_m: " << m.shift_x_m << "\n"
     << "  shift_y_m: " << m.shift_y_m << "\n"
     << "  rotation_deg: " << m.rotation_deg << "\n"
     << "  magnification_x: " << m.magnification_x << "\n"
     << "  magnification_y: " << m.magnification_y << "\n";
  return os.str();
}

int run_misreg(const MisregArgs& args, cli::GlobalOptions& global) {
  const cli::MeasuredImFile file = cli::read_measured_im(args.measured);
  const double rotation = args.rotation_deg ? *args.rotation_deg : file.rotation_deg;
  misreg::IdentificationOptions o;
  if (!misreg::parse(args.gain, o.gain))
    throw InvalidArgument("--gain: expected none, scalar or per_mode, got '" + args.gain + "'");
  if (args.jacobian && !misreg::parse(*args.jacobian, o.jacobian))
    throw InvalidArgument("--jacobian: expected exact, broyden or fixed, got '" + *args.jacobian + "'");
  if (args.fixed_sensitivities) {
    if (args.jacobian && o.jacobian != misreg::Jacobian::kFixed)
      throw InvalidArgument("--fixed-sensitivities is --jacobian fixed; it contradicts --jacobian " + *args.jacobian);
    o.jacobian = misreg::Jacobian::kFixed;
  }
  o.max_iterations = args.max_iterations;
  o.n_modes = std::max<int>(1, static_cast<int>(file.im.modes.size()));
  o.n_candidate_modes = std::max(o.n_candidate_modes, o.n_modes);
  cli::MisregModel model = cli::load_misreg_model(args.config_path, args.calibration_dir, rotation, o, args.force_foreign);
  const cli::SensitivityCache cache =
      cli::prepare_sensitivities(*model.identifier, file.im.modes, {}, args.sensitivity_cache);
  const misreg::IdentificationResult r = model.identifier->identify(file.im);
  const double time_sensitivities = cache.outcome == "off" ? r.report.time_sensitivities_s : cache.build_s;
  const auto& rep = r.report;
  const geometry::Misregistration& m = r.misregistration;
  const double d = geometry::WfsGrid(model.config.wfs.grid).subaperture_m();
  if (!args.out.empty()) {
    if (const auto parent = std::filesystem::path(args.out).parent_path(); !parent.empty())
      std::filesystem::create_directories(parent);
    io::write_text_file(args.out, section_yaml(m, "srtc misreg: identified from " + args.measured + " (" +
                                                        std::to_string(r.modes.size()) + " modes, " +
                                                        std::to_string(rep.iterations) + " iterations, status " +
                                                        std::string(to_string(rep.status)) + ")"));
  }
  if (global.json) {
    io::Json j = io::Json::object();
    io::Json mis = io::Json::object();
    mis["shift_x_m"] = m.shift_x_m;
    mis["shift_y_m"] = m.shift_y_m;
    mis["rotation_deg"] = m.rotation_deg;
    mis["magnification_x"] = m.magnification_x;
    mis["magnification_y"] = m.magnification_y;
    io::Json sd = io::Json::object(), vis = io::Json::object();
    for (int i = 0; i < misreg::kNumParameters; ++i) {
      sd[std::string(misreg::parameter_name(i))] = r.std_dev[i];
      vis[std::string(misreg::parameter_name(i))] = rep.visibility[i];
    }
    std::vector<double> gains(r.gains.data(), r.gains.data() + r.gains.size());
    j["m4_misregistration"] = mis;
    j["std_dev"] = sd;
    j["visibility"] = vis;
    j["shift_x_subapertures"] = m.shift_x_m / d;
    j["shift_y_subapertures"] = m.shift_y_m / d;
    j["gains"] = io::Json(gains);
    j["modes"] = io::Json(r.modes);
    j["status"] = std::string(to_string(rep.status));
    j["message"] = rep.message;
    j["converged"] = rep.converged;
    j["converged_on_noise"] = rep.converged_on_noise;
    j["iterations"] = rep.iterations;
    j["jacobian"] = std::string(to_string(o.jacobian));
    j["initial_residual_rel"] = rep.initial_residual_rel;
    j["residual_rel"] = rep.residual_rel;
    j["rcond"] = rep.rcond;
    j["noise_sigma"] = rep.noise_sigma;
    j["noise_given"] = rep.noise_given;
    j["time_load_s"] = model.time_load_s;
    j["time_sensitivities_s"] = time_sensitivities;
    if (cache.outcome != "off") {
      io::Json jc = io::Json::object();
      jc["path"] = cache.path;
      jc["outcome"] = cache.outcome;
      jc["time_s"] = cache.time_s;
      j["sensitivity_cache"] = jc;
    }
    j["time_identify_s"] = rep.time_s;
    j["rotation_deg"] = rotation;
    if (!args.out.empty()) j["file"] = args.out;
    std::cout << srtc::io::json_text(j) << "\n";
  } else {
    std::cout << section_yaml(m, "identified mis-registration (status " + std::string(to_string(rep.status)) + ")");
    std::cout << "# shift " << m.shift_x_m / d << ", " << m.shift_y_m / d << " subapertures (1 sigma "
              << r.std_dev[0] / d << ", " << r.std_dev[1] / d << "); rotation 1 sigma " << r.std_dev[2]
              << " deg; magnification 1 sigma " << r.std_dev[3] << ", " << r.std_dev[4] << "\n"
              << "# optical gain " << r.gains.mean() << (r.gains.size() > 1 ? " (mean of per-mode gains)" : "") << "; "
              << r.modes.size() << " modes, " << rep.iterations << " iterations (" << to_string(o.jacobian)
              << " jacobian" << (rep.converged_on_noise ? "; stopped on the noise rule" : "") << "), residual " << rep.initial_residual_rel
              << " -> " << rep.residual_rel << ", rcond " << rep.rcond << "; sensitivities " << time_sensitivities << " s"
              << (cache.outcome == "read" ? " (read from " + cache.path + " in " + std::to_string(cache.time_s) + " s)"
                  : cache.outcome == "built" ? " (written to " + cache.path + ")" : std::string())
              << ", identification " << rep.time_s << " s\n";
    if (!rep.message.empty()) std::cout << "# " << rep.message << "\n";
    if (!args.out.empty()) std::cout << "wrote " << args.out << "\n";
  }
  return rep.status == Status::kNoConvergence ? cli::kExitNumerical : cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<MisregArgs>();
  auto* cmd = app.add_subcommand("misreg", "Identify the M4 mis-registration from a measured modal IM (SPRINT-style)");
  cmd->add_option("config", args->config_path, "Configuration (YAML) the calibration was made from")->required();
  cmd->add_option("--calibration", args->calibration_dir, "Calibration directory of `srtc calibrate` (with its IM)")->required();
  cmd->add_option("--measured", args->measured, "Measured modal IM (FITS, `srtc measure-imat` format)")->required();
  cmd->add_option("--out", args->out, "Write the m4_misregistration section here (YAML, for `srtc cm --misregistration`)");
  cmd->add_option("--rotation-deg", args->rotation_deg,
                  "Pupil angle of the measurement, extra to pupil.rotation_deg [deg] (default: the file's ROTDEG)");
  cmd->add_option("--gain", args->gain, "Optical gain of the measurement: none, scalar or per_mode");
  cmd->add_option("--max-iterations", args->max_iterations, "Gauss-Newton iterations at most")
      ->check(CLI::Range(1, misreg::kMaxIterations));
  cmd->add_option("--jacobian", args->jacobian,
                  "Sensitivities per iteration: broyden (default: the start point's, secant-updated, 1 model "
                  "evaluation), exact (recomputed at every iterate, 11 evaluations) or fixed (the start point's, 1 "
                  "evaluation)")
      ->check(CLI::IsMember({"exact", "broyden", "fixed"}));
  cmd->add_flag("--fixed-sensitivities", args->fixed_sensitivities,
                "Same as --jacobian fixed (quasi-Newton on the start point's sensitivities; may not converge for "
                "large mis-registrations)");
  cmd->add_option("--sensitivity-cache", args->sensitivity_cache,
                  "Folder of the sensitivities' on-disk cache (misreg-sens-<key>.h5, key: a hash of the model IM of "
                  "the modes, the modes and the step): read when there, else built and written (default: none)");
  cmd->add_flag("--force-foreign", args->force_foreign, "Use a calibration made for another configuration");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_misreg(*args, global); }); });
});

}  // namespace
