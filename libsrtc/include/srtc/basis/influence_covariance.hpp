#pragma once
// Von Karman covariance of the projections of the turbulent OPD onto the influence functions of a
// DM on a pupil ("HHt" of Verinaud & Correia 2024; physics.md section 3 step 2; derivation in
// libsrtc/doc/kl_basis.md):
//
//   HHt = G^T C_phi G   [m^2 of OPD],   G = W H - w a^T,   a = H^T w / sum(w)
//
//   H      c2p, N_pix x n_act (OPD per unit command) on the grid
//   w, W   pupil transmission as a vector / diagonal matrix (the pupil metric)
//   C_phi  von Karman OPD covariance between pixels, C_phi(p, q) = (500 nm / 2 pi)^2 C(|x_p - x_q|)
//   G      the weighted influence functions with the pupil piston of the turbulence removed:
//          (G^T phi)_i = h_i^T W (phi - mean_W(phi)), the projection of the piston-free phase.
//
// Fast path (the default): C_phi is stationary, so C_phi (W h_i) is a linear convolution computed
// by FFT on a 2n x 2n grid, two influence functions per complex transform (real kernel with a real
// spectrum); then HHt = (W H)^T [C_phi W H] minus the piston terms. Cost: n_act FFTs of (2n)^2 and a
// sparse product; memory O(n_act^2 + n^2). The brute-force path forms C_phi over the pupil pixels
// (only for small systems: tests).
#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "srtc/geometry/grid.hpp"

namespace srtc::basis {

struct InfluenceCovariance {
  Eigen::MatrixXd hht_m2;           ///< n_act x n_act [m^2 OPD per unit command^2], piston removed.
  double pupil_variance_m2 = 0.0;   ///< Piston-removed OPD variance averaged over the pupil [m^2]:
                                    ///< c(0) - w^T C_phi w / sum(w)^2.
  double time_s = 0.0;
};

/// Fast FFT path. pupil: transmission on grid (n x n); c2p: grid.size() x n_act. r0_m at 500 nm
/// along the line of sight. Columns of c2p that do not overlap the pupil give zero rows/columns.
InfluenceCovariance influence_covariance(const Eigen::SparseMatrix<double>& c2p, const geometry::SquareGrid& grid,
                                         const geometry::Map& pupil, double r0_m, double L0_m);

/// Brute force with the dense pixel covariance over the pupil pixels (N_pup^2 memory): reference.
InfluenceCovariance influence_covariance_direct(const Eigen::SparseMatrix<double>& c2p,
                                                const geometry::SquareGrid& grid, const geometry::Map& pupil,
                                                double r0_m, double L0_m);

}  // namespace srtc::basis
