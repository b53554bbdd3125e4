#include "srtc/geometry/wfs_grid.hpp"

#include "srtc/core/error.hpp"

namespace srtc::geometry {

void WfsGridOptions::validate(Problems& problems, const std::string& path) const {
  check_min(problems, join_path(path, "n_subapertures"), n_subapertures, 2);
  check_greater(problems, join_path(path, "grid_span_m"), grid_span_m, 0.0);
  check_min(problems, join_path(path, "pixels_per_subaperture"), pixels_per_subaperture, 1);
  if (!(grid_span_m <= kMaxSizeM))
    problems.add(join_path(path, "grid_span_m"), value_text(grid_span_m), "must be <= " + value_text(kMaxSizeM) + " m");
  if (n_subapertures >= 2 && pixels_per_subaperture >= 1 &&
      static_cast<long long>(n_subapertures) * pixels_per_subaperture > kMaxPupilGridSide)
    problems.add(join_path(path, "n_subapertures"), value_text(n_subapertures) + " x " + value_text(pixels_per_subaperture) + " pixels",
                 "n_subapertures x pixels_per_subaperture (the pupil grid side) must be <= " + value_text(kMaxPupilGridSide));
  check_range(problems, join_path(path, "valid_subaperture_threshold"), valid_subaperture_threshold, 0.0, 1.0);
}

WfsGrid::WfsGrid(const WfsGridOptions& options) : options_(options) {
  Problems problems;
  options_.validate(problems, "wfs");
  problems.throw_if_any("wfs grid options");
}

SquareGrid WfsGrid::pupil_grid() const {
  const int p = options_.pixels_per_subaperture;
  return {options_.n_subapertures * p, subaperture_m() / p};
}

SquareGrid WfsGrid::subaperture_grid() const { return {options_.n_subapertures, subaperture_m()}; }

Map WfsGrid::subaperture_illumination(const Map& pupil) const {
  const int n = options_.n_subapertures, p = options_.pixels_per_subaperture;
  if (pupil.rows() != n * p || pupil.cols() != n * p)
    throw DimensionMismatch(expected_got("pupil map", std::to_string(n * p) + " x " + std::to_string(n * p),
                                         std::to_string(pupil.rows()) + " x " + std::to_string(pupil.cols()),
                                         "sample the pupil on WfsGrid::pupil_grid()"));
  Map out(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) out(iy, ix) = pupil.block(iy * p, ix * p, p, p).mean();
  return out;
}

Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic> WfsGrid::valid_subapertures(const Map& pupil) const {
  return subaperture_illumination(pupil) >= options_.valid_subaperture_threshold;
}

}  // namespace srtc::geometry
