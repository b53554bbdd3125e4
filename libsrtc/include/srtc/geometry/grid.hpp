#pragma once
// Square sampling grids of the pupil plane.
//
// Convention (libsrtc/doc/conventions.md): a map on a grid is an Eigen array of n rows and
// n columns, map(iy, ix), row index along y (up), column index along x (right); pixel centres
// at x = (ix - (n-1)/2) * pixel_m, y = (iy - (n-1)/2) * pixel_m. Flattened vectors ("p" space)
// use Eigen's column-major order: index = iy + n * ix. On disk (HDF5/FITS) a map is stored so that
// NAXIS1 = x, NAXIS2 = y (astropy/h5py shape (ny, nx)).
#include <Eigen/Core>

namespace srtc::geometry {

/// Largest length a pupil or sensor key accepts [m] (diameters, pitches, spans): no telescope is
/// larger, and a bound keeps every layout loop finite (the ELT: 39 m).
inline constexpr double kMaxSizeM = 1000.0;
/// Largest side of the pupil grid, n_subapertures x pixels_per_subaperture [pixels]: 16384^2
/// doubles are 2 GiB per map (METIS: 180).
inline constexpr int kMaxPupilGridSide = 16384;
/// Most threads a thread-count key accepts (0 = all cores).
inline constexpr int kMaxThreads = 1024;

using Map = Eigen::ArrayXXd;  ///< (n rows = y) x (n cols = x) sampled map.

struct SquareGrid {
  int n = 0;             ///< Pixels per side.
  double pixel_m = 0.0;  ///< Pixel side [m].

  double span_m() const { return n * pixel_m; }
  double x_m(int ix) const { return (ix - 0.5 * (n - 1)) * pixel_m; }
  double y_m(int iy) const { return (iy - 0.5 * (n - 1)) * pixel_m; }
  Eigen::Index index(int ix, int iy) const { return iy + Eigen::Index(n) * ix; }
  Eigen::Index size() const { return Eigen::Index(n) * n; }
};

}  // namespace srtc::geometry
