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
/// Writes DIR/summary.txt, DIR/summary.json and the plots (psf.png, residual_map.png,
/// strehl.png, tiptilt.png, petal_piston.png, modal_variance.png, tvc.png); creates DIR. Returns
/// the paths written. Plots that have no data (e.g. no modal residuals) are skipped.
std::vector<std::string> write_summary(const std::string& dir, const sim::ValidationResult& result,
                                       const Json& run = Json::object());

}  // namespace srtc::io
