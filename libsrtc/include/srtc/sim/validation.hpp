#pragma once
// A validation run: the closed loop (closed_loop.hpp) with the streaming metrics of the metrics
// module and the per-frame time series of the summary sheet, then the pass/fail verdict against
// validation.thresholds (libsrtc/doc/simulation.md).
//
// Time series (one value per frame after the warm-up; cheap, computed here on the science
// residual q_k, transmission-weighted over the simulated pupil, global piston removed):
//   strehl(k)      = exp(-(2 pi sigma_k / lambda_sci)^2)       (Marechal, the wavefront Strehl)
//   tip/tilt(k)    = slope of the weighted least-squares plane q ~ c + t_x x + t_y y, as the
//                    angle of the wavefront [mas]: t [m/m] x 206264806 mas/rad
//   petal(k, p)    = mean of q over petal p minus the mean over the pupil [nm]
// The summary statistics (Strehl from the long-exposure PSF, TVC, fragments, Zernike) come from
// the metrics module with AOSAT's definitions.
#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "srtc/control/ccs.hpp"
#include "srtc/sim/closed_loop.hpp"

namespace srtc::sim {

/// Per-fragment statistics (FRG), AOSAT definitions (metrics module).
struct FragmentSummary {
  double piston_mean_nm = 0, piston_rms_nm = 0;
  double tip_mean_mas = 0, tip_rms_mas = 0, tilt_mean_mas = 0, tilt_rms_mas = 0;
  int n_pixels = 0;
};

/// Temporal variance contrast versus separation (no coronagraph and ideal coronagraph).
struct TvcCurves {
  std::vector<double> separation_arcsec;
  std::vector<double> nocor_mean, nocor_min, nocor_max;
  std::vector<double> icor_mean, icor_min, icor_max;
  std::vector<double> raw_contrast;  ///< Radial mean of the long-exposure PSF / its peak.
};

struct ValidationResult {
  // ---- Run
  int n_frames = 0;                 ///< Frames simulated.
  int warmup_frames = 0;            ///< Frames excluded from the metrics.
  double science_wavelength_m = 0;
  double rotation_deg = 0;          ///< Simulated pupil angle (pupil.rotation_deg + extra) [deg].
  double frames_per_second = 0;     ///< Simulation speed (wall clock).
  FrameProfile profile;

  // ---- AOSAT metrics (metrics module)
  double strehl_peak = 0;           ///< Long-exposure PSF peak / perfect PSF peak.
  double strehl_wavefront = 0;      ///< Mean over frames of exp(-sigma^2).
  double tt_jitter_psf_mas = 0, tt_q90_psf_mas = 0;
  double tt_jitter_wf_mas = 0, tt_q90_wf_mas = 0;
  double wavefront_rms_nm = 0;      ///< Mean over frames of the wavefront rms.
  std::vector<FragmentSummary> fragments;
  std::vector<double> zernike_mean_nm, zernike_rms_nm;  ///< Noll order from j = 1.
  TvcCurves tvc;

  // ---- Images
  Eigen::ArrayXXd long_exposure_psf;   ///< Normalised to the perfect PSF's peak (psf_size^2).
  double psf_pixel_mas = 0;            ///< PSF pixel [mas].
  Eigen::ArrayXXd mean_residual_nm;    ///< Mean science residual over frames [nm] (0 outside the pupil).
  Eigen::ArrayXXd pupil;               ///< Simulated pupil transmission.

  // ---- Time series (after the warm-up)
  std::vector<double> strehl_t, tip_mas_t, tilt_mas_t;
  std::vector<std::vector<double>> petal_piston_nm_t;  ///< [petal][frame]
  Eigen::VectorXd modal_variance_nm2;                 ///< Residual variance per mode [nm^2].
  /// Mean open-loop (turbulence) rms over the measured frames [nm].
  double open_loop_rms_nm = 0;

  // ---- CCS
  control::CcsCounters ccs;

  // ---- Verdict
  bool passed = true;
  std::vector<std::string> failures;  ///< One line per failed threshold.

  /// Largest piston rms over the fragments [nm].
  double max_petal_piston_rms_nm() const;
};

/// Applies the thresholds (0 = disabled) to a result: sets passed and failures.
void apply_thresholds(const ThresholdOptions& thresholds, ValidationResult& result);

/// Progress: frames done, total.
using FrameProgress = std::function<void(long done, long total)>;

/// Runs options.n_frames frames of the loop, accumulates the metrics after options.warmup_frames,
/// fills the result and applies the thresholds. `dump` (optional) is called with every science
/// residual after the warm-up (e.g. to write the residual cube) [m].
ValidationResult run_validation(ClosedLoop& loop, const SimOptions& options,
                                const std::function<void(const geometry::Map&)>& dump = {},
                                const FrameProgress& progress = {});

}  // namespace srtc::sim
