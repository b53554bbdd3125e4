#pragma once
// Step (i) of the METIS two-step reconstruction: a Tikhonov-regularised MMSE estimate of the
// wavefront on the virtual DM (DESIGN.md section 3 item 4; derivation in libsrtc/doc/reconstructor.md).
//
//   s2v = (v2s^T C_n^-1 v2s + alpha C_v^-1)^-1 v2s^T C_n^-1
//
//   v2s  interaction matrix, n_signals x n_vdm (signal units per metre of OPD at the actuator)
//   C_n  noise covariance of the signals, diagonal (signal units^2), from the PWFS noise model
//   C_v  von Karman covariance of the VDM coefficients (m^2 of OPD):
//          C_v(i, j) = (lambda_r0 / 2 pi)^2 C_phi(|x_i - x_j|; r0, L0),  lambda_r0 = 500 nm,
//        i.e. the phase covariance in rad^2 at 500 nm converted to OPD (wavelength independent).
//   alpha dimensionless. alpha = 1 is the true MMSE estimator when C_n is the true noise
//        covariance at the configured flux and C_v the true turbulence prior at the configured r0.
//
// s2v has n_vdm rows (VDM coefficients, m of OPD) and n_signals columns. Set-up code: not for the
// real-time path.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/status.hpp"
#include "srtc/linalg/dense_solvers.hpp"

namespace srtc::reconstruction {

/// The prior C_v^-1 used in the normal matrix.
enum class PriorModel {
  kVonKarman,    ///< Dense von Karman covariance C_v, inverted by Cholesky (exact).
  kBiLaplacian,  ///< Sparse s L^T L on the Fried grid (L = 5-point Laplacian), scaled to match.
};
std::string_view to_string(PriorModel m);
bool parse(std::string_view text, PriorModel& out);
std::vector<std::string_view> enum_names(PriorModel);

struct MmseOptions {
  /// Regularisation factor alpha (dimensionless; 1 = true MMSE at the configured r0 and flux).
  /// The METIS baseline uses 0.1: the prior is trusted ten times less than the statistics say,
  /// which keeps the estimate close to the data on well-sensed modes.
  double alpha = 0.1;
  /// Prior model: the exact dense von Karman covariance, or its sparse bi-Laplacian approximation
  /// (cheaper to form; see libsrtc/doc/reconstructor.md for how close it is).
  PriorModel prior = PriorModel::kVonKarman;
  /// The report says kIllConditioned when the reciprocal condition number of the normal matrix
  /// is below this value (double precision keeps about 16 - log10(1/rcond) digits).
  double min_rcond = 1e-12;

