#pragma once
// Zernike polynomials in Noll's order and normalisation (Noll 1976, JOSA 66, 207): j = 1 piston,
// 2 tip (x), 3 tilt (y), 4 defocus, ...; even j carry cos(m theta), odd j sin(m theta); each has
// unit rms over the unit disk: Z_j = sqrt(n+1) R_n^m(rho) [sqrt(2) cos|sin(m theta)] (m != 0).
#include "srtc/geometry/grid.hpp"

namespace srtc::metrics {

/// Radial order n and azimuthal frequency m (>= 0) of Noll index j >= 1.
void noll_to_nm(int j, int& n, int& m);
/// Z_j(rho, theta) (rho in units of the radius; defined for any rho).
double zernike(int j, double rho, double theta_rad);
/// Z_j sampled at the pixel centres of `grid` for a disk of radius_m centred on the grid centre
/// (0 outside the disk when clip_outside).
geometry::Map zernike_map(int j, const geometry::SquareGrid& grid, double radius_m, bool clip_outside = true);

}  // namespace srtc::metrics
