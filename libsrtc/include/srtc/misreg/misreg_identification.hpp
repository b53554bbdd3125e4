#pragma once
// Identification of the M4 mis-registration from a measured modal interaction matrix, in the
// style of SPRINT (Heritier-Salama et al. 2021, as in OOPAO); derivation and limits in
// libsrtc/doc/misregistration.md.
//
// Synthetic modal IM of the M4 modes `modes` for a mis-registration p (the calibration's model):
//   D(p) = v2s C(p) m2c(:, modes)                     n_signals x n_modes [signal units per mode unit]
//   C(p) = (v2p^T W v2p + r I)^-1 v2p^T W c2p(theta, p)   M4 commands -> VDM coefficients (fit of
//          the mis-registered M4 OPD onto the virtual DM, W = diag(pupil transmission),
//          r = vdm_fit_ridge x mean(diag(v2p^T W v2p)))
// Parameters x (5, "edge units": one unit moves the pupil edge by one subaperture, d = subaperture
// size, R = pupil radius):
//   x = [shift_x_m / d, shift_y_m / d, rotation_rad R / d, (magnification_x - 1) R / d,
//        (magnification_y - 1) R / d]
// Sensitivities by central differences, cached for the modes and the linearisation point:
//   S_i = (D(x + h e_i) - D(x - h e_i)) / (2 h)       h = options.step_edge_subapertures
// Model of the measurement M (n_signals x n_modes) with optical gains g (one, or one per mode):
//   M = D(x) diag(g) + noise
// Gauss-Newton on (x, g): per iteration, with D re-evaluated at the current x, J = [S_i diag(g) | D],
// solve (J^T Wn J) [dx; dg] = J^T Wn vec(M - D diag(g))
// (Wn = inverse noise variance of each entry, or the identity), the step dx limited to
// options.max_step_edge_subapertures, until every step is below its tolerance:
//   |dx_i| < max(options.tolerance_edge_subapertures, options.tolerance_std_fraction sigma_i)
// with sigma_i the standard deviation of parameter i from the covariance below, evaluated at the
// iteration's linearisation (edge units): with a noisy measurement the iterate stops once it moves
// by a small fraction of its own uncertainty (the absolute tolerance alone asks for steps far below
// the noise, which a Gauss-Newton with a large residual reaches only slowly, if at all).
// The sensitivities S of each iteration (options.jacobian):
//   exact:   S recomputed by central differences at every iterate (11 evaluations of D per iteration)
//   broyden: S of the start point, then Broyden's rank-one secant update after each step with
//            |dx|_inf >= h / 10 (shorter steps leave S as it is)
//            S_i += (dD - sum_j S_j dx_j) dx_i / |dx|^2   (dD = D(x_new) - D(x_old); 1 evaluation)
//   fixed:   S of the start point throughout (SPRINT's quasi-Newton; 1 evaluation)
// Covariance of the estimate: cov = (J^T Wn J)^-1 with the given noise variances, or
// sigma^2 (J^T J)^-1 with sigma^2 = |r|^2 / (n_entries - n_unknowns) estimated from the residual.
//
// Not real-time: everything here allocates (a set-up tool, seconds).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/status.hpp"
#include "srtc/geometry/misregistration.hpp"

