#pragma once
// The PWFS sampling: n_subapertures across grid_span_m, each subaperture sampled by
// pixels_per_subaperture pupil pixels (the "pupil grid" of the optical model, the virtual DM and
// the fitting). Valid subapertures by an illumination threshold on the pupil transmission.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/geometry/grid.hpp"

namespace srtc::geometry {

struct WfsGridOptions {
  int n_subapertures = 90;          ///< Subapertures across the grid span.
  double grid_span_m = 40.0;        ///< Side of the square the subapertures span [m] (0.444 m each).
  int pixels_per_subaperture = 2;   ///< Pupil-grid pixels per subaperture side (p).
  /// A subaperture is valid when its mean pupil transmission is >= this fraction.
  double valid_subaperture_threshold = 0.5;

  template <class V>
  void visit_fields(V& v) {
    v.field("n_subapertures", n_subapertures, "Subapertures across the grid span.");
    v.field("grid_span_m", grid_span_m, "Side of the square spanned by the subapertures [m].");
    v.field("pixels_per_subaperture", pixels_per_subaperture, "Pupil-grid pixels per subaperture (p).");
    v.field("valid_subaperture_threshold", valid_subaperture_threshold, "Minimum mean illumination of a valid subaperture.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

class WfsGrid {
 public:
  explicit WfsGrid(const WfsGridOptions& options);
  const WfsGridOptions& options() const { return options_; }
  int n_subapertures() const { return options_.n_subapertures; }
  double subaperture_m() const { return options_.grid_span_m / options_.n_subapertures; }
  /// The pupil grid: n_subapertures * p pixels of subaperture_m / p.
  SquareGrid pupil_grid() const;
  /// Subaperture grid (one pixel per subaperture).
  SquareGrid subaperture_grid() const;
  /// Mean transmission per subaperture, (n_sub x n_sub) map, from a pupil map on pupil_grid().
  Map subaperture_illumination(const Map& pupil) const;
  /// Valid subaperture mask from a pupil map on pupil_grid() (illumination >= threshold).
  Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic> valid_subapertures(const Map& pupil) const;

 private:
  WfsGridOptions options_;
};

}  // namespace srtc::geometry
