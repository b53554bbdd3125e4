#pragma once
// The closed-loop simulation of a CM set up from a configuration (issue 13): what `srtc validate`,
// `srtc sweep`, the tests' small loop and the Python module hand to sim::ClosedLoop and
// sim::run_validation. The loop physics is in sim (closed_loop.hpp, scenarios.hpp: the Zernike
// and water-vapour NCPA synthesis, vibrations, initial petal error); this header only chooses its
// inputs from the configuration's sections and the CM. Not for the real-time path.
#include <Eigen/Core>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/validation.hpp"
#include "srtc/sim/vibrations.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::pipeline {

/// A CM as the loop uses it: modal s2m (a zonal CM already converted, cm::modal_from_zonal), its
/// m2c and valid subapertures, with what its file said of itself.
struct LoopCm {
  Eigen::MatrixXf s2m;                    ///< n_modes x n_signals.
  Eigen::MatrixXf m2c;                    ///< n_act x n_modes.
  wfs::BoolMap valid_subapertures;        ///< Empty: make_loop_inputs recomputes the calibration's set.
  std::optional<double> rotation_deg;     ///< Pupil angle the CM was made for (extra to pupil.rotation_deg) [deg].
  std::optional<double> zonal_residual;   ///< A zonal CM: ||m2c s2m - s2c|| / ||s2c|| of its modal form.
  std::string calibration_hash;           ///< The calibration the CM was made from (its provenance).
};

/// Reads a CM file of `srtc cm` (.h5 or .fits) for the loop. m2c: the CM's own (float32 dataset of
/// the HDF5 file, or <stem>_m2c.fits beside a FITS CM, checked against the CM's M2CHASH), else the
/// m2c of an HDF5 file in calibration_dir; valid subapertures: the CM's own, else the calibration's
/// (else empty). A zonal CM comes back in modes. IoError when no m2c is found or the shapes disagree.
LoopCm load_loop_cm(const std::string& cm_path, const std::string& calibration_dir = "");

/// Where the simulated pupil angle came from.
enum class RotationSource {
  kOption,      ///< LoopOptions::rotation_deg (the command line).
  kCm,          ///< The CM's own angle.
  kValidation,  ///< validation.rotation_deg of the configuration.
};

struct LoopOptions {
  /// Simulated pupil angle added to pupil.rotation_deg [deg]; nothing: the CM's angle, else
  /// validation.rotation_deg.
  std::optional<double> rotation_deg;
  /// A more regularised CM for the first validation.initial_cm_frames frames (same shape as the CM).
  std::optional<Eigen::MatrixXf> s2m_initial;
  /// Folder the configuration's relative paths start from (validation.ncpa_fits); "" = as given.
  std::string config_dir;
  void validate(Problems& problems, std::string_view prefix = "loop") const;
};

struct LoopSetup {
  sim::LoopInputs inputs;
  RotationSource rotation_source = RotationSource::kValidation;
};

/// The loop inputs of config's sections and cm:
///  - pupil, wfs (noise as configured), atmosphere, controller, ccs as configured;
///  - the TRUE M4: m4 with validation.true_m4_coupling when > 0, the mis-registration of
///    m4_misregistration (validation.use_config_misregistration) or validation.m4_misregistration;
///  - the pupil angle: options.rotation_deg, else the CM's, else validation.rotation_deg;
///  - s2m, m2c and the valid subapertures of cm (recomputed when cm has none: the PWFS on the
///    calibration pupil, a deterministic function of the configuration);
///  - validation.ncpa_fits (nm on the PWFS pupil grid, read as OPD ncpa = map / 1e9 m), then the
///    scenarios of sim::apply_scenarios (Zernike / water-vapour NCPA, initial petal error, vibrations);
///  - validation.lwe_fits (read_lwe_cube) and validation.windshake_psd (read_windshake_psd_csv).
/// Throws IoError for an NCPA map of the wrong size and DimensionMismatch for an initial CM of
/// another shape.
LoopSetup make_loop_inputs(const io::Config& config, const LoopCm& cm, const LoopOptions& options = {});

/// validation.lwe_fits: the FITS cube (primary HDU, NAXIS3 = n_z frames of n_y x n_x OPD [m],
/// finite), each frame resampled to the n x n pupil grid (sim::resample_bilinear) when its size
/// differs. IoError naming validation.lwe_fits for an unreadable file, a non-finite pixel or a
/// cube of another shape (not 3-D, no frame).
std::vector<geometry::Map> read_lwe_cube(const std::string& path, int n);

/// validation.windshake_psd: a CSV file of the one-sided tilt PSD per axis. Lines starting with
/// '#' and blank lines are skipped, and so is a first line that is not numbers (a header); every
/// other line is `frequency_hz, psd_x` or `frequency_hz, psd_x, psd_y` ([Hz], [mas^2/Hz] of
/// image motion on sky; two columns: the same PSD on y), all lines with the same number of
/// columns. Returned in rad^2/Hz. IoError naming validation.windshake_psd and the line for a
/// file it cannot read or a line that is not 2 or 3 numbers; the values' rules are
/// sim::validate_windshake_psd's (ConfigError).
sim::WindShakePsd read_windshake_psd_csv(const std::string& path);

