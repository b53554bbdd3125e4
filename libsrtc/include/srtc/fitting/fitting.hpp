#pragma once
// Step (ii) of the two-step reconstruction: regularised fit of the virtual-DM (VDM) wavefront onto
// the M4 modes, with the pupil rotation theta and the M4 mis-registration (DESIGN.md section 3.6;
// derivation in libsrtc/doc/fitting.md).
//
//   v2m(theta, misreg) = G^-1 B^T W v2p,   G = B^T W B + alpha_f s Lambda^-1,
//   B = c2p(theta, misreg) m2c            (N_pix x n_modes, M4 modes on the pupil grid),
//   W = (D - w w^T / sum(w)) / sum(w)     (pupil metric with piston removed, D = diag(w),
//                                          w = pupil transmission; normalised to a pupil mean),
//   Lambda = diag(modal variances),  s = mean(diag(B^T W B)) * min(Lambda) (makes alpha_f
//                                          dimensionless: alpha_f is the penalty of the
//                                          least-variance mode relative to the mean modal norm).
//
// Key design (fast updates). M4 co-rotates with the telescope pupil, so for a registered M4
// B^T W B does not depend on theta: G is formed once in the M4 frame (rotation 0) on the actual
// telescope pupil, factorised once, and Q = G^-1 m2c^T (n_modes x n_act, float) is cached. For an
// angle only the sparse projector
//   P(theta) = c2p(theta, misreg)^T W(theta) v2p = S - a b^T     (n_act x n_vdm)
//   S = c2p^T D v2p / sum(w) (sparse),  a = c2p^T w / sum(w),  b = v2p^T w / sum(w)
// is rebuilt, so v2m = Q P(theta) and the modal CM s2m = Q (P(theta) s2v): one sparse x dense
// product plus ONE dense sgemm (n_modes x n_act) x (n_act x n_signals).
//
// A mis-registration moves M4 relative to the pupil, so G changes slightly; FittingMode::kExact
// recomputes and refactorises G for the mis-registered M4 (slower, a few dense products of
// n_modes^2 n_act); the fast path keeps the rotation-0 G (error measured in fitting_test.cpp and
// reported in libsrtc/doc/fitting.md).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/status.hpp"

namespace srtc::fitting {

/// How a mis-registered M4 is handled.
enum class FittingMode {
  kFast,   ///< Reuse the cached Q = G^-1 m2c^T of the registered M4 (G not recomputed).
  kExact,  ///< Recompute G = B^T W B + alpha_f s Lambda^-1 for the mis-registered M4.
};
std::string_view to_string(FittingMode mode);
bool parse(std::string_view text, FittingMode& mode);
std::vector<std::string_view> enum_names(FittingMode);

/// Petal modes that the per-angle petal correction of an envelope CM estimates
/// (cm/petal_correction.hpp).
enum class PetalModes {
  kNone,           ///< No correction.
  kPiston,         ///< The n_petals pistons.
  kPistonTipTilt,  ///< Piston, tip and tilt of every petal (3 n_petals unknowns).
};
std::string_view to_string(PetalModes m);
bool parse(std::string_view text, PetalModes& out);
std::vector<std::string_view> enum_names(PetalModes);

struct FittingOptions {
  /// Fitting regularisation factor alpha_f (dimensionless, see the normalisation above). The
  /// METIS baseline uses 0.1 (DESIGN.md section 2).
  double alpha_f = 0.1;
  /// Mis-registration handling (kFast reuses G; kExact recomputes it).
  FittingMode misregistration_mode = FittingMode::kFast;
  /// Entries of the sparse projector S below this fraction of its largest |entry| are dropped
  /// (0 keeps every structural non-zero). Controls the sparsity of the per-angle product.
  double projector_drop_tolerance = 0.0;
  /// Envelope (rotation-invariant) calibrations: sense these petal modes at each CM angle through
  /// the PWFS model of the actual pupil and add them to the estimate (a low-rank update of the CM,
  /// cm/petal_correction.hpp): "none" (default), "piston" (examples/metis.yaml: at full METIS scale
  /// it raised the CCS-on Strehl from 0.87 to 0.94; on metis-lite it needs the closure on the
  /// uncorrected CM, libsrtc/doc/simulation.md "The petal channel")
  /// or "piston_tip_tilt" (experimental: at full METIS it locked the petals on a 2 pi-wrapped state
  /// at loop closure). Ignored for actual-pupil calibrations. Always validate the CM.
  PetalModes petal_correction = PetalModes::kNone;

