#pragma once
// Actual-pupil calibration tables over the fundamental angle domain (libsrtc/doc/angle_table.md).
//
// G(theta) is the IM of the VDM through the PWFS of the ACTUAL pupil rotated by theta, with ONE
// signal set S (valid subapertures) and ONE VDM set V for every theta, so that entries can be
// interpolated, the prior C_v^-1 is computed once and the RTC's slope layout never changes with
// the angle. With P(theta) the sampled pupil and F_y the mirror y -> -y of the pupil grid:
//
//   6-fold:  P(theta + 60) = P(theta)            =>  G(theta + 60) = G(theta)
//   mirror:  P(-theta) = F_y P(theta)             =>  G(-theta)    = D Pi_s G(theta) Pi_v^T = M[G(theta)]
//
// Pi_s maps subaperture (iy, ix) to (n_sub - 1 - iy, ix) in both slope blocks, D = +1 on Sx and
// -1 on Sy (full-frame signals: quadrants 1 <-> 4 and 2 <-> 3, no sign), Pi_v maps VDM actuator
// (iy, ix) to (n_side - 1 - iy, ix). Both need S and V mirror-symmetric (by construction here).
// Any angle then maps into the fundamental domain [0, 30] deg:
//
//   phi = theta mod 60;   phi <= 30: G(phi);   phi > 30: G(phi) = M[G(60 - phi)]
//
// and between two entries a <= psi <= b, G(psi) ~ (1 - w) G(a) + w G(b), w = (psi - a) / (b - a)
// (same for the noise variance and the reference signals). Without the symmetries (missing
// segments, unequal spiders, face shifts of the pyramid) the domain widens to [0, 60) or
// [0, 360) and the mirror is not used.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/progress.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::calibration {

/// Symmetries of the sampled pupil (and of the PWFS, for the mirror) and the fundamental domain.
struct AngleSymmetry {
  double period_deg = 360.0;  ///< 60 when P(theta + 60) = P(theta), else 360.
  bool mirror = false;        ///< P(-theta) = F_y P(theta) and the PWFS is mirror-symmetric.
  double max_periodic_error = 0.0;  ///< max |P(theta + 60) - P(theta)| over the test angles.
  double max_mirror_error = 0.0;    ///< max |P(-theta) - F_y P(theta)| over the test angles.
  std::string message;              ///< What was found, for the user.
  /// Upper end of the fundamental domain [0, domain_hi_deg]: period / 2 with the mirror, else
  /// the period (exclusive then; an angle equal to it maps to 0).
  double domain_hi_deg() const { return mirror ? 0.5 * period_deg : period_deg; }
};

/// Checks the symmetries on the sampled pupil at three test angles (transmission differences
/// below tolerance count as equal: sampling round-off), and the PWFS options for the mirror
/// (face shifts break it). pupil0: the pupil options at rotation 0.
AngleSymmetry detect_symmetry(const geometry::PupilOptions& pupil0, const geometry::SquareGrid& grid,
                              const wfs::PyramidOptions& wfs, double tolerance = 1e-9);

/// An angle mapped into the fundamental domain: G(theta) = mirrored ? M[G(angle_deg)] : G(angle_deg).
struct DomainAngle {
  double angle_deg = 0.0;
  bool mirrored = false;
};
DomainAngle to_domain(double theta_deg, const AngleSymmetry& symmetry);

/// The table's angles start, start + step, ..., <= stop (+1e-9 step round-off). Throws
/// InvalidArgument naming the value when not finite, step <= 0, stop < start, more than
/// max_entries entries, or outside [0, domain_hi_deg] of the symmetry.
std::vector<double> table_angles(double start_deg, double stop_deg, double step_deg, const AngleSymmetry& symmetry,
                                 int max_entries = 100000);

