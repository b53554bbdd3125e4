#pragma once
// Private: the streaming metrics of a validation run (fed one science residual per frame after
// the warm-up), filling ValidationResult's AOSAT quantities at the end.
#include <memory>

#include "srtc/geometry/grid.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/validation.hpp"

namespace srtc::sim {

class MetricsBridge {
 public:
  MetricsBridge(const ClosedLoop& loop, const SimOptions& options);
  ~MetricsBridge();
  /// One science residual [m] on the loop's grid.
  void add(const geometry::Map& residual_m);
  /// Writes the summary statistics, the long-exposure PSF and the TVC into r.
  void finish(ValidationResult& r);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace srtc::sim
