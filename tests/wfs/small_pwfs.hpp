#pragma once
// The small pyramid sensor of the wfs tests: 12 subapertures of 2 px over 8 m, D = 7.6 m,
// 3 lambda/D (12 modulation points), on an annulus of the sample systems.
#include "srtc/wfs/pyramid_options.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::wfs {

inline PyramidOptions small_options(int n_threads = 1) {
  PyramidOptions o;
  o.grid.n_subapertures = 12;
  o.grid.grid_span_m = 8.0;
  o.grid.pixels_per_subaperture = 2;
  o.lambda_over_d_diameter_m = 7.6;
  o.modulation_radius_lambda_over_d = 3.0;
  o.n_threads = n_threads;
  return o;
}

inline geometry::Map small_pupil(const PyramidOptions& o) {
  const int n = o.grid.n_subapertures * o.grid.pixels_per_subaperture;
  return srtc::testing::annulus(n, o.grid.grid_span_m / n, 0.5 * o.lambda_over_d_diameter_m, 1.2);
}

}  // namespace srtc::wfs
