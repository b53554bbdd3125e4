#pragma once
// Karhunen-Loeve modes of M4, force-aware (Verinaud & Correia 2024, A&A 681, A102) or plain, by
// double diagonalisation (physics.md section 3 steps 1-6; derivation in libsrtc/doc/kl_basis.md).
//
// Notation: H = c2p on the pupil grid (OPD per metre of surface command), W = diag(w) the pupil
// transmission, N = sum(w), Delta = H^T W H, K the stiffness [N/m], HHt the piston-removed von
// Karman covariance of the influence functions (influence_covariance.hpp).
//
// NORMALISATION (what the fitting relies on): with B = c2p m2c the modes on the pupil grid,
//     B^T W B / N = I,
// i.e. every mode has unit rms OPD (1 m) over the pupil and the modes are orthogonal in the pupil
// metric. m2c columns are metres of surface command per metre rms of OPD. Coefficients of a
// wavefront phi on the basis: a = B^T W phi / N [m rms OPD].
//
// Mode order: the specific modes first (n_petals petal pistons, then tip, then tilt, Gram-Schmidt
// orthonormalised in that order), then the KL modes by decreasing turbulence variance.
// Set-up code: not for the real-time path.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/status.hpp"
#include "srtc/basis/influence_covariance.hpp"
#include "srtc/geometry/grid.hpp"

namespace srtc::basis {

enum class ModeKind { kPetal, kTip, kTilt, kKl };
std::string_view to_string(ModeKind k);

/// Commands of the actuators that do not take part in the modes (KlOptions::slaving).
enum class Slaving {
  kMinForce,  ///< Least-bending extension x_u = -K_uu^-1 K_uv x_v: no force on them.
  kZero,      ///< Held at rest.
};
std::string_view to_string(Slaving s);
bool parse(std::string_view text, Slaving& out);
std::vector<std::string_view> enum_names(Slaving);

struct KlOptions {
  /// Force-aware modes (seed basis ordered by OPD per unit force) or plain KL modes.
  bool force_aware = true;
  /// Number of modes including the specific ones; 0 = every mode the pupil can see.
  int n_modes = 0;
  /// Force penalty alpha of the specific modes [1/N^2]: they minimise
  ///   ||H c - T||_W^2 / N + alpha ||K c||^2   (T a unit-rms target, forces in N),
  /// so alpha = 1e-9 trades 1e-9 of the target's variance for 1 N^2 of summed squared force.
  /// Ignored (0) for plain modes.
  double force_penalty = 1e-9;
  /// Position damping beta of the force-like basis [m/N]: F_B = (K + I / beta)^-1, which equals
  /// K^-1 + O(beta) for soft modes and caps F_B at beta for stiff ones (and stays finite when K
  /// is singular).
  double position_damping_m_per_n = 1e-5;
  /// An actuator takes part when the fraction of its influence function inside the pupil,
  /// sum(h w) / sum(h), is at least this (the others are slaved, see `slaving`). A barely seen
  /// actuator costs a mode whose pupil-normalised command is huge and poorly sensed: with 0.03
  /// the outermost actuators of full METIS moved 12 um rms in closed loop (30 N) and the 16 x 16
  /// test loop ran into the 30 um gap limit; 0.3 keeps the loop bounded (kl_basis.md).
  double min_actuator_overlap = 0.3;
  /// Commands of the actuators that do not take part ("slaved"): "min_force" (default) extends
  /// every mode onto them with the shape of least bending, x_u = -K_uu^-1 K_uv x_v, so they carry
  /// no force and the visible edge actuators are not pulled against a clamped ring; "zero" holds
  /// them at rest.
  Slaving slaving = Slaving::kMinForce;

  template <class V>
  void visit_fields(V& v) {
    v.field("force_aware", force_aware, "Force-aware KL modes (Verinaud & Correia 2024) instead of plain KL.");
    v.field("n_modes", n_modes, "Number of modes including petal pistons, tip and tilt (0 = all that the pupil sees).");
    v.field("force_penalty", force_penalty, "Force penalty alpha of the specific modes [1/N^2].");
    v.field("position_damping_m_per_n", position_damping_m_per_n, "Position damping beta of the seed basis [m/N].");
    v.field("min_actuator_overlap", min_actuator_overlap, "Minimum fraction of an influence function inside the pupil.");
    v.field("slaving", slaving, "Commands of the other actuators: min_force (force-free extension) or zero.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// What M4 and the pupil contribute (all at pupil rotation 0, no mis-registration).
struct KlInputs {
  Eigen::SparseMatrix<double> c2p;          ///< grid.size() x n_act, OPD [m] per m of surface command.
  geometry::SquareGrid grid;
  geometry::Map pupil;                      ///< Transmission in [0, 1] on grid.
  Eigen::ArrayXXi petal_labels;             ///< On grid: 0 outside, 1..n_petals inside.
  Eigen::SparseMatrix<double> stiffness_n_per_m;  ///< n_act x n_act, forces = K x.
};

struct KlReport : Report {
  int n_actuators = 0;
  int n_visible_actuators = 0;  ///< Actuators kept (overlap >= min_actuator_overlap).
  int n_slaved_actuators = 0;   ///< Actuators given the min-force extension (0 with zero slaving).
  int n_specific = 0;
  int n_modes = 0;
  double pupil_variance_m2 = 0.0;     ///< Piston-removed turbulent OPD variance over the pupil.
  double rms_force_n = 0.0;           ///< sqrt(mean over actuators of rms_force_n^2).
  double fitting_error_m = 0.0;       ///< sqrt(fitting_error_m2(n_modes - 1)), all modes.
  double specific_rms_residual = 0.0; ///< Largest rms (relative) misfit of a specific-mode target.
  double time_covariance_s = 0.0, time_seed_s = 0.0, time_kl_s = 0.0, time_diagnostics_s = 0.0;
};

struct ModalBasis {
  Eigen::MatrixXd m2c;              ///< n_act x n_modes [m surface per m rms OPD].
  Eigen::VectorXd variance_m2;      ///< Turbulent variance of each coefficient [m^2] (Lambda).
  Eigen::VectorXd mode_rms_force_n; ///< Per mode: sqrt(variance) x rms over actuators of |K m2c_k| [N].
  Eigen::VectorXd rms_force_n;      ///< Per actuator: sqrt(diag(K m2c C_mo m2c^T K^T)) [N].
  Eigen::VectorXd fitting_error_m2; ///< k: residual variance over the pupil with modes 0..k [m^2].
  std::vector<ModeKind> kind;
  KlReport report;
};

/// The basis for von Karman turbulence r0_m (500 nm, line of sight) and L0_m; HHt by the FFT path.
ModalBasis compute_kl_basis(const KlInputs& inputs, double r0_m, double L0_m, const KlOptions& options);
/// The same from a precomputed HHt (so a force-aware and a plain basis can share it).
ModalBasis compute_kl_basis(const KlInputs& inputs, const InfluenceCovariance& covariance, const KlOptions& options);

}  // namespace srtc::basis
