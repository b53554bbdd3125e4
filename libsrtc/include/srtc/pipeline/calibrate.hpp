#pragma once
// The calibration chain of the CM factory as one library call (issue 13): everything that does
// not depend on the pupil angle, from a configuration to a cm::Calibration ready for
// io::write_calibration, with one report per stage. `srtc calibrate`, `srtc pipeline`, the tests'
// small loop and the Python module all call these functions, so the chain the tests check is the
// chain that ships.
//
// The chain (libsrtc/doc/reconstructor.md, kl_basis.md, fitting.md):
//   1. im             v2s, the PWFS interaction matrix of the VDM on the calibration pupil
//                     (calibration::calibration_pupil: envelope, or the actual pupil at an angle);
//                     reused from an `srtc imat` cache when one matches (io/imat_cache.hpp).
//   2. reconstructor  s2v = (v2s^T C_n^-1 v2s + alpha C_v^-1)^-1 v2s^T C_n^-1 with the von Karman
//                     prior at the line-of-sight r0 (r0_line_of_sight_m).
//   3. basis          the force-aware KL basis m2c of M4 in the M4 frame (pupil at rotation 0) and
//                     its modal variances Lambda, floored (floor_modal_variance).
//   4. fitting        Q = G^-1 m2c^T, G = m2c^T A m2c + alpha_f s Lambda^-1, A averaged over the six
//                     pupil rotations when the sampled pupil is 6-fold symmetric (fitting_symmetry).
// An angle table (calibration.pupil: table, libsrtc/doc/angle_table.md) replaces 1-2 by one
// actual-pupil IM per table angle (written to disk as it goes: resumable, shared over MPI ranks)
// and the reconstructor of the first entry: plan_angle_table + calibrate_angle_table.
//
// Where it sits: above io (it reads the parsed io::Config, the M4 data files through
// io::load_m4, the IM cache and the table entries), below the tools. No function here is on the
// real-time path; all throw srtc::Error subclasses on bad input and return numerical outcomes in
// the report.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/basis/kl_basis.hpp"
#include "srtc/calibration/angle_table.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/progress.hpp"
#include "srtc/core/status.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/provenance.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::parallel {
class Ranks;
}

