#pragma once
// Per-angle petal-piston sensing for envelope (rotation-invariant) calibrations: the "split petal
// reconstruction" (derivation in libsrtc/doc/fitting.md, section "Petal correction").
//
// The envelope IM V (n_signals x n_vdm) has no spiders, and the continuous Fried VDM cannot hold
// a step between petals, so an envelope CM does not see the petal pistons that the real PWFS
// (with spiders) senses. The correction adds the n_petals petal pistons p [m OPD] as unknowns
// of the same MMSE estimate, with their interaction matrix P (n_signals x n_petals) computed
// through the PWFS model of the ACTUAL pupil at the CM's angle (2 n_petals propagations).
// With A = V^T C^-1 V + alpha C_v^-1 (the reconstructor's normal matrix, s2v = A^-1 V^T C^-1),
// the bordered normal equations
//     [A            V^T C^-1 P            ] [v]   [V^T C^-1 s]
//     [P^T C^-1 V   P^T C^-1 P + a/sp^2 I ] [p] = [P^T C^-1 s]
// eliminate v through s2v (no new factorisation of A):
//     p  = s2p s,   s2p = S^-1 P^T C^-1 (I - V s2v),   S = P^T C^-1 P + alpha / sigma_p^2 I - P^T C^-1 V s2v P
//     v  = s2v (s - P p)
// and the modal CM s2m = v2m s2v becomes, with p2m the fit of the petal maps on the modes,
//     s2m' = v2m v + p2m p = s2m + (p2m - s2m P) s2p          (a rank-n_petals update).
// Everything angle-independent (A, s2v, Q) is reused: the update adds 2 n_petals PWFS frames and
// O(n_petals n_signals n_vdm) flop.
// Closed-loop status (libsrtc/doc/simulation.md, "The petal channel"): at full METIS scale
// (spiders ~ one subaperture) it raised the CCS-on Strehl from 0.87 to 0.94. On metis-lite with
// METIS's r0 (2.25 x its d / r0: 0.9 rad rms of residual at 2.2 um) the PWFS reads petal steps
// with 30-60 % of the gain of P and a bias from the rest of the residual, and every CM lost the
// petals, with or without this correction; with r0 scaled as the pitches (examples/metis-lite.yaml)
// the corrected CM holds, except when the loop closure leaves a petal step near lambda/4 (the top
// of the PWFS's step response, beyond which its gain changes sign): close on the uncorrected CM
// first (validation.initial_cm_frames). Off by default (fitting.petal_correction).
#include <Eigen/Core>
#include <string_view>
#include <vector>

#include "srtc/fitting/fitting.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::cm {

/// What the actual pupil at one angle contributes. The unknowns are, per petal k, its piston and
/// optionally its tip and tilt: maps 1_k, and (x - x_k) / s_k, (y - y_k) / s_k on the petal
/// (unit rms over it), so every coefficient is metres rms of OPD over its petal.
struct PetalSensing {
  Eigen::MatrixXd im;    ///< P: n_signals x n_unknowns [signal units per metre of OPD].
  Eigen::MatrixXd maps;  ///< N_pix x n_unknowns maps on the pupil grid (petal-major).
};

using fitting::PetalModes;

/// The PWFS of the actual telescope pupil, rotated to any angle, with the calibration's valid
/// subapertures and signal definition (noise-free). Set-up code (not real-time).
class PetalModel {
 public:
  /// pupil0: the telescope pupil at rotation 0 (the M4 frame); wfs: the PWFS options of the
  /// calibration; valid: its valid subapertures; push_m: push-pull amplitude [m OPD].
  PetalModel(const geometry::PupilOptions& pupil0, const wfs::PyramidOptions& wfs, wfs::BoolMap valid,
             double push_m = 50e-9, PetalModes modes = PetalModes::kPiston);
  /// P and the petal maps for the pupil rotated by rotation_deg (counter-clockwise).
  PetalSensing sense(double rotation_deg) const;
  int n_petals() const { return n_petals_; }
  /// Unknowns: n_petals (piston) or 3 n_petals (piston, tip, tilt).
  int n_unknowns() const { return modes_ == PetalModes::kPistonTipTilt ? 3 * n_petals_ : n_petals_; }

 private:
  geometry::PupilOptions pupil0_;
  wfs::PyramidOptions wfs_;
  wfs::BoolMap valid_;
  double push_m_;
  PetalModes modes_;
  int n_petals_ = 0;
};

/// The angle-independent inputs of the correction.
struct PetalPrior {
  Eigen::VectorXd noise_variance;  ///< C_n diagonal of the reconstructor (n_signals).
  double alpha = 0.1;              ///< The reconstructor's alpha.
  /// Prior variance of each petal piston [m^2 OPD] (turbulence: the petal modes' Lambda).
  double petal_variance_m2 = 0.0;
};

/// s2p = S^-1 P^T C^-1 (I - V s2v) (n_petals x n_signals), from v2s (n_signals x n_vdm) and
/// s2v given transposed (n_signals x n_vdm), as in CmUpdater. Throws DimensionMismatch /
/// NumericalError (S not positive definite).
Eigen::MatrixXd petal_estimator(const Eigen::MatrixXf& v2s, const Eigen::MatrixXf& s2v_t, const Eigen::MatrixXd& p,
                                const PetalPrior& prior);

/// s2m <- s2m + (p2m - s2m P) s2p (modal CM n_modes x n_signals; p2m n_modes x n_petals).
void apply_petal_correction(const Eigen::MatrixXd& p2m, const Eigen::MatrixXd& p, const Eigen::MatrixXd& s2p,
                            Eigen::MatrixXf& s2m);

}  // namespace srtc::cm
