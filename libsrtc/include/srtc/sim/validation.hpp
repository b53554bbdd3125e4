#pragma once
// A validation run: the closed loop (closed_loop.hpp) with the streaming metrics of the metrics
// module and the per-frame time series of the summary sheet, then the pass/fail verdict against
// validation.thresholds (libsrtc/doc/simulation.md).
//
// Time series (one value per frame after the warm-up, on the science residual q_k,
// transmission-weighted over the simulated pupil, global piston removed; the piston, variance
// and plane are the loop's FrameView::science_statistics, computed once per frame and shared
// with the metrics accumulator; only the petal means are computed here):
//   strehl(k)      = exp(-(2 pi sigma_k / lambda_sci)^2)       (Marechal, the wavefront Strehl)
//   tip/tilt(k)    = slope of the weighted least-squares plane q ~ c + t_x x + t_y y, as the
//                    angle of the wavefront [mas]: t [m/m] x 206264806 mas/rad
//   petal(k, p)    = mean of q over petal p minus the mean over the pupil [nm]
//   petal_tt(k, p) = mean over petal p of q - (c + t_x x + t_y y) (the plane above)
//                  = petal(k, p) + mean(q) - (c + t_x x_p + t_y y_p), (x_p, y_p) the petal's
//                    weighted centroid: the tip-tilt-removed petal piston (the gated one)
// Initial petal error (validation.initial_petal_*): the per-petal piston of the injected map and
// of the residual at the end (mean of petal(k, p) over the last kFinalPetalFraction of the
// measured frames, at least one frame), both relative to the pupil mean as petal(k, p); the
// driven petal (largest |initial piston|) is also given against the area-weighted mean of the
// other petals (= the amplitude A of a single-petal error; -> 0 or a multiple of lambda_WFS).
// The summary statistics (Strehl from the long-exposure PSF, TVC, fragments, Zernike) come from
// the metrics module (metrics::MetricsAccumulator) with AOSAT's definitions.
#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "srtc/control/ccs.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/sim/closed_loop.hpp"

namespace srtc::sim {

struct ValidationResult {
  // ---- Run
  int n_frames = 0;                 ///< Frames simulated.
  int warmup_frames = 0;            ///< Frames excluded from the metrics.
  double science_wavelength_m = 0;
  double rotation_deg = 0;          ///< Simulated pupil angle (pupil.rotation_deg + extra) [deg].
  double frames_per_second = 0;     ///< Simulation speed (wall clock).
  FrameProfile profile;
  double frame_period_s = 0;        ///< Loop frame period 1 / wfs.frame_rate_hz [s] (time axes; 0 = unknown).
  double pupil_pixel_m = 0;         ///< Pupil-grid pixel [m] (axes of the maps; 0 = unknown).
  double lambda_over_d_diameter_m = 0;  ///< D of lambda/D (pupil.nominal_diameter_m) [m] (0 = unknown).
  /// Control radius of the WFS, D / (2 subaperture pitch) [lambda/D] (0 = unknown).
  double control_radius_lambda_d = 0;

  // ---- AOSAT metrics (metrics module: PSF, PHS, TVC, FRG, ZRN; doc/metrics.md)
  metrics::MetricsSummary metrics;
  Eigen::ArrayXXd pupil;               ///< Simulated pupil transmission.
  /// Petal labels of the simulated pupil (0 outside, 1..n_petals; what petals.fits holds): the
  /// numbering of petal_piston_nm_t and, through fragment_petal, of the fragments on the sheet.
  Eigen::ArrayXXi petal_labels;
  /// Petal label of each entry of metrics.fragments (geometry::fragment_petals: the label most of
  /// its pixels carry; 0 when none). The metrics number fragments in raster order (AOSAT's,
  /// geometry::label_fragments), the sheet by petal (srtc/geometry/fragments.hpp).
  std::vector<int> fragment_petal;

  // ---- Time series (after the warm-up)
  std::vector<double> strehl_t, tip_mas_t, tilt_mas_t;
  /// [petal][frame]: petal mean of the science residual minus the pupil mean [nm] (AOSAT's
  /// fragment piston, on the geometric petals; a global tip-tilt moves it by the tilt at the
  /// petal's centroid, ~64 nm per mas at full ELT scale).
  std::vector<std::vector<double>> petal_piston_nm_t;
  /// [petal][frame]: the same with the pupil-wide tip-tilt plane (weighted least squares, the one
  /// of tip_mas_t / tilt_mas_t) removed first [nm]: the METIS study's "tip-tilt removed" petal
  /// piston, the gated quantity.
  std::vector<std::vector<double>> petal_piston_tt_removed_nm_t;
  std::vector<double> ccs_modes_cut_t;                ///< Modes the CCS cut in each frame.
  std::vector<double> ccs_requested_force_n_t;        ///< Largest requested force of each frame [N].
  Eigen::VectorXd modal_variance_nm2;                 ///< Residual variance per mode [nm^2].
  /// Mean open-loop (turbulence) rms over the measured frames [nm].
  double open_loop_rms_nm = 0;