namespace srtc::pipeline {

/// One stage of a build. A default-constructed report says "not run" (status kNotRun, ok() false),
/// never success: a stage that was skipped, or whose library report was never filled, cannot pass
/// for one that ran.
struct StageReport {
  std::string name;                    ///< "im", "reconstructor", "basis", "fitting", "prior", "table_entries".
  Status status = Status::kNotRun;     ///< Outcome (core/status.hpp); kNotRun until the stage ran.
  std::string message = "not run";     ///< What happened ("" on plain success, the cause otherwise).
  double time_s = 0.0;                 ///< Wall-clock time of the stage [s].
  double rcond = -1.0;                 ///< Reciprocal condition number of its system (-1: the stage has none).
  bool ran() const noexcept { return status != Status::kNotRun; }
  bool ok() const noexcept { return status == Status::kSuccess || status == Status::kIllConditioned; }
};

/// Every stage of a build, in the order they ran.
struct BuildReport {
  std::vector<StageReport> stages;
  double total_time_s = 0.0;
  /// True when there is at least one stage and every stage is ok (an empty report, or one holding
  /// a stage that did not run, is not).
  bool ok() const noexcept;
  /// The stage called name, or a "not run" report of that name when there is none.
  StageReport stage(std::string_view name) const;
};

/// Options of calibrate() and calibrate_angle_table(); the physics is in the io::Config.
struct CalibrateOptions {
  /// Folder of the configuration file: the M4 data files (m4.positions_fits, ...) are relative to it.
  std::string config_dir;
  /// Folder of `srtc imat` results (imat-<hash>.h5) to reuse; "" computes the IM. Envelope and
  /// actual-pupil calibrations only.
  std::string imat_cache_dir;
  /// Calibration hash recorded in the result (cm::Calibration::config_hash); "" uses
  /// io::calibration_hash(config). `srtc calibrate` passes the hash of the configuration as written,
  /// before its command-line overrides, so that `srtc cm CONFIG` finds the same hash.
  std::string calibration_hash;
  ProgressFn progress;  ///< Progress of the IM (may be empty).
  void validate(Problems& problems, std::string_view prefix = "calibrate") const;
};

/// Entries of calibrate_angle_table built and resumed on this rank, and the mean time per built entry.
struct TableEntryCounts {
  int built = 0, resumed = 0;
  double time_per_entry_s = 0.0;
};

/// A calibration ready to be written (write_calibration) and its report.
struct CalibrationResult {
  cm::Calibration calibration;
  io::CalibrationExtras extras;      ///< v2s, kept VDM columns, valid subapertures, reference (and the table).
  basis::ModalBasis basis;           ///< The KL basis of stage 3 (its report: fitting error, forces).
  bool fitting_symmetrised = false;  ///< G averaged over the six rotations (fitting_symmetry found them).
  bool im_from_cache = false;        ///< Stage 1 reused an `srtc imat` file.
  TableEntryCounts table_entries;    ///< Angle tables: this rank's entries.
  BuildReport report;                ///< im, reconstructor, basis, fitting (or prior, reconstructor, basis, fitting).
  /// True on the MPI rank that assembled the calibration (always, serially); false on the others
  /// of an angle-table build, whose result holds only their entries' report.
  bool assembled = true;
};

/// Envelope or actual-pupil calibration (stages 1-4). config.calibration.pupil must not be kTable
/// (InvalidArgument). Throws NumericalError when the reconstructor or the basis fails; a fitting
/// whose G is ill-conditioned is returned with that status in report.stage("fitting").
CalibrationResult calibrate(const io::Config& config, const CalibrateOptions& options = {});

/// The plan of an angle table: what calibrate_angle_table computes, known before any IM.
struct TablePlan {
  std::vector<double> angles_deg;          ///< Table angles in the fundamental domain.
  calibration::AngleSymmetry symmetry;     ///< What detect_symmetry found on the pupil at rotation 0.
  wfs::BoolMap valid;                      ///< Fixed valid subapertures (union over angles, mirror-symmetrised).
  std::shared_ptr<const dm::VirtualDm> vdm;  ///< VDM of the union pupil; every valid actuator is a column.
  std::vector<int> columns;                ///< 0..n_valid-1.
  std::vector<int> grid_indices;           ///< Grid index of each column.
  std::string table_hash;                  ///< Identifies the index sets (16 hex digits).
  double step_deg = 0.0;
};

/// The table's angles, symmetry and fixed index sets for config (its calibration.table_* keys;
/// table_stop_deg < 0: the end of the fundamental domain). calibration_hash as in
/// CalibrateOptions ("" = io::calibration_hash(config)). Throws when a mirror table's index sets
/// are not mirror-symmetric.
TablePlan plan_angle_table(const io::Config& config, const std::string& calibration_hash = "");

/// The table of plan: every entry's actual-pupil IM (calibration::compute_table_entry) written to
/// out_dir as it is built and skipped when already there (resume), the entries shared over ranks
/// (nullptr: serial); then, on the root rank, the IM symmetry check, the prior C_v^-1, the
/// reconstructor of the first entry, stages 3-4, and the calibration with its table description.
/// report stages: table_entries (message: built / resumed counts), prior, reconstructor, basis, fitting.
CalibrationResult calibrate_angle_table(const io::Config& config, const TablePlan& plan, const std::string& out_dir,
                                        const CalibrateOptions& options = {}, parallel::Ranks* ranks = nullptr);

/// Provenance of a calibration file: alpha, alpha_f, calibration_pupil, calibration_rotation_deg
/// (or table_hash), fitting_symmetrised, under io::config_hash(config).
io::Provenance calibration_provenance(const io::Config& config, const CalibrationResult& result);

/// io::write_calibration(dir, result.calibration, calibration_provenance(config, result), result.extras).
void write_calibration(const std::string& dir, const io::Config& config, const CalibrationResult& result);

// --- The pieces of the chain, exposed for the tests and for callers that build their own. ---

/// r0 along the line of sight at 500 nm [m]: r0_los = r0_zenith cos(z)^(3/5) (atmos::r0_at_zenith).
double r0_line_of_sight_m(const atmos::AtmosphereOptions& atmosphere);

/// Lambda_floored(i) = max(Lambda(i), min{Lambda(j) : Lambda(j) > 0}) (1 when no Lambda is positive):
/// a mode with no turbulent variance (invisible in the pupil) cannot be regularised by Lambda^-1,
/// so it gets the smallest positive variance. variance_m2: n_modes [m^2].
Eigen::VectorXd floor_modal_variance(const Eigen::VectorXd& variance_m2);

/// Two sampled pupil maps are the same under rotation when they differ by less than this
/// transmission anywhere (round-off of the analytic coverage).
inline constexpr double kSymmetryTolerance = 1e-9;

/// The actuator permutations of the six 60-degree rotations of M4 (dm::M4::rotation_permutation)
/// when the fitting may average A over them: M4 has 6 petals, its layout is the analytic one
/// (measured_layout false: no m4.positions_fits) and the pupil at rotation 0 sampled on grid equals
/// itself rotated by 60 deg within kSymmetryTolerance. Empty otherwise (no averaging).
std::vector<std::vector<int>> fitting_symmetry(const geometry::ElPupil& pupil0, const geometry::SquareGrid& grid,
                                               const dm::M4& m4, bool measured_layout);

/// The columns kept of v2p (N_pix x n): v2p(:, kept[j]) for j = 0..kept.size()-1.
Eigen::SparseMatrix<double> kept_columns(const Eigen::SparseMatrix<double>& v2p, const std::vector<int>& kept);

/// Stages 3-4: the force-aware KL basis of M4 (config.basis, r0 along the line of sight, L0) in the
/// M4 frame (the actual pupil at rotation 0 on grid), its floored variances and the fitting cache.
struct AngleFreePart {
  basis::ModalBasis basis;
  Eigen::VectorXd lambda;             ///< floor_modal_variance(basis.variance_m2).
  fitting::FittingCache fitting;
  bool symmetrised = false;
  StageReport basis_report, fitting_report;
};
/// Throws NumericalError when the basis fails.
AngleFreePart angle_free_part(const io::Config& config, const std::string& config_dir, const geometry::SquareGrid& grid);

}  // namespace srtc::pipeline