/// The two entries that bracket a domain angle: G = (1 - weight) G[lo] + weight G[hi].
struct Bracket {
  int lo = 0, hi = 0;
  double weight = 0.0;
};
/// Throws InvalidArgument when angle_deg is outside [angles.front(), angles.back()] (beyond 1e-9
/// deg), naming the angle and the table's range. angles: increasing.
Bracket bracket(const std::vector<double>& angles, double angle_deg);
/// The entry nearest to angle_deg.
int nearest(const std::vector<double>& angles, double angle_deg);

/// The fixed index sets of a table: the pupil union U = max over angles theta in
/// [0, period) (0.5 deg sampling) of the pupil ENVELOPE at theta (and of its mirror image), so
/// that S and V contain every subaperture and actuator any angle illuminates, and both are
/// mirror-symmetric when the mirror is used.
geometry::Map table_union_pupil(const geometry::PupilOptions& pupil0, const geometry::SquareGrid& grid,
                                const AngleSymmetry& symmetry, double sampling_deg = 0.5);

/// The index maps of the mirror M (formula at the top). Built from the valid subapertures
/// (n_sub x n_sub), the signal type and the grid indices (iy + n_side ix) of the table's VDM
/// columns. Throws InvalidArgument when either set is not mirror-symmetric.
struct MirrorMap {
  std::vector<int> signal;  ///< Row r of M[G] is sign[r] x row signal[r] of G.
  Eigen::VectorXd sign;
  std::vector<int> vdm;     ///< Column j of M[G] is column vdm[j] of G.
};
MirrorMap make_mirror_map(const wfs::BoolMap& valid, wfs::SignalType signal, const std::vector<int>& vdm_grid_indices,
                          int n_side);

/// One table entry: what the PWFS of the actual pupil at angle_deg gives, on the fixed sets.
struct TableEntry {
  double angle_deg = 0.0;
  Eigen::MatrixXf v2s;             ///< n_signals x n_vdm [signal units per m OPD], float32 as stored.
  Eigen::VectorXd noise_variance;  ///< n_signals, diagonal of C_n at the configured flux.
  Eigen::VectorXd reference;       ///< n_signals, flat-wavefront signals.
  ImReport report;
};

/// M[entry] (the entry of -angle): rows permuted and signed, columns permuted.
TableEntry mirrored(const TableEntry& entry, const MirrorMap& map);
/// (1 - weight) a + weight b, field by field (angle too). Throws DimensionMismatch.
TableEntry interpolate(const TableEntry& a, const TableEntry& b, double weight);

/// The entry at angle_deg: the actual pupil (pupil0 rotated by angle_deg) through a PWFS with the
/// table's valid subapertures, the IM columns of the VDM actuators `columns` (indices into
/// vdm.valid_indices()), the noise variance and the reference.
TableEntry compute_table_entry(const geometry::PupilOptions& pupil0, double angle_deg, const geometry::WfsGrid& grid,
                               const wfs::PyramidOptions& wfs_options, const wfs::BoolMap& valid,
                               const dm::VirtualDm& vdm, const std::vector<int>& columns, const ImOptions& options,
                               const ProgressFn& progress = {});

/// Numerical check of both symmetries on the real system: the IM columns of a few actuators at
/// theta + 60 against theta, and of their mirror partners at -theta against M[G(theta)] (relative
/// Frobenius differences; float-precision PWFS model, so ~1e-7 is exact agreement).
struct SymmetryCheck {
  double periodic_relative = 0.0;
  double mirror_relative = 0.0;
  int n_columns = 0;
};
SymmetryCheck check_im_symmetry(const geometry::PupilOptions& pupil0, double theta_deg, const geometry::WfsGrid& grid,
                                const wfs::PyramidOptions& wfs_options, const wfs::BoolMap& valid,
                                const dm::VirtualDm& vdm, const std::vector<int>& columns, const AngleSymmetry& symmetry,
                                const ImOptions& options, int n_check_columns = 8);

}  // namespace srtc::calibration