namespace srtc::misreg {

/// The identified parameters, in the order of x above.
inline constexpr int kNumParameters = 5;
/// Field name of parameter i of geometry::Misregistration ("shift_x_m", ...).
std::string_view parameter_name(int i);

/// Edge units (x above) <-> Misregistration.
struct ParameterScale {
  double subaperture_m = 0.0;   ///< d [m].
  double pupil_radius_m = 0.0;  ///< R [m].
  geometry::Misregistration to_misregistration(const Eigen::Matrix<double, kNumParameters, 1>& x) const;
  Eigen::Matrix<double, kNumParameters, 1> to_edge_units(const geometry::Misregistration& m) const;
  /// d(natural unit of parameter i) / d(edge unit): [m, m, deg, 1, 1] per edge unit.
  Eigen::Matrix<double, kNumParameters, 1> natural_per_edge_unit() const;
};

/// How the optical gain of the measured IM is modelled.
enum class GainModel {
  kNone,     ///< g = 1 (the measurement is in the model's optical-gain regime).
  kScalar,   ///< One gain for every mode.
  kPerMode,  ///< One gain per mode (absorbs any per-mode scaling of the measurement).
};
std::string_view to_string(GainModel g);
bool parse(std::string_view text, GainModel& out);
std::vector<std::string_view> enum_names(GainModel);

/// How the sensitivities follow the iterate (see the formulas at the top).
enum class Jacobian {
  kExact,    ///< Central differences at every iterate: 11 evaluations of D per iteration.
  kBroyden,  ///< Start-point sensitivities with Broyden's secant update: 1 evaluation per iteration.
  kFixed,    ///< Start-point sensitivities throughout (SPRINT): 1 evaluation per iteration.
};
std::string_view to_string(Jacobian j);
bool parse(std::string_view text, Jacobian& out);
std::vector<std::string_view> enum_names(Jacobian);

/// Bounds of the options (validate()).
inline constexpr int kMaxIdentificationModes = 1000;
inline constexpr int kMaxIterations = 1000;

/// Options of the identification (section `misregistration:` of a configuration is not used: the
/// CLI flags and these defaults set them).
struct IdentificationOptions {
  /// Modes selected automatically when the caller gives none: this many (SPRINT uses tens of
  /// modes). 50, the top of the 20-50: at full METIS scale with a magnitude-8 star and one
  /// push-pull per mode 30 modes missed the 0.05 deg rotation target on one noise seed in three,
  /// 50 met every target (misregistration.md).
  int n_modes = 50;
  /// Automatic selection: candidates are modes 0 .. n_candidate_modes-1 of the calibration's basis
  /// (the lowest-order KL modes, well inside the PWFS's linear range and well fitted by the VDM);
  /// the modes are picked round robin over the five parameters, each taking its most sensitive
  /// remaining candidate (relative sensitivity |S_i(:, k)| / |D(:, k)|). 100: the selection costs
  /// 11 model evaluations of this many columns (at full scale 14 s for 100 at load 4), and the
  /// 50 modes of 100 met the full-scale targets.
  int n_candidate_modes = 100;
  /// Optical-gain model of the measurement.
  GainModel gain = GainModel::kScalar;
  /// Central-difference step h [edge units]. 0.1 edge subaperture: well inside the linear range of
  /// D(x) (the capture range is several subapertures) and far above round-off.
  double step_edge_subapertures = 0.1;
  /// Gauss-Newton iterations at most.
  int max_iterations = 20;
  /// Converged when every |dx_i| < this [edge units] (1e-4 subaperture: 100 x below the accuracy asked),
  /// or below tolerance_std_fraction of its standard deviation (formula at the top).
  double tolerance_edge_subapertures = 1e-4;
  /// Converged also when every |dx_i| < this fraction of parameter i's standard deviation (0: the
  /// absolute tolerance alone). 0.1: the estimate moves by a tenth of its uncertainty, chi^2 by
  /// ~0.01 per parameter, a change with no statistical meaning; iterating further chases the noise
  /// (with a residual dominated by noise the exact Gauss-Newton can end in a cycle of such steps).
  double tolerance_std_fraction = 0.1;
  /// Largest step of one iteration, per parameter [edge units] (a simple trust region).
  double max_step_edge_subapertures = 1.0;
  /// Sensitivities per iteration: broyden (default), exact or fixed (formulas at the top).
  /// broyden: 1 evaluation of D per iteration instead of exact's 11, so at full scale with 50
  /// modes it identifies in 8-9 s (exact 26-40 s), within one sigma of exact; fixed: on the
  /// 16 x 16 test system it did not converge with all five parameters at 0.25-0.4 edge
  /// subaperture together, broyden did (misregistration.md).
  Jacobian jacobian = Jacobian::kBroyden;
  /// A parameter whose sensitivity orthogonal to the other parameters and the gains is below this
  /// fraction of the strongest parameter's is "not seen" by the mode set: identify() refuses.
  double min_visibility = 1e-3;
  /// Ridge r of the VDM fit, relative to mean(diag(v2p^T W v2p)) (keeps poorly illuminated edge
  /// actuators bounded; 1e-6 changes well-illuminated coefficients by ~1e-6 relative).
  double vdm_fit_ridge = 1e-6;