/// The metrics options of a validation of config (`srtc validate`, the Python module): the metrics
/// module's defaults with the AOSAT block on (the sheet's `aosat` block, AOSAT's definitions).
metrics::MetricsOptions validation_metrics_options(const io::Config& config);

/// What a validation sheet says of where its inputs and output are (each "" when not recorded).
struct ValidationFiles {
  std::string config_path;  ///< The configuration file.
  std::string cm_path;      ///< The CM file.
  std::string out_dir;      ///< The sheet's folder.
  /// How the caller names LoopOptions::rotation_deg (rotation_source of a kOption angle):
  /// "--rotation-deg" for the CLI, "rotation_deg" for the Python module.
  std::string rotation_option = "rotation_deg";
  /// Inputs accepted although made for another configuration (--force-foreign), one line each.
  std::vector<std::string> foreign_inputs;
};

/// The text of a rotation source as the sheet records it: files.rotation_option, "the CM's angle"
/// or "validation.rotation_deg".
std::string rotation_source_text(RotationSource source, const ValidationFiles& files);

/// The run record of a validation sheet (io::write_summary's `run`, summary.json "run"), the same
/// for `srtc validate` and the Python module, keys in this order: config, config_hash, cm,
/// magnitude, noise, frame_rate_hz, rotation_deg, rotation_source, cm_kind (modal or zonal),
/// zonal_span_residual (a zonal CM), out_dir, calibration_hash (io::calibration_hash(config)),
/// foreign_inputs (when any). Paths that are "" are left out.
io::Json validation_record(const io::Config& config, const LoopCm& cm, const LoopSetup& setup, const ValidationFiles& files);

/// record with the loop's sizes added (n_modes, n_signals, n_actuators): a single-seed sheet.
io::Json with_loop_sizes(io::Json record, const sim::ClosedLoop& loop);

/// Writes the science residual cube of a single-seed validation (`srtc validate --dump-residuals
/// FILE`, the Python module's validate(dump_residuals=FILE)): `path` (cube_nm in nm, one plane per
/// frame after the warm-up along NAXIS3, float32; BUNIT 'nm', PIXSCALE [m] of the PWFS pupil grid,
/// WAVELEN (validation.science_wavelength_m), FRATE (wfs.frame_rate_hz), WARMUP, and the
/// provenance of config with config_path, cm_path and rotation_deg) and `<path without
/// extension>_pupil.fits` (the loop's pupil transmission, BUNIT '1', PIXSCALE), atomically (inside
/// the caller's io::CommitGroup when there is one). Returns the record keys of the sheet:
/// dump_residuals, dump_pupil, pixel_scale_m.
io::Json write_residual_dump(const std::string& path, const std::vector<Eigen::ArrayXXd>& cube_nm,
                             const geometry::Map& pupil, const io::Config& config, double rotation_deg,
                             const std::string& config_path, const std::string& cm_path);

/// A multi-seed validation as a sheet (`srtc validate --seeds N`, the Python module's
/// validate(seeds=N)).
struct MultiSeedSheet {
  sim::MultiSeedValidation validation;  ///< Every run.
  sim::ValidationResult sheet;          ///< The worst run's (lowest Strehl) figures, the verdict of all runs.
  io::Json record;                      ///< The sheet's run record (below).
};

/// Runs sim::run_validation_seeds (options.n_seeds seed pairs: inputs.atmosphere.seed + k,
/// options.noise_seed + k; the metrics of validation_metrics_options(config)) and makes its sheet:
/// record = `record` plus n_seeds, seeds (one row per run: atmosphere_seed, noise_seed,
/// strehl_peak, max_petal_piston_rms_nm, tt_jitter_wf_mas, wavefront_rms_nm,
/// warmup_max_residual_ratio, passed and, with an out_dir, summary_dir), spread (min / max / mean /
/// std of strehl_peak, max_petal_piston_rms_nm, tt_jitter_wf_mas, wavefront_rms_nm),
/// worst_atmosphere_seed, worst_noise_seed. With a non-empty out_dir each run's sheet is written
/// to out_dir/seed_<atmosphere>_<noise>/ as it ends and the worst-run sheet to out_dir
/// (io::write_summary); "" writes nothing.
MultiSeedSheet run_multi_seed_sheet(const io::Config& config, const sim::LoopInputs& inputs,
                                    const sim::SimOptions& options, const io::Json& record, const std::string& out_dir,
                                    const sim::FrameProgress& progress = {});

/// A single-seed validation (`srtc validate`, the Python module's validate()): one ClosedLoop
/// of `inputs`, sim::run_validation with the validation metrics, the residual cube collected
/// (nm, the measured frames) and written by write_residual_dump when dump_path is not empty.
struct SingleSeedSheet {
  sim::ValidationResult result;
  io::Json record;  ///< record + with_loop_sizes + the dump's keys.
};

/// Writes nothing but the dump (inside the caller's io::CommitGroup when there is one); the
/// caller writes the sheet (io::write_summary) and commits. dump_config_path and dump_cm_path
/// are the provenance keys of the dump's header (empty: not recorded).
SingleSeedSheet run_single_seed_sheet(const io::Config& config, const sim::LoopInputs& inputs,
                                      const sim::SimOptions& options, const io::Json& record,
                                      const std::string& dump_path, const std::string& dump_config_path,
                                      const std::string& dump_cm_path, const sim::FrameProgress& progress = {});

}  // namespace srtc::pipeline