  // ---- Petal pistons at the start and the end (see the top of this file; n_petals values)
  std::vector<double> initial_petal_piston_nm;  ///< Of the injected initial petal error (0 without one).
  std::vector<double> final_petal_piston_nm;    ///< Of the science residual over the last frames.
  int driven_petal = 0;                  ///< Petal label with the largest |initial piston| (0 = none).
  double driven_petal_initial_nm = 0.0;  ///< Its initial piston minus the mean of the other petals [nm].
  double driven_petal_final_nm = 0.0;    ///< Its final piston minus the mean of the other petals [nm].

  // ---- CCS
  control::CcsCounters ccs;

  // ---- M4 actuators and modal commands (after the warm-up; what the CCS applied, so with
  //      ccs.enabled false or ccs.cut_modes false the forces are those the requests need)
  Eigen::VectorXd actuator_position_rms_m;  ///< rms over frames of x_i [m of surface] (n_act).
  Eigen::VectorXd actuator_position_max_m;  ///< max over frames of |x_i| [m] (n_act).
  Eigen::VectorXd actuator_force_rms_n;     ///< rms over frames of f_i = (K x)_i [N] (n_act).
  Eigen::VectorXd actuator_force_max_n;     ///< max over frames of |f_i| [N] (n_act).

  // ---- Warm-up (divergence check: residual rms / turbulence rms per frame, frames
  //      open_loop_frames + kWarmupGraceFrames .. warmup_frames-1; a non-finite residual counts
  //      as infinite; warmup_worst_frame -1 when no frame was checked)
  double warmup_max_residual_ratio = 0.0;
  int warmup_worst_frame = -1;

  // ---- Verdict
  ThresholdOptions thresholds;        ///< The thresholds applied (0 = that check disabled).
  bool passed = true;
  std::vector<std::string> failures;  ///< One line per failed threshold.

  /// sqrt(mean_k petal_tt(k, p)^2) of each petal over the measured frames [nm], petal 1 first
  /// (tip-tilt removed: petal_piston_tt_removed_nm_t).
  std::vector<double> petal_piston_rms_nm() const;
  /// sqrt(mean_k petal(k, p)^2) of each petal with the global tip-tilt left in
  /// (petal_piston_nm_t) [nm]; reported beside the gated value, not gated.
  std::vector<double> petal_piston_with_tt_rms_nm() const;
  /// Worst petal: max_p sqrt(mean_k petal_tt(k, p)^2) over the measured frames [nm], the rms over
  /// time of the tip-tilt-removed petal piston (geometric petals, static part included) -- what
  /// thresholds.max_petal_piston_nm gates. Not the fragments' temporal standard deviation
  /// (metrics.fragments, AOSAT's frg), which is blind to a static petal error and to petals the
  /// sampled pupil does not separate; not the piston with the tip-tilt in, which counts the TT
  /// jitter (gated on its own) a second time.
  double max_petal_piston_rms_nm() const;
};

/// Warm-up frames after the closure (validation.open_loop_frames) not checked for divergence:
/// the loop has not acted yet (delay) or is closing.
inline constexpr int kWarmupGraceFrames = 10;
/// Fraction of the measured frames, at the end, over which final_petal_piston_nm is averaged.
inline constexpr double kFinalPetalFraction = 0.1;

/// Applies the thresholds (0 = disabled) to a result: sets passed and failures.
void apply_thresholds(const ThresholdOptions& thresholds, ValidationResult& result);

/// Progress: frames done, total.
using FrameProgress = std::function<void(long done, long total)>;

/// Runs options.n_frames frames of the loop, accumulates the metrics (metrics_options, with
/// wavelength_m replaced by options.science_wavelength_m) after options.warmup_frames, fills the
/// result and applies the thresholds. `dump` (optional) is called with every science
/// residual after the warm-up (e.g. to write the residual cube) [m].
ValidationResult run_validation(ClosedLoop& loop, const SimOptions& options,
                                const metrics::MetricsOptions& metrics_options,
                                const std::function<void(const geometry::Map&)>& dump = {},
                                const FrameProgress& progress = {});

/// One run of a multi-seed validation.
struct SeedRun {
  int atmosphere_seed = 0;
  int noise_seed = 0;
  ValidationResult result;
};

/// Min, max, mean and standard deviation (population) of one figure over the runs.
struct Spread {
  double min = 0, max = 0, mean = 0, std = 0;
};
Spread spread_of(const std::vector<double>& values);

/// A validation under options.n_seeds atmosphere and noise seeds (SimOptions::n_seeds).
struct MultiSeedValidation {
  std::vector<SeedRun> runs;
  int worst = 0;                      ///< Index of the run with the lowest strehl_peak.
  bool passed = true;                 ///< Every run passed.
  std::vector<std::string> failures;  ///< Each run's failures, prefixed with its seeds.
  Spread strehl_peak, max_petal_piston_rms_nm, tt_jitter_wf_mas, wavefront_rms_nm;
};

/// Runs run_validation on a fresh ClosedLoop for each seed pair k = 0..options.n_seeds-1:
/// inputs.atmosphere.seed + k and options.noise_seed + k (inputs.noise_seed is replaced).
/// on_run (optional) is called after each run (to write its sheet); progress counts the frames
/// of all runs.
MultiSeedValidation run_validation_seeds(const LoopInputs& inputs, const SimOptions& options,
                                         const metrics::MetricsOptions& metrics_options,
                                         const std::function<void(const SeedRun&)>& on_run = {},
                                         const FrameProgress& progress = {});

}  // namespace srtc::sim