  template <class V>
  void visit_fields(V& v) {
    v.field("n_modes", n_modes, "Modes selected automatically (when none are given).");
    v.field("n_candidate_modes", n_candidate_modes, "Automatic selection: candidates are the first this many modes.");
    v.field("gain", gain, "Optical gain of the measurement: none, scalar or per_mode.");
    v.field("step_edge_subapertures", step_edge_subapertures, "Finite-difference step [edge subapertures].");
    v.field("max_iterations", max_iterations, "Gauss-Newton iterations at most.");
    v.field("tolerance_edge_subapertures", tolerance_edge_subapertures, "Convergence: largest step [edge subapertures].");
    v.field("tolerance_std_fraction", tolerance_std_fraction, "Convergence also when every step < this fraction of its std.");
    v.field("max_step_edge_subapertures", max_step_edge_subapertures, "Largest step per iteration [edge subapertures].");
    v.field("jacobian", jacobian, "Sensitivities per iteration: exact, broyden or fixed.");
    v.field("min_visibility", min_visibility, "Refuse parameters seen less than this fraction of the strongest.");
    v.field("vdm_fit_ridge", vdm_fit_ridge, "Ridge of the M4 -> VDM fit, relative to the mean normal diagonal.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// What the synthetic modal IM needs (from a calibration, or a test).
struct ModelInputs {
  Eigen::MatrixXd v2s;               ///< n_signals x n_vdm VDM interaction matrix [signal / m OPD].
  Eigen::SparseMatrix<double> v2p;   ///< N_pix x n_vdm VDM influence functions (the same VDM columns).
  Eigen::MatrixXd m2c;               ///< n_act x n_modes modal basis [m surface per mode unit].
  /// c2p(theta, p): N_pix x n_act OPD per m of command for the measurement's pupil angle theta.
  std::function<Eigen::SparseMatrix<double>(const geometry::Misregistration&)> c2p;
  Eigen::VectorXd weight;            ///< N_pix pupil transmission of the VDM fit.
  ParameterScale scale;
};

/// Sensitivities at one point for one mode set.
struct Sensitivities {
  geometry::Misregistration at;
  std::vector<int> modes;
  double step_edge_subapertures = 0.0;
  Eigen::MatrixXd d0;                                   ///< D(at), n_signals x n_modes.
  std::array<Eigen::MatrixXd, kNumParameters> d;        ///< S_i [signal units per mode unit per edge unit].
  double time_s = 0.0;
};

/// The synthetic modal IM D(p) (formula above). Factorises v2p^T W v2p once.
class SyntheticModalIm {
 public:
  /// Throws DimensionMismatch naming the first inconsistent pair, InvalidArgument for a
  /// non-finite input, NumericalError when the VDM normal matrix cannot be factorised.
  SyntheticModalIm(ModelInputs inputs, double vdm_fit_ridge);
  ~SyntheticModalIm();
  SyntheticModalIm(SyntheticModalIm&&) noexcept;
  SyntheticModalIm& operator=(SyntheticModalIm&&) noexcept;

  Eigen::Index n_signals() const { return in_.v2s.rows(); }
  Eigen::Index n_modes() const { return in_.m2c.cols(); }
  const ParameterScale& scale() const { return in_.scale; }

  /// D(p)(:, modes): n_signals x modes.size().
  Eigen::MatrixXd im(const geometry::Misregistration& p, const std::vector<int>& modes) const;
  /// D and the five S_i at p (2 x 5 + 1 evaluations).
  Sensitivities sensitivities(const geometry::Misregistration& p, const std::vector<int>& modes, double step) const;

 private:
  /// C(p) m2c(:, modes): the VDM coefficients of the modes (n_vdm x |modes|); D = v2s times this.
  Eigen::MatrixXd vdm_coefficients(const geometry::Misregistration& p, const std::vector<int>& modes) const;

  ModelInputs in_;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The automatic mode set (IdentificationOptions::n_modes, n_candidate_modes), ascending.
/// Throws InvalidArgument when the basis has fewer usable modes than asked.
std::vector<int> select_modes(const SyntheticModalIm& model, const IdentificationOptions& options);

/// Checks a mode set given by hand: not empty, at most kMaxIdentificationModes, every index in
/// 0 .. n_basis_modes-1, none repeated. Throws InvalidArgument naming `what`, the offending index
/// (and, for a repeat, both positions) and the rule.
void check_mode_set(const std::vector<int>& modes, Eigen::Index n_basis_modes, const std::string& what);

/// A mode request in the form `srtc measure-imat --modes` takes: a count "N" (the automatic
/// selection of N modes) or a comma-separated list of mode indices and inclusive ranges
/// ("2,5,9-14"; one index alone is written with a comma: "7,"). Indices keep their order.
struct ModeRequest {
  int count = 0;          ///< > 0: the automatic selection of this many modes (modes empty).
  std::vector<int> modes; ///< Non-empty: these modes (count 0).
};
/// Parses `text` (syntax, count in 1 .. kMaxIdentificationModes, ranges ascending). The indices
/// are checked against the basis by check_mode_set. Throws InvalidArgument naming `what` and the
/// item.
ModeRequest parse_mode_request(std::string_view text, const std::string& what);

/// A measured modal IM (what `srtc measure-imat` writes and a user brings from the system).
struct MeasuredIm {
  Eigen::MatrixXd d;            ///< n_signals x modes.size() [signal units per mode unit].
  std::vector<int> modes;       ///< Column k is the calibration's mode modes[k].
  /// Noise variance of each entry (n_signals x modes.size()); empty: estimated from the residual.
  Eigen::MatrixXd noise_variance;
};

/// One Gauss-Newton iteration.
struct IterationRecord {
  geometry::Misregistration estimate;  ///< After the step.
  double residual_rel = 0.0;           ///< |M - D(x) diag(g)| / |M| before the step.
  double step_edge_subapertures = 0.0; ///< max_i |dx_i|.
  /// max_i |dx_i| / sigma_i (sigma_i of the iteration's linearisation; 0 when noise-free).
  double step_std = 0.0;
};

struct IdentificationReport : Report {
  int iterations = 0;
  bool converged = false;
  /// Converged on the noise rule (a step above tolerance_edge_subapertures but below
  /// tolerance_std_fraction of the standard deviation) rather than on the absolute tolerance.
  bool converged_on_noise = false;
  double initial_residual_rel = 0.0;   ///< |M - D(x0) diag(g0)| / |M|.
  double residual_rel = 0.0;           ///< At the estimate.
  /// Reciprocal condition of the column-scaled Jacobian (sqrt of the eigenvalue ratio of J^T J).
  double rcond = 0.0;
  /// Per parameter: norm of its sensitivity orthogonal to the others and the gains, relative to
  /// the strongest parameter's (1 = independent and strongest; 0 = not seen).
  std::array<double, kNumParameters> visibility{};
  double noise_sigma = 0.0;            ///< Residual rms per entry (an estimate of the noise) [signal units].
  bool noise_given = false;            ///< The covariance uses MeasuredIm::noise_variance.
  double time_s = 0.0;                 ///< identify() without the sensitivity build.
  double time_sensitivities_s = 0.0;   ///< Sensitivity build (0 when cached).
  std::vector<IterationRecord> history;
};

struct IdentificationResult {
  geometry::Misregistration misregistration;
  Eigen::VectorXd gains;               ///< 1 (scalar / none) or modes.size() entries.
  /// Standard deviation of each gain, from the same covariance as std_dev (0 for GainModel::kNone).
  Eigen::VectorXd gain_std_dev;
  /// Covariance of the five parameters in natural units [m^2, m^2, deg^2, 1, 1 and cross terms].
  Eigen::Matrix<double, kNumParameters, kNumParameters> covariance;
  std::array<double, kNumParameters> std_dev{};  ///< sqrt(diag(covariance)).
  std::vector<int> modes;
  IdentificationReport report;
};

/// The identification: a SyntheticModalIm, the options and the sensitivities cached per mode set
/// and linearisation point.
class Identifier {
 public:
  /// Throws ConfigError (options), as SyntheticModalIm for the inputs.
  Identifier(ModelInputs inputs, const IdentificationOptions& options);

  const SyntheticModalIm& model() const { return model_; }
  const IdentificationOptions& options() const { return options_; }

  /// Builds (or returns the cached) sensitivities at `at` for `modes`.
  const Sensitivities& sensitivities(const std::vector<int>& modes, const geometry::Misregistration& at = {});
  /// Installs sensitivities computed elsewhere (an on-disk cache of an earlier run) as the cache:
  /// identify() from s.at for s.modes then uses them. Throws DimensionMismatch unless d0 and every
  /// S_i are n_signals x s.modes.size(), InvalidArgument unless s.step_edge_subapertures is the
  /// options' step, the modes are valid (check_mode_set) and every entry is finite.
  void set_sensitivities(Sensitivities s);
  /// Whether sensitivities(modes, at) would return the cache without computing.
  bool cached(const std::vector<int>& modes, const geometry::Misregistration& at = {}) const;

  /// Estimates the mis-registration from a measured IM, starting from `initial` (sensitivities
  /// cached at `initial`). Throws DimensionMismatch (wrong-size IM or noise variance: expected
  /// n_signals x modes.size()), InvalidArgument (NaN or Inf in the measurement, with its entry;
  /// modes out of range or repeated; an all-zero measurement; a parameter the mode set does not
  /// see, with its name and visibility). Non-convergence comes back as Status::kNoConvergence
  /// and an ill-conditioned fit as kIllConditioned in the report.
  IdentificationResult identify(const MeasuredIm& measured, const geometry::Misregistration& initial = {});

 private:
  SyntheticModalIm model_;
  IdentificationOptions options_;
  std::unique_ptr<Sensitivities> cache_;
};

}  // namespace srtc::misreg
