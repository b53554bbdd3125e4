#pragma once
// Options of the modulated pyramid WFS (section `wfs:` of the configuration).
// OWNER: the wfs module. The subaperture grid (geometry::WfsGridOptions) is visited inline so its
// keys appear directly under `wfs:` (e.g. wfs.n_subapertures).
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/geometry/wfs_grid.hpp"

namespace srtc::wfs {

struct PyramidOptions {
  geometry::WfsGridOptions grid;
  double wavelength_m = 2.2e-6;  ///< WFS wavelength (K band) [m].
  double frame_rate_hz = 1000.0; ///< Loop / frame rate [Hz].

  template <class V>
  void visit_fields(V& v) {
    grid.visit_fields(v);
    v.field("wavelength_m", wavelength_m, "WFS wavelength [m].");
    v.field("frame_rate_hz", frame_rate_hz, "WFS frame rate [Hz].");
  }
  void validate(Problems& problems, const std::string& path) const {
    grid.validate(problems, path);
    check_greater(problems, join_path(path, "wavelength_m"), wavelength_m, 0.0);
    check_greater(problems, join_path(path, "frame_rate_hz"), frame_rate_hz, 0.0);
  }
};

}  // namespace srtc::wfs
