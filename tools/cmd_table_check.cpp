// `srtc table-check CONFIG --calibration DIR --rotation-deg A[,B,...]`: how good an angle table is
// at angles between its entries. At each angle it computes the exact IM on the table's index sets
// (one actual-pupil IM), the interpolated IM of the table and the nearest entry's, and reports
//   ||G_interp - G_exact||_F / ||G_exact||_F  (and the nearest entry's)
//   the static error of the MMSE reconstructor of each on the EXACT sensor: the rms OPD error over
//   the actual pupil at the angle, piston removed (reconstruction::static_error)
// so that the step of a table can be chosen against a recalibration (libsrtc/doc/angle_table.md).
#include <Eigen/Core>
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>

#include "cli_common.hpp"
#include "srtc/atmos/von_karman.hpp"
#include "srtc/calibration/angle_table.hpp"
#include "srtc/cm/table_reconstructor.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/core/units.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"

namespace {
using namespace srtc;

struct TableCheckArgs {
  std::string config_path, calibration_dir;
  std::vector<double> angles_deg;
};

int run_table_check(const TableCheckArgs& args, cli::GlobalOptions& global) {
  const io::Config config = io::load_config(args.config_path);
  const io::CalibrationFile file = io::read_calibration(args.calibration_dir);
  const cm::Calibration& cal = file.calibration;
  const io::CalibrationExtras& extras = file.extras;
  cli::check_input_provenance("--calibration " + args.calibration_dir, io::calibration_hash(config), cal.config_hash, false);
  auto table = std::make_shared<const cm::AngleTable>(io::angle_table(args.calibration_dir, cal, extras));
  const std::string dir = args.calibration_dir;
  cm::TableReconstructor rec(table, [table, dir](int i) { return io::read_table_entry(dir, table->angles_deg[i], table->hash); });

  // The table's sets, rebuilt from the configuration and checked against the stored ones.
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  io::Config cfg = config;
  cfg.calibration.pupil = calibration::CalibrationPupil::kTable;
  const geometry::Map union_pupil = calibration::calibration_pupil(cfg.pupil, wfs_grid, cfg.calibration);
  const dm::VirtualDm vdm(wfs_grid, union_pupil, config.vdm);
  const std::vector<int>& grid_indices = extras.table->vdm_grid_indices;
  if (std::vector<int>(vdm.valid_indices().begin(), vdm.valid_indices().end()) != grid_indices)
    throw ConfigError("table-check: the VDM set of the configuration differs from the table's (another srtc version?)");
  std::vector<int> columns(vdm.n_valid());
  for (int j = 0; j < vdm.n_valid(); ++j) columns[j] = j;
  const wfs::BoolMap valid = extras.valid_subapertures->array() > 0.5;
  geometry::PupilOptions pupil0 = config.pupil;
  pupil0.rotation_deg = 0.0;
  Eigen::MatrixX2d positions(columns.size(), 2);
  for (size_t j = 0; j < columns.size(); ++j) positions.row(j) = vdm.position_m(columns[j]).transpose();
  const double r0_los_m = atmos::r0_at_zenith(config.atmosphere.r0_zenith_m(), config.atmosphere.zenith_deg);
  const Eigen::MatrixXd cv = reconstruction::vdm_covariance(positions, r0_los_m, config.atmosphere.L0_m);

  io::Json rows = io::Json::array();
  for (double deg : args.angles_deg) {
    const double theta = config.pupil.rotation_deg + deg;
    Timer t;
    const calibration::TableEntry exact = calibration::compute_table_entry(pupil0, theta, wfs_grid, config.wfs, valid, vdm,
                                                                           columns, config.calibration);
    const double t_exact = t.elapsed_s();
    const cm::TableEntryAt interp_at = rec.entry_at(theta), near_at = rec.entry_at(theta, true);
    const calibration::TableEntry& interp = interp_at.entry;
    const calibration::TableEntry& near = near_at.entry;
    const cm::TableUse& use = interp_at.use;
    const cm::TableUse& use_near = near_at.use;
    auto solve = [&](const calibration::TableEntry& e) {
      // The same solve as srtc cm (single-precision triangular solves by default).
      const cm::TableSolve solved = rec.solve(e);
      if (!solved.report.ok()) throw NumericalError("table-check: MMSE failed: " + solved.report.message);
      return Eigen::MatrixXd(solved.s2v.cast<double>());
    };
    const geometry::Map pupil = geometry::ElPupil(pupil0).rotated(theta).sample(wfs_grid.pupil_grid());
    const Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(pupil.data(), pupil.size());
    const Eigen::MatrixXd exact_v2s = exact.v2s.cast<double>();
    auto err = [&](const Eigen::MatrixXd& s2v) {
      return reconstruction::static_error(s2v, exact_v2s, cv, exact.noise_variance, cal.v2p, w);
    };
    const double g_norm = exact.v2s.norm();
    const double im_interp = (interp.v2s - exact.v2s).norm() / g_norm;
    const double im_near = (near.v2s - exact.v2s).norm() / g_norm;
    const reconstruction::StaticError e_exact = err(solve(exact));
    const reconstruction::StaticError e_interp = err(solve(interp));
    const reconstruction::StaticError e_near = err(solve(near));
    // Float against double triangular solves on the exact entry (the table solves in float when
    // the factor's rcond >= reconstruction::kMinRcondSingleSolve).
    t.reset();
    const reconstruction::Reconstructor rd = reconstruction::compute_mmse_with_prior(
        exact_v2s, exact.noise_variance, table->prior_inverse, table->alpha, table->min_rcond);
    const double t_double = t.elapsed_s();
    t.reset();
    const reconstruction::Reconstructor rf = reconstruction::compute_mmse_with_prior(
        exact.v2s, exact.noise_variance, table->prior_inverse, table->alpha, table->min_rcond, 0.0);
    const double t_mixed = t.elapsed_s();
    if (!rd.report.ok() || !rf.report.ok()) throw NumericalError("table-check: MMSE failed: " + rf.report.message);
    const Eigen::MatrixXd s2v_mixed = rf.s2v_f.cast<double>();
    const reconstruction::StaticError e_double = err(rd.s2v);
    const reconstruction::StaticError e_mixed = err(s2v_mixed);
    const bool float_used = rd.report.rcond >= reconstruction::kMinRcondSingleSolve;
    io::Json row = io::Json::object();
    row["rotation_deg"] = deg;
    row["domain_deg"] = use.domain_angle_deg;
    row["mirrored"] = use.mirrored;
    row["entry_lo_deg"] = use.lo_deg;
    row["entry_hi_deg"] = use.hi_deg;
    row["weight"] = use.weight;
    row["nearest_deg"] = use_near.lo_deg;
    row["im_relative_interpolated"] = im_interp;
    row["im_relative_nearest"] = im_near;
    row["static_error_exact_nm"] = e_exact.total_rms_m / units::kNanometre;
    row["static_error_interpolated_nm"] = e_interp.total_rms_m / units::kNanometre;
    row["static_error_nearest_nm"] = e_near.total_rms_m / units::kNanometre;
    row["noise_part_exact_nm"] = e_exact.noise_rms_m / units::kNanometre;
    row["interpolated_over_exact"] = e_interp.total_rms_m / e_exact.total_rms_m;
    row["time_exact_im_s"] = t_exact;
    row["rcond"] = rd.report.rcond;
    row["float_solves_used"] = float_used;
    row["s2v_relative_float_vs_double_solves"] = (s2v_mixed - rd.s2v).norm() / rd.s2v.norm();
    row["static_error_double_solves_nm"] = e_double.total_rms_m / units::kNanometre;
    row["static_error_float_solves_nm"] = e_mixed.total_rms_m / units::kNanometre;
    row["time_mmse_double_solves_s"] = t_double;
    row["time_mmse_float_solves_s"] = t_mixed;
    rows.push_back(row);
    if (!global.json)
      std::cout << "angle " << deg << " deg (domain " << use.domain_angle_deg << (use.mirrored ? ", mirrored" : "")
                << ", entries " << use.lo_deg << "/" << use.hi_deg << " w " << use.weight << "): IM error interpolated "
                << im_interp << ", nearest " << im_near << "; static error exact " << e_exact.total_rms_m / units::kNanometre
                << " nm, interpolated " << e_interp.total_rms_m / units::kNanometre << " nm (x"
                << e_interp.total_rms_m / e_exact.total_rms_m << "), nearest " << e_near.total_rms_m / units::kNanometre << " nm; "
                << "float solves " << e_mixed.total_rms_m / units::kNanometre << " nm vs double " << e_double.total_rms_m / units::kNanometre
                << " nm (rcond " << rd.report.rcond << (float_used ? ": the table solves in float" : ": the table solves in double")
                << ")\n";
  }
  if (global.json) std::cout << srtc::io::json_text(io::Json{{"calibration", args.calibration_dir}, {"angles", rows}}, 2) << "\n";
  return cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<TableCheckArgs>();
  auto* cmd = app.add_subcommand("table-check",
                                 "Accuracy of an angle table between its entries: exact IM vs interpolated and nearest");
  cmd->add_option("config", args->config_path, "Configuration (YAML) the table was made from")->required();
  cmd->add_option("--calibration", args->calibration_dir, "Angle-table calibration directory")->required();
  cmd->add_option("--rotation-deg", args->angles_deg, "Pupil angles to check [deg] (space separated)")->required();
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_table_check(*args, global); }); });
});

}  // namespace
