// `srtc calibrate CONFIG --out DIR`: everything that does not depend on the pupil angle: the PWFS
// interaction matrix of the VDM (on the pupil envelope by default, or on the actual pupil at an
// angle with --pupil actual --rotation-deg R), the MMSE reconstructor, the force-aware KL basis
// of M4 and the fitting cache Q = G^-1 m2c^T; written to DIR/calibration.h5 with provenance.
// The chain is pipeline::calibrate (srtc/pipeline/calibrate.hpp); this file maps the flags and prints.
#include <algorithm>
#include <array>
#include <exception>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>

#include "cli_common.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"
#include "srtc/parallel/ranks.hpp"
#include "srtc/pipeline/calibrate.hpp"

namespace {
using namespace srtc;

struct CalibrateArgs {
  std::string config_path, out_dir, pupil = "";
  std::optional<double> rotation_deg;
  std::string imat_cache;  ///< Folder of `srtc imat` results to reuse (imat-<hash>.h5).
  std::string angle_table;  ///< START:STOP:STEP of an actual-pupil angle table (pupil: table).
};

std::array<double, 3> parse_table_spec(const std::string& text) {
  std::array<double, 3> v{};
  std::stringstream ss(text);
  std::string part;
  int k = 0;
  while (std::getline(ss, part, ':')) {
    if (k >= 3) break;
    try {
      size_t used = 0;
      v[k] = std::stod(part, &used);
      if (used != part.size()) throw std::invalid_argument(part);
    } catch (const std::exception&) {
      throw InvalidArgument("--angle-table: expected START:STOP:STEP in degrees, got '" + text + "'");
    }
    ++k;
  }
  if (k != 3 || std::count(text.begin(), text.end(), ':') != 2)
    throw InvalidArgument("--angle-table: expected START:STOP:STEP in degrees, got '" + text + "'");
  return v;
}

/// `srtc calibrate --angle-table` (or calibration.pupil: table): pipeline::calibrate_angle_table
/// over the MPI ranks; rank 0 writes calibration.h5.
int run_calibrate_table(const CalibrateArgs& args, cli::GlobalOptions& global, io::Config config,
                        const std::string& hash) {
  Timer total;
  parallel::Ranks& ranks = parallel::Ranks::world();
  config.calibration.pupil = calibration::CalibrationPupil::kTable;
  if (!args.angle_table.empty()) {
    const auto spec = parse_table_spec(args.angle_table);
    config.calibration.table_start_deg = spec[0];
    config.calibration.table_stop_deg = spec[1];
    config.calibration.table_step_deg = spec[2];
  }
  const pipeline::TablePlan plan = pipeline::plan_angle_table(config, hash);
  if (ranks.root() && !global.json)
    std::cout << "angle table: " << plan.angles_deg.size() << " entries " << plan.angles_deg.front() << ":"
              << plan.angles_deg.back() << ":" << plan.step_deg << " deg (" << plan.symmetry.message << "), "
              << plan.vdm->n_valid() << " VDM actuators, " << plan.valid.count() << " valid subapertures, "
              << ranks.describe() << (parallel::Ranks::built_with_mpi() ? "" : " (built without MPI)") << "\n";
  pipeline::CalibrateOptions options;
  options.config_dir = std::filesystem::path(args.config_path).parent_path().string();
  options.calibration_hash = hash;
  if (ranks.root()) options.progress = cli::make_progress(global);
  const pipeline::CalibrationResult r = pipeline::calibrate_angle_table(config, plan, args.out_dir, options, &ranks);
  if (!r.assembled) return cli::kExitOk;
  pipeline::write_calibration(args.out_dir, config, r);

  const cm::Calibration& cal = r.calibration;
  const io::CalibrationExtras::Table& tb = *r.extras.table;
  const double t_rec = r.report.stage("prior").time_s + r.report.stage("reconstructor").time_s;
  const double t_basis = r.report.stage("basis").time_s, t_fit = r.report.stage("fitting").time_s;
  if (global.json) {
    io::Json j = io::Json::object();
    j["calibration"] = args.out_dir;
    j["config_hash"] = io::config_hash(config);
    j["calibration_hash"] = hash;
    j["calibration_pupil"] = "table";
    j["table_hash"] = plan.table_hash;
    j["n_entries"] = static_cast<double>(plan.angles_deg.size());
    j["entries_built_rank0"] = r.table_entries.built;
    j["entries_resumed_rank0"] = r.table_entries.resumed;
    j["ranks"] = ranks.size();
    j["time_per_entry_s"] = r.table_entries.time_per_entry_s;
    j["period_deg"] = plan.symmetry.period_deg;
    j["mirror"] = plan.symmetry.mirror;
    j["im_periodic_relative"] = tb.im_periodic_relative;
    j["im_mirror_relative"] = tb.im_mirror_relative;
    j["n_signals"] = static_cast<double>(cal.n_signals());
    j["n_vdm"] = static_cast<double>(cal.n_vdm());
    j["n_modes"] = static_cast<double>(cal.n_modes());
    j["time_prior_and_first_reconstructor_s"] = t_rec;
    j["time_basis_s"] = t_basis;
    j["time_fitting_s"] = t_fit;
    j["time_total_s"] = total.elapsed_s();
    std::cout << srtc::io::json_text(j, 2) << "\n";
  } else {
    std::cout << "angle-table calibration written to " << args.out_dir << " (config hash " << hash << ", table "
              << plan.table_hash << ")\n"
              << "  entries: " << r.table_entries.built << " built on rank 0, " << r.table_entries.resumed
              << " already there (resumed), " << r.table_entries.time_per_entry_s << " s per entry\n"
              << "  symmetry check of the IM: periodic " << tb.im_periodic_relative << ", mirror "
              << tb.im_mirror_relative << " (relative; -1 = not used)\n"
              << "  prior + first reconstructor [" << t_rec << " s], basis " << cal.n_modes() << " modes ["
              << t_basis << " s], fitting [" << t_fit << " s], total " << total.elapsed_s() << " s\n";
  }
  return r.report.stage("fitting").ok() ? cli::kExitOk : cli::kExitNumerical;
}

int run_calibrate(const CalibrateArgs& args, cli::GlobalOptions& global) {
  Timer total;
  io::Config config = io::load_config(args.config_path);
  // The hash of the configuration as written (before the command-line overrides, which are
  // recorded as options), so that `srtc cm CONFIG` finds the same hash.
  const std::string hash = io::calibration_hash(config);
  if (!args.pupil.empty()) {
    if (!calibration::parse(args.pupil, config.calibration.pupil))
      throw InvalidArgument("--pupil: expected envelope or actual, got '" + args.pupil + "'");
  }
  if (args.rotation_deg) config.calibration.rotation_deg = *args.rotation_deg;
  if (!args.angle_table.empty() || config.calibration.pupil == calibration::CalibrationPupil::kTable) {
    if (args.rotation_deg) throw InvalidArgument("--rotation-deg: not used by an angle table (give --angle-table START:STOP:STEP)");
    if (!args.imat_cache.empty() && global.progress) std::cerr << "srtc calibrate: --imat-cache is not used by an angle table\n";
    return run_calibrate_table(args, global, config, hash);
  }
  pipeline::CalibrateOptions options;
  options.config_dir = std::filesystem::path(args.config_path).parent_path().string();
  options.imat_cache_dir = args.imat_cache;
  options.calibration_hash = hash;
  options.progress = cli::make_progress(global);
  const pipeline::CalibrationResult r = pipeline::calibrate(config, options);
  pipeline::write_calibration(args.out_dir, config, r);

  const cm::Calibration& cal = r.calibration;
  const pipeline::StageReport fit = r.report.stage("fitting");
  const double t_im = r.report.stage("im").time_s, t_rec = r.report.stage("reconstructor").time_s;
  const double t_basis = r.report.stage("basis").time_s;
  if (global.json) {
    io::Json j = io::Json::object();
    j["calibration"] = args.out_dir;
    j["config_hash"] = io::config_hash(config);
    j["calibration_hash"] = hash;
    j["n_signals"] = cal.n_signals();
    j["n_vdm"] = cal.n_vdm();
    j["n_act"] = cal.n_act();
    j["n_modes"] = cal.n_modes();
    j["rcond_g"] = fit.rcond;
    j["time_im_s"] = t_im;
    j["time_reconstructor_s"] = t_rec;
    j["time_basis_s"] = t_basis;
    j["time_fitting_s"] = fit.time_s;
    j["time_total_s"] = total.elapsed_s();
    std::cout << io::json_text(j) << "\n";
  } else {
    std::cout << "calibration written to " << args.out_dir << " (config hash " << hash << ")\n"
              << "  IM " << r.extras.v2s->rows() << " signals x " << r.extras.v2s->cols() << " VDM actuators, pupil "
              << calibration::to_string(cal.calibration_pupil) << " [" << t_im << " s]\n"
              << "  reconstructor alpha " << cal.alpha << " [" << t_rec << " s]\n"
              << "  basis " << cal.n_modes() << " modes of " << cal.n_act() << " actuators [" << t_basis << " s]\n"
              << "  fitting alpha_f " << config.fitting.alpha_f << ", rcond(G) " << fit.rcond
              << (r.fitting_symmetrised ? ", G averaged over the 6 rotations" : "") << " [" << fit.time_s << " s]\n";
  }
  return fit.ok() ? cli::kExitOk : cli::kExitNumerical;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<CalibrateArgs>();
  auto* cmd = app.add_subcommand("calibrate", "Compute and store everything that does not depend on the pupil angle");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--out", args->out_dir, "Calibration directory to write")->required();
  cmd->add_option("--pupil", args->pupil, "IM pupil: envelope (rotation-invariant) or actual (default: the configuration's calibration.pupil)");
  cmd->add_option("--rotation-deg", args->rotation_deg,
                  "Pupil angle of an actual-pupil calibration [deg] (default: the configuration's calibration.rotation_deg)");
  cmd->add_option("--angle-table", args->angle_table,
                  "START:STOP:STEP [deg]: an actual-pupil angle table over the fundamental domain (libsrtc/doc/angle_table.md); "
                  "resumes an interrupted build; spreads the entries over the ranks under mpirun")
      ->check(CLI::Validator([](std::string& v) { return cli::angle_problem(v, true, false); }, "", "angle table"));
  cmd->add_option("--imat-cache", args->imat_cache,
                  "Folder of `srtc imat` results: reuse its IM when it was made for the same pupil, wfs, vdm and calibration sections");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_calibrate(*args, global); }); });
});

}  // namespace
