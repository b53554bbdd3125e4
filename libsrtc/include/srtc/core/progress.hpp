#pragma once
// Progress reporting for long computations. Library code calls the callback with the fraction
// done; the CLI renders it with an ETA on stderr (only on a terminal or with --progress).
#include <functional>
#include <string_view>

namespace srtc {

/// progress(stage, fraction in [0, 1]). May be empty. Called from the calling thread only.
using ProgressFn = std::function<void(std::string_view stage, double fraction)>;

inline void report_progress(const ProgressFn& fn, std::string_view stage, double fraction) {
  if (fn) fn(stage, fraction);
}

}  // namespace srtc