  template <class V>
  void visit_fields(V& v) {
    v.field("alpha_f", alpha_f, "Fitting regularisation factor (dimensionless; libsrtc/doc/fitting.md).");
    v.field("misregistration_mode", misregistration_mode,
            "fast: reuse the cached G of the registered M4; exact: recompute G for a mis-registered M4.");
    v.field("projector_drop_tolerance", projector_drop_tolerance,
            "Drop projector entries below this fraction of the largest one (0 keeps all).");
    v.field("petal_correction", petal_correction,
            "Envelope calibrations: petal modes sensed per angle on the actual pupil: none, piston or piston_tip_tilt.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// Sparse-minus-rank-one projector P = S - a b^T = c2p^T W v2p (n_act x n_vdm).
struct Projector {
  /// S = c2p^T D v2p / sum(w), n_act x n_vdm, row-major (one row per M4 actuator).
  Eigen::SparseMatrix<float, Eigen::RowMajor> s;
  Eigen::VectorXf a;  ///< c2p^T w / sum(w), n_act.
  Eigen::VectorXf b;  ///< v2p^T w / sum(w), n_vdm.
  Eigen::Index n_act() const { return s.rows(); }
  Eigen::Index n_vdm() const { return s.cols(); }
  /// Dense P (for tests and small systems).
  Eigen::MatrixXd dense() const;
};

/// Builds P = c2p^T W v2p for the pupil transmission w (N_pix) and the VDM influence functions
/// v2p (N_pix x n_vdm, kept actuators only). c2p: N_pix x n_act OPD per metre of command.
Projector make_projector(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w,
                         const Eigen::SparseMatrix<double>& v2p, double drop_tolerance = 0.0);

/// X^T = (P s2v)^T for s2v given transposed (s2v_t = s2v^T: n_signals x n_vdm, column-major,
/// i.e. s2v stored row-major). Result: n_signals x n_act. Cost 2 nnz(S) n_signals flop; blocked
/// over signals so that the touched rows of s2v stay in cache; threads = linalg::threads().
void apply_projector_transposed(const Projector& p, const Eigen::Ref<const Eigen::MatrixXf>& s2v_t,
                                Eigen::Ref<Eigen::MatrixXf> x_t);

/// F = Q P = Q S - (Q a) b^T for Q (k x n_act): k x n_vdm. Cost 2 nnz(S) k flop; threads over
/// VDM actuators (columns of F), threads = linalg::threads(). With a factored reconstructor
/// R = A^-1 B this gives the CM as (F A^-1) B (cm::CmUpdater).
Eigen::MatrixXf left_apply_projector(const Projector& p, const Eigen::Ref<const Eigen::MatrixXf>& q);

/// The angle-independent part of the fit (cached in memory and in the calibration directory).
struct FittingCache {
  Eigen::MatrixXf q;          ///< Q = G^-1 m2c^T, n_modes x n_act.
  Eigen::VectorXd penalty;    ///< Diagonal of alpha_f s Lambda^-1, n_modes.
  double alpha_f = 0.0;
  double scale_s = 0.0;       ///< s = mean(diag(B^T W B)) min(Lambda).
  double rcond = 0.0;         ///< Reciprocal condition estimate of G.
  Eigen::Index n_modes() const { return q.rows(); }
  Eigen::Index n_act() const { return q.cols(); }
};

/// Summary of building the cache.
struct FittingReport : Report {
  double rcond = 0.0;
  Eigen::Index n_modes = 0;
  Eigen::Index n_act = 0;
};

/// A = c2p^T W c2p (n_act x n_act, dense, double) for the pupil weighting w.
Eigen::MatrixXd actuator_metric(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w);

/// Builds G = m2c^T A m2c + alpha_f s Lambda^-1 with A = c2p0^T W c2p0, factorises it and returns
/// Q = G^-1 m2c^T. c2p0: N_pix x n_act at rotation 0 (M4 frame) without mis-registration; w: the
/// actual telescope pupil transmission at rotation 0 on the same grid; m2c: n_act x n_modes;
/// lambda: n_modes positive modal variances. Throws NumericalError when G is not positive definite.
/// symmetry: optional actuator permutations of the pupil + M4 symmetry group (for the ELT,
/// dm::M4::rotation_permutation(k), k = 0..5: actuator a moves to the position of perm[a]). When
/// given, A = c2p0^T W c2p0 is averaged over the group, A_sym(a, b) = mean_k A(perm_k[a], perm_k[b]):
/// this removes the anisotropy of the square pixel grid (the continuum A is invariant) and makes
/// the fast path exactly covariant under those rotations.
FittingCache build_fitting_cache(const Eigen::SparseMatrix<double>& c2p0, const Eigen::VectorXd& w,
                                 const Eigen::MatrixXd& m2c, const Eigen::VectorXd& lambda,
                                 const FittingOptions& options, const std::vector<std::vector<int>>& symmetry = {});

/// The cache of build_fitting_cache and the report of its build (rcond of G, sizes, time).
struct FittingBuild {
  FittingCache cache;
  FittingReport report;
};
FittingBuild build_fitting(const Eigen::SparseMatrix<double>& c2p0, const Eigen::VectorXd& w, const Eigen::MatrixXd& m2c,
                           const Eigen::VectorXd& lambda, const FittingOptions& options,
                           const std::vector<std::vector<int>>& symmetry = {});

/// Same as build_fitting_cache but with a given penalty (keeps alpha_f s Lambda^-1 of a reference
/// cache: the exact mis-registration mode uses it so that only B^T W B changes).
FittingCache build_fitting_cache_with_penalty(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w,
                                              const Eigen::MatrixXd& m2c, const FittingCache& reference);

/// v2m = Q P (n_modes x n_vdm, double), from the cache and a projector.
Eigen::MatrixXd v2m(const FittingCache& cache, const Projector& p);

/// Brute-force reference from the definition: dense B = c2p m2c, dense W, dense G, direct solve.
/// v2m = (B^T W B + alpha_f s Lambda^-1)^-1 B^T W v2p. For tests on small systems only.
Eigen::MatrixXd v2m_direct(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w,
                           const Eigen::MatrixXd& m2c, const Eigen::VectorXd& lambda,
                           const Eigen::SparseMatrix<double>& v2p, double alpha_f, double scale_s = 0.0);
/// scale_s = 0: s computed from this B (as build_fitting_cache does); > 0: that s is used.

}  // namespace srtc::fitting