  template <class V>
  void visit_fields(V& v) {
    v.field("alpha", alpha, "Regularisation factor alpha (dimensionless, 1 = true MMSE at the configured r0 and flux).");
    v.field("prior", prior, "Turbulence prior: von_karman (dense, exact) or bi_laplacian (sparse approximation).");
    v.field("min_rcond", min_rcond, "Report ill-conditioning when rcond of the normal matrix is below this.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// What a reconstructor computation did.
struct ReconstructorReport : Report {
  Eigen::Index n_signals = 0;
  Eigen::Index n_vdm = 0;
  double rcond = 0.0;            ///< Reciprocal 1-norm condition number of the normal matrix.
  double rcond_prior = 0.0;      ///< Same for C_v (dense prior only).
  double prior_scale = 0.0;      ///< Bi-Laplacian scale s [1/m^2 of OPD] (bi-Laplacian prior only).
  double time_prior_s = 0.0;     ///< Forming C_v^-1.
  double time_normal_s = 0.0;    ///< v2s^T C_n^-1 v2s (syrk).
  double time_factor_s = 0.0;    ///< Cholesky of the normal matrix.
  double time_solve_s = 0.0;     ///< Triangular solves for s2v.
  bool double_fallback = false;  ///< Float-IM path: the solves ran in double (rcond below its threshold).
};

struct Reconstructor {
  Eigen::MatrixXd s2v;    ///< n_vdm x n_signals [m OPD per signal unit] (double solve).
  Eigen::MatrixXf s2v_f;  ///< The same from the float32-IM overload (then s2v is empty).
  ReconstructorReport report;
};

/// The von Karman covariance C_v of the coefficients at positions_m (n x 2, metres) in m^2 of OPD:
/// C_v(i, j) = (500 nm / 2 pi)^2 C_phi(|x_i - x_j|), r0_m at 500 nm along the line of sight
/// (apply atmos::r0_at_zenith first), L0_m the outer scale.
Eigen::MatrixXd vdm_covariance(const Eigen::MatrixX2d& positions_m, double r0_m, double L0_m);

/// The sparse bi-Laplacian approximation of C_v^-1 for coefficients on a square lattice of pitch
/// pitch_m (positions_m must lie on it; neighbours are found by rounding to the lattice):
///   C_v^-1 ~ s L^T L + delta I,
/// L the 5-point graph Laplacian over the valid coefficients, s = 1 / Var(L phi) for von Karman
/// phase (so that E[phi^T s L^T L phi] = n = E[phi^T C_v^-1 phi]), and delta = 1 / (n C_v(0)) a
/// weak bound on the piston, which L^T L does not see. Output n x n, 1/m^2 of OPD. scale_out: s.
Eigen::SparseMatrix<double> bilaplacian_prior(const Eigen::MatrixX2d& positions_m, double pitch_m, double r0_m,
                                              double L0_m, double* scale_out = nullptr);

/// The prior inverse C_v^-1 of the VDM coefficients (n x n, 1/m^2 of OPD): the inverse of
/// vdm_covariance by Cholesky (von Karman; rcond of C_v reported) or the dense bi-Laplacian
/// (scale reported). Computed once per VDM set; an angle table reuses it for every angle.
struct PriorInverse : Report {
  Eigen::MatrixXd inverse;
  double rcond = 0.0;  ///< Reciprocal condition number of C_v (von Karman only).
  double scale = 0.0;  ///< Bi-Laplacian scale s (bi-Laplacian only).
};
PriorInverse prior_inverse(const Eigen::MatrixX2d& vdm_positions_m, double pitch_m, PriorModel model, double r0_m,
                           double L0_m);
/// The MMSE reconstructor (formula at the top of this file).
///   v2s             n_signals x n_vdm
///   noise_variance  n_signals, diagonal of C_n (> 0)
///   vdm_positions_m n_vdm x 2 [m], the VDM actuator positions in the pupil frame
///   pitch_m         VDM pitch [m] (used by the bi-Laplacian prior only)
///   r0_m, L0_m      turbulence at 500 nm along the line of sight
/// Throws DimensionMismatch / InvalidArgument on bad inputs; a failed factorisation comes back as
/// report.status = kNumericalIssue with an empty s2v.
Reconstructor compute_mmse(const Eigen::MatrixXd& v2s, const Eigen::VectorXd& noise_variance,
                           const Eigen::MatrixX2d& vdm_positions_m, double pitch_m, const MmseOptions& options,
                           double r0_m, double L0_m);

/// Same with a caller-supplied prior inverse C_v^-1 (n_vdm x n_vdm, 1/m^2 of OPD), all in double
/// (the result is in s2v; the float32-IM overload below solves in float where that is safe).
Reconstructor compute_mmse_with_prior(const Eigen::MatrixXd& v2s, const Eigen::VectorXd& noise_variance,
                                      const Eigen::MatrixXd& prior_inverse, double alpha, double min_rcond = 1e-12);

/// Below this rcond of the normal matrix the float-IM path solves in double (see below).
/// Measured: at full METIS scale (rcond 7.4e-9) float solves change the reconstructor by 2e-3
/// relative and its static error by 2e-8 relative; on a Fried system with rcond 3.4e-11 they
/// change it by a factor 28 and the expected error by +9.5 % (tests/reconstruction).
inline constexpr double kMinRcondSingleSolve = 1e-9;

/// The same from a float32 IM (an angle table's entries, stored as float32): the normal matrix
/// and its Cholesky factor in double (float32 values are exact in double; a float normal matrix
/// is indefinite at full METIS scale), then the solves for the n_signals right-hand sides in
/// float when the factor's rcond >= min_rcond_single, else in double (rounded once to float;
/// report.double_fallback). The result is in s2v_f. min_rcond_single = 0 forces the float solves,
/// infinity the double ones (srtc table-check measures both).
Reconstructor compute_mmse_with_prior(const Eigen::MatrixXf& v2s, const Eigen::VectorXd& noise_variance,
                                      const Eigen::MatrixXd& prior_inverse, double alpha, double min_rcond = 1e-12,
                                      double min_rcond_single = kMinRcondSingleSolve);

/// The MMSE reconstructor of a float32 IM in factored form, R = A^-1 B with
///   A = v2s^T C_n^-1 v2s + alpha C_v^-1   (its Cholesky factor, double)
///   B = v2s^T C_n^-1                      (n_vdm x n_signals, float)
/// so that a product M R with fewer rows than n_signals (a CM's modes: M = Q P, n_modes rows) costs
/// a solve with M's rows as right-hand sides, M R = (A^-1 M^T)^T B, instead of the n_signals
/// right-hand sides of R itself (compute_mmse_with_prior above solves A R = B).
struct FactoredMmse {
  linalg::DenseCholesky cholesky;  ///< Of A (lower factor).
  Eigen::MatrixXf b;               ///< B, n_vdm x n_signals.
  ReconstructorReport report;      ///< Status, rcond, time_normal_s (A and B), time_factor_s.
  /// Float solves when report.rcond >= this, else double solves rounded to float (0: always
  /// float; infinity: always double).
  double min_rcond_single = kMinRcondSingleSolve;
  /// X = A^-1 X in place (X: n_vdm x k). Returns true when the solves ran in double.
  bool solve_in_place(Eigen::MatrixXf& x) const;
  /// X = X A^-1 in place (X: k x n_vdm, e.g. the fitting's Q P), same precision rule.
  bool solve_right_in_place(Eigen::MatrixXf& x) const;
};
/// A and B from a float32 IM (double normal matrix and factor, as compute_mmse_with_prior).
/// report.status kNumericalIssue (not positive definite) leaves the factor unusable.
FactoredMmse factor_mmse_with_prior(const Eigen::MatrixXf& v2s, const Eigen::VectorXd& noise_variance,
                                    const Eigen::MatrixXd& prior_inverse, double alpha, double min_rcond = 1e-12);

/// The static error of a reconstructor R (n_vdm x n_signals) on a sensor G (n_signals x n_vdm),
/// as the rms OPD of the reconstruction error over a pupil, piston removed: with the error
/// covariance of the VDM coefficients for coefficients of covariance C_v (m^2 of OPD) and noise
/// of covariance C_n = diag(noise_variance),
///   X = (I - R G) C_v (I - R G)^T + R C_n R^T,
/// H = v2p^T diag(w) v2p and u = v2p^T w (w the pupil transmission, flattened), S = sum(w):
///   sigma^2 = [tr(X H) - u^T X u / S] / S          (pupil-weighted, piston-removed variance).
/// It is what an angle table compares: the MMSE R of an interpolated IM against the exact R,
/// both on the exact G.
struct StaticError {
  double model_rms_m = 0.0;  ///< The (I - R G) C_v (I - R G)^T part [m OPD rms].
  double noise_rms_m = 0.0;  ///< The R C_n R^T part.
  double total_rms_m = 0.0;
};
StaticError static_error(const Eigen::MatrixXd& s2v, const Eigen::MatrixXd& v2s, const Eigen::MatrixXd& covariance,
                         const Eigen::VectorXd& noise_variance, const Eigen::SparseMatrix<double>& v2p,
                         const Eigen::VectorXd& pupil_weight);
/// Weighted least squares, the reference for the tests: s2v = (v2s^T C_n^-1 v2s)^+ v2s^T C_n^-1,
/// with the pseudo-inverse truncated at singular values below rcond_cut times the largest (SVD of
/// C_n^-1/2 v2s). The report's rcond is s_min^2 / s_max^2 of the kept part.
Reconstructor compute_least_squares(const Eigen::MatrixXd& v2s, const Eigen::VectorXd& noise_variance,
                                    double rcond_cut = 1e-10);

}  // namespace srtc::reconstruction
