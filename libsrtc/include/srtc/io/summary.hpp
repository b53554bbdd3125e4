#pragma once
// The validation summary sheet (srtc validate): summary.txt (human), summary.json (machine, the
// keys of `srtc analyze` plus the CCS counters, the time series and the verdict) and PNG plots
// through io/plot.hpp. Key list and units: libsrtc/doc/readme/validate.md.
#include <string>
#include <vector>

#include "srtc/io/json.hpp"
#include "srtc/sim/validation.hpp"

namespace srtc::io {

/// The summary as JSON. `run` (an object) is merged in under "run" (configuration hash, CM file,
/// provenance...).
Json summary_json(const sim::ValidationResult& result, const Json& run = Json::object());
/// The summary as text (one metric per line, units in the names, verdict last).
std::string summary_text(const sim::ValidationResult& result, const Json& run = Json::object());
/// Writes DIR/summary.txt, DIR/summary.json, DIR/actuators.fits, DIR/petals.fits (the petal
/// labels of the simulated pupil: the numbering of the fragments and petals in the text, the JSON
/// and the plots) and the plots: psf.png (log PSF, mas), residual_map.png (temporal rms of the
/// residual [nm], axes in m), residual_mean_map.png, strehl.png, tiptilt.png, petal_piston.png
/// (time axes in s, threshold lines), modal_variance.png, tvc.png (against lambda/D, control
/// radius marked), zernike.png, fragments.png (piston, tip, tilt per petal) and the one-page
/// sheet sheet.png / sheet.pdf (KPPs, thresholds and CCS counters with the main plots); creates
/// DIR. Returns the paths written. Plots that have no data (e.g. no modal residuals) are skipped.
std::vector<std::string> write_summary(const std::string& dir, const sim::ValidationResult& result,
                                       const Json& run = Json::object());

/// The plots of `srtc analyze` into DIR (created): those of write_summary that `result` has data
/// for (metrics, science_wavelength_m, frame_period_s, pupil_pixel_m, lambda_over_d_diameter_m,
/// control_radius_lambda_d; no time series, no verdict). Returns the paths written.
std::vector<std::string> write_analysis_plots(const std::string& dir, const sim::ValidationResult& result,
                                              const std::string& title);

}  // namespace srtc::io
