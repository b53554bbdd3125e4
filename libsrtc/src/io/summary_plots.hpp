#pragma once
// Private: the PNG plots of the validation summary sheet (through io/plot.hpp).
#include <string>
#include <vector>

#include "srtc/sim/validation.hpp"

namespace srtc::io {

/// Writes the plots of the summary sheet into dir; returns the paths written.
std::vector<std::string> write_summary_plots(const std::string& dir, const sim::ValidationResult& result);

}  // namespace srtc::io
