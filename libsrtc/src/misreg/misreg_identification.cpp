#include "srtc/misreg/misreg_identification.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <optional>

#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::misreg {

namespace {

using Vec5 = Eigen::Matrix<double, kNumParameters, 1>;

constexpr std::string_view kParameterNames[kNumParameters] = {"shift_x_m", "shift_y_m", "rotation_deg",
                                                               "magnification_x", "magnification_y"};
constexpr EnumName<GainModel> kGainNames[] = {
    {GainModel::kNone, "none"}, {GainModel::kScalar, "scalar"}, {GainModel::kPerMode, "per_mode"}};
constexpr EnumName<Jacobian> kJacobianNames[] = {
    {Jacobian::kExact, "exact"}, {Jacobian::kBroyden, "broyden"}, {Jacobian::kFixed, "fixed"}};

/// Eigenvalues of the scaled normal matrix below this fraction of the largest are dropped from
/// the pseudo-inverse (the rank of a Jacobian in double precision).
constexpr double kPseudoInverseCut = 1e-13;
/// A fit whose scaled Jacobian has a reciprocal condition below this is reported ill-conditioned
/// (the estimate then carries ~1e-6 relative round-off and a large covariance).
constexpr double kIllConditionedRcond = 1e-6;
/// Modes whose IM column norm is below this fraction of the largest candidate's are not usable
/// (piston, modes the PWFS does not see).
constexpr double kMinColumnNormFraction = 1e-6;

std::string size_text(Eigen::Index r, Eigen::Index c) { return std::to_string(r) + " x " + std::to_string(c); }

void check_finite(const Eigen::MatrixXd& m, const std::string& what) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(m(i, j)))
        throw InvalidArgument(what + ": entry (" + std::to_string(i) + ", " + std::to_string(j) + ") is " +
                              value_text(m(i, j)) + "; expected finite values (a corrupt or unfinished measurement?)");
}

/// Pseudo-inverse of a symmetric positive semi-definite matrix through its Jacobi-scaled form;
/// rcond = sqrt(lambda_min / lambda_max) of the scaled matrix (the scaled Jacobian's).
Eigen::MatrixXd scaled_pinv(const Eigen::MatrixXd& n, double* rcond) {
  const Eigen::Index m = n.rows();
  Eigen::VectorXd s(m);
  for (Eigen::Index i = 0; i < m; ++i) s(i) = n(i, i) > 0 ? 1.0 / std::sqrt(n(i, i)) : 1.0;
  const Eigen::MatrixXd ns = s.asDiagonal() * n * s.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(ns);
  const Eigen::VectorXd lam = es.eigenvalues();
  const double lmax = std::max(lam.maxCoeff(), 0.0);
  if (rcond) *rcond = lmax > 0 ? std::sqrt(std::max(lam.minCoeff(), 0.0) / lmax) : 0.0;
  Eigen::VectorXd inv(m);
  for (Eigen::Index i = 0; i < m; ++i) inv(i) = lam(i) > kPseudoInverseCut * lmax ? 1.0 / lam(i) : 0.0;
  const Eigen::MatrixXd pinv = es.eigenvectors() * inv.asDiagonal() * es.eigenvectors().transpose();
  return s.asDiagonal() * pinv * s.asDiagonal();
}

struct Normal {
  Eigen::MatrixXd n;   ///< J^T Wn J.
  Eigen::VectorXd b;   ///< J^T Wn r.
  double r2 = 0.0;     ///< |Wn^(1/2) r|^2.
  double r2_plain = 0.0;  ///< |r|^2 (unweighted).
};

int n_gains(GainModel g, Eigen::Index n_modes) {
  return g == GainModel::kNone ? 0 : g == GainModel::kScalar ? 1 : static_cast<int>(n_modes);
}

/// Degrees of freedom of the residual: n_entries - n_unknowns (the five parameters and the
/// gains), at least 1. The one definition behind both uses of the residual variance
/// sigma^2 = |r|^2 / dof: the standard deviations of the noise rule at every iteration and the
/// covariance and noise estimate at the end.
double residual_dof(Eigen::Index n_signals, Eigen::Index n_modes, int n_gain_unknowns) {
  return std::max(1.0, static_cast<double>(n_signals * n_modes) - (kNumParameters + n_gain_unknowns));
}

/// The factor of (J^T Wn J)^-1 in the covariance: 1 with the given noise variances, else the
/// residual variance |r|^2 / dof (Wn = I).
double covariance_scale(const Normal& ne, bool noise_given, double dof) { return noise_given ? 1.0 : ne.r2 / dof; }

/// Assembles the Gauss-Newton normal equations of M = D diag(g) over (x, g), mode by mode:
/// J_k = [w_k . g_k S_i(:, k) (i = 0..4) | w_k . D(:, k)],  r_k = w_k . (M_k - g_k D_k).
Normal assemble(const Eigen::MatrixXd& m, const Eigen::MatrixXd& d, const std::array<Eigen::MatrixXd, kNumParameters>& s,
                const Eigen::VectorXd& g, GainModel model, const Eigen::MatrixXd& w) {
  const Eigen::Index ns = m.rows(), nm = m.cols();
  const int ng = n_gains(model, nm);
  Normal out;
  out.n = Eigen::MatrixXd::Zero(kNumParameters + ng, kNumParameters + ng);
  out.b = Eigen::VectorXd::Zero(kNumParameters + ng);
  Eigen::MatrixXd a(ns, kNumParameters);
  for (Eigen::Index k = 0; k < nm; ++k) {
    const double gk = model == GainModel::kNone ? 1.0 : model == GainModel::kScalar ? g(0) : g(k);
    const Eigen::VectorXd rp = m.col(k) - gk * d.col(k);
    out.r2_plain += rp.squaredNorm();
    const Eigen::VectorXd r = w.size() ? Eigen::VectorXd(w.col(k).cwiseProduct(rp)) : rp;
    out.r2 += r.squaredNorm();
    for (int i = 0; i < kNumParameters; ++i) a.col(i) = gk * s[i].col(k);
    if (w.size())
      for (int i = 0; i < kNumParameters; ++i) a.col(i).array() *= w.col(k).array();
    out.n.topLeftCorner<kNumParameters, kNumParameters>() += a.transpose() * a;
    out.b.head<kNumParameters>() += a.transpose() * r;
    if (ng == 0) continue;
    const Eigen::VectorXd c = w.size() ? Eigen::VectorXd(w.col(k).cwiseProduct(d.col(k))) : Eigen::VectorXd(d.col(k));
    const Eigen::Index j = kNumParameters + (model == GainModel::kScalar ? 0 : k);
    const Vec5 ac = a.transpose() * c;
    out.n.block(0, j, kNumParameters, 1) += ac;
    out.n.block(j, 0, 1, kNumParameters) += ac.transpose();
    out.n(j, j) += c.squaredNorm();
    out.b(j) += c.dot(r);
  }
  return out;
}

/// Visibility of each parameter: the norm of its Jacobian column orthogonal to all the other
/// columns (Schur complement N_ii - N_io N_oo^+ N_oi), over the largest parameter column norm.
std::array<double, kNumParameters> visibility(const Eigen::MatrixXd& n) {
  std::array<double, kNumParameters> v{};
  double strongest = 0.0;
  for (int i = 0; i < kNumParameters; ++i) strongest = std::max(strongest, std::sqrt(std::max(n(i, i), 0.0)));
  if (!(strongest > 0)) return v;
  const Eigen::Index m = n.rows();
  for (int i = 0; i < kNumParameters; ++i) {
    std::vector<Eigen::Index> others;
    for (Eigen::Index j = 0; j < m; ++j)
      if (j != i) others.push_back(j);
    Eigen::MatrixXd noo(others.size(), others.size());
    Eigen::VectorXd noi(others.size());
    for (size_t a = 0; a < others.size(); ++a) {
      noi(a) = n(others[a], i);
      for (size_t b = 0; b < others.size(); ++b) noo(a, b) = n(others[a], others[b]);
    }
    const double schur = n(i, i) - noi.dot(scaled_pinv(noo, nullptr) * noi);
    v[i] = std::sqrt(std::max(schur, 0.0)) / strongest;
  }
  return v;
}

Vec5 parameters_of(const Eigen::VectorXd& full) { return full.head<kNumParameters>(); }

}  // namespace

std::string_view parameter_name(int i) {
  if (i < 0 || i >= kNumParameters) return "?";
  return kParameterNames[i];
}

std::string_view to_string(GainModel g) { return enum_to_string(g, kGainNames); }
bool parse(std::string_view text, GainModel& out) { return enum_parse(text, out, kGainNames); }
std::vector<std::string_view> enum_names(GainModel) { return enum_names_of(kGainNames); }
std::string_view to_string(Jacobian j) { return enum_to_string(j, kJacobianNames); }
bool parse(std::string_view text, Jacobian& out) { return enum_parse(text, out, kJacobianNames); }
std::vector<std::string_view> enum_names(Jacobian) { return enum_names_of(kJacobianNames); }

geometry::Misregistration ParameterScale::to_misregistration(const Vec5& x) const {
  geometry::Misregistration m;
  const double e = subaperture_m / pupil_radius_m;  // relative edge displacement of one edge unit
  m.shift_x_m = x(0) * subaperture_m;
  m.shift_y_m = x(1) * subaperture_m;
  m.rotation_deg = x(2) * e * 180.0 / std::numbers::pi;
  m.magnification_x = 1.0 + x(3) * e;
  m.magnification_y = 1.0 + x(4) * e;
  return m;
}

Vec5 ParameterScale::to_edge_units(const geometry::Misregistration& m) const {
  const double e = subaperture_m / pupil_radius_m;
  Vec5 x;
  x << m.shift_x_m / subaperture_m, m.shift_y_m / subaperture_m, m.rotation_deg * std::numbers::pi / 180.0 / e,
      (m.magnification_x - 1.0) / e, (m.magnification_y - 1.0) / e;
  return x;
}

Vec5 ParameterScale::natural_per_edge_unit() const {
  const double e = subaperture_m / pupil_radius_m;
  Vec5 f;
  f << subaperture_m, subaperture_m, e * 180.0 / std::numbers::pi, e, e;
  return f;
}

void IdentificationOptions::validate(Problems& problems, const std::string& path) const {
  check_range(problems, join_path(path, "n_modes"), n_modes, 1, kMaxIdentificationModes);
  check_range(problems, join_path(path, "n_candidate_modes"), n_candidate_modes, 1, 100 * kMaxIdentificationModes);
  if (n_candidate_modes < n_modes)
    problems.add(join_path(path, "n_candidate_modes"), value_text(n_candidate_modes),
                 "must be >= n_modes (" + value_text(n_modes) + ")");
  check_range(problems, join_path(path, "step_edge_subapertures"), step_edge_subapertures, 1e-6, 10.0);
  check_range(problems, join_path(path, "max_iterations"), max_iterations, 1, kMaxIterations);
  check_range(problems, join_path(path, "tolerance_edge_subapertures"), tolerance_edge_subapertures, 1e-12, 1.0);
  check_range(problems, join_path(path, "tolerance_std_fraction"), tolerance_std_fraction, 0.0, 1.0);
  check_range(problems, join_path(path, "max_step_edge_subapertures"), max_step_edge_subapertures, 1e-6, 100.0);
  check_range(problems, join_path(path, "min_visibility"), min_visibility, 0.0, 1.0);
  check_range(problems, join_path(path, "vdm_fit_ridge"), vdm_fit_ridge, 0.0, 1.0);
}

// ---- SyntheticModalIm

struct SyntheticModalIm::Impl {
  Eigen::SparseMatrix<double> wv2p_t;  ///< (W v2p)^T, n_vdm x N_pix.
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt;  ///< v2p^T W v2p + r I.
};

SyntheticModalIm::SyntheticModalIm(ModelInputs inputs, double vdm_fit_ridge)
    : in_(std::move(inputs)), impl_(std::make_unique<Impl>()) {
  const Eigen::Index n_vdm = in_.v2s.cols(), n_pix = in_.v2p.rows();
  if (in_.v2p.cols() != n_vdm)
    throw DimensionMismatch(expected_got("mis-registration model: v2p columns", std::to_string(n_vdm) + " (v2s columns)",
                                         std::to_string(in_.v2p.cols()), "v2s and v2p must be of the same VDM actuators"));
  if (in_.weight.size() != n_pix)
    throw DimensionMismatch(expected_got("mis-registration model: pupil weight", std::to_string(n_pix) + " pixels (v2p rows)",
                                         std::to_string(in_.weight.size())));
  if (!in_.c2p) throw InvalidArgument("mis-registration model: no c2p function given");
  if (in_.m2c.cols() == 0 || in_.v2s.rows() == 0 || n_vdm == 0)
    throw InvalidArgument("mis-registration model: empty v2s or m2c (" + size_text(in_.v2s.rows(), n_vdm) + ", " +
                          size_text(in_.m2c.rows(), in_.m2c.cols()) + ")");
  if (!(in_.scale.subaperture_m > 0) || !(in_.scale.pupil_radius_m > 0))
    throw InvalidArgument("mis-registration model: subaperture_m and pupil_radius_m must be > 0, got " +
                          value_text(in_.scale.subaperture_m) + " and " + value_text(in_.scale.pupil_radius_m));
  check_finite(in_.v2s, "mis-registration model: v2s");
  check_finite(in_.m2c, "mis-registration model: m2c");
  const Eigen::SparseMatrix<double> wv2p = in_.weight.asDiagonal() * in_.v2p;
  impl_->wv2p_t = wv2p.transpose();
  Eigen::SparseMatrix<double> a = impl_->wv2p_t * in_.v2p;
  const double mean_diag = a.diagonal().mean();
  if (!(mean_diag > 0)) throw NumericalError("mis-registration model: the VDM influence functions see no pupil (v2p^T W v2p = 0)");
  for (Eigen::Index j = 0; j < n_vdm; ++j) a.coeffRef(j, j) += vdm_fit_ridge * mean_diag;
  impl_->ldlt.compute(a);
  if (impl_->ldlt.info() != Eigen::Success)
    throw NumericalError("mis-registration model: v2p^T W v2p + r I is not positive definite; raise vdm_fit_ridge");
}

SyntheticModalIm::~SyntheticModalIm() = default;
SyntheticModalIm::SyntheticModalIm(SyntheticModalIm&&) noexcept = default;
SyntheticModalIm& SyntheticModalIm::operator=(SyntheticModalIm&&) noexcept = default;

Eigen::MatrixXd SyntheticModalIm::vdm_coefficients(const geometry::Misregistration& p, const std::vector<int>& modes) const {
  const Eigen::SparseMatrix<double> c2p = in_.c2p(p);
  if (c2p.rows() != in_.v2p.rows() || c2p.cols() != in_.m2c.rows())
    throw DimensionMismatch(expected_got("mis-registration model: c2p", size_text(in_.v2p.rows(), in_.m2c.rows()) +
                                                                            " (pupil pixels x M4 actuators)",
                                         size_text(c2p.rows(), c2p.cols())));
  Eigen::MatrixXd m2c_k(in_.m2c.rows(), static_cast<Eigen::Index>(modes.size()));
  for (size_t k = 0; k < modes.size(); ++k) m2c_k.col(k) = in_.m2c.col(modes[k]);
  const Eigen::MatrixXd b = c2p * m2c_k;            // N_pix x k OPD of the modes
  const Eigen::MatrixXd rhs = impl_->wv2p_t * b;    // v2p^T W B
  return impl_->ldlt.solve(rhs);                    // VDM coefficients
}

Eigen::MatrixXd SyntheticModalIm::im(const geometry::Misregistration& p, const std::vector<int>& modes) const {
  const Eigen::MatrixXd v = vdm_coefficients(p, modes);
  Eigen::MatrixXd d(in_.v2s.rows(), v.cols());
  linalg::gemm(1.0, in_.v2s, false, v, false, 0.0, d);  // OpenBLAS dgemm (threaded): the largest product
  return d;
}

Sensitivities SyntheticModalIm::sensitivities(const geometry::Misregistration& p, const std::vector<int>& modes,
                                              double step) const {
  Timer timer;
  Sensitivities s;
  s.at = p;
  s.modes = modes;
  s.step_edge_subapertures = step;
  // The VDM coefficients of the 11 points side by side, then one v2s product for all of them
  // (one large GEMM instead of 11 thin ones).
  const Eigen::Index nk = static_cast<Eigen::Index>(modes.size());
  Eigen::MatrixXd v(in_.v2s.cols(), (2 * kNumParameters + 1) * nk);
  v.leftCols(nk) = vdm_coefficients(p, modes);
  const Vec5 x = in_.scale.to_edge_units(p);
  for (int i = 0; i < kNumParameters; ++i) {
    Vec5 xp = x, xm = x;
    xp(i) += step;
    xm(i) -= step;
    v.middleCols((1 + 2 * i) * nk, nk) = vdm_coefficients(in_.scale.to_misregistration(xp), modes);
    v.middleCols((2 + 2 * i) * nk, nk) = vdm_coefficients(in_.scale.to_misregistration(xm), modes);
  }
  Eigen::MatrixXd d(in_.v2s.rows(), v.cols());
  linalg::gemm(1.0, in_.v2s, false, v, false, 0.0, d);
  s.d0 = d.leftCols(nk);
  for (int i = 0; i < kNumParameters; ++i)
    s.d[i] = (d.middleCols((1 + 2 * i) * nk, nk) - d.middleCols((2 + 2 * i) * nk, nk)) / (2.0 * step);
  s.time_s = timer.elapsed_s();
  return s;
}

std::vector<int> select_modes(const SyntheticModalIm& model, const IdentificationOptions& options) {
  const int n_cand = static_cast<int>(std::min<Eigen::Index>(options.n_candidate_modes, model.n_modes()));
  std::vector<int> cand(n_cand);
  for (int k = 0; k < n_cand; ++k) cand[k] = k;
  const Sensitivities s = model.sensitivities({}, cand, options.step_edge_subapertures);
  const Eigen::VectorXd dn = s.d0.colwise().norm().transpose();
  const double dmax = dn.size() ? dn.maxCoeff() : 0.0;
  std::vector<bool> usable(n_cand), taken(n_cand, false);
  int n_usable = 0;
  for (int k = 0; k < n_cand; ++k) n_usable += (usable[k] = dn(k) > kMinColumnNormFraction * dmax);
  if (n_usable < options.n_modes)
    throw InvalidArgument(expected_got("mis-registration mode selection", "at least " + std::to_string(options.n_modes) +
                                           " modes the PWFS sees among the first " + std::to_string(n_cand),
                                       std::to_string(n_usable), "lower n_modes or raise n_candidate_modes"));
  std::vector<int> chosen;
  for (int round = 0; static_cast<int>(chosen.size()) < options.n_modes; ++round) {
    const int i = round % kNumParameters;
    int best = -1;
    double best_score = -1.0;
    for (int k = 0; k < n_cand; ++k) {
      if (!usable[k] || taken[k]) continue;
      const double score = s.d[i].col(k).norm() / dn(k);
      if (score > best_score) best_score = score, best = k;
    }
    taken[best] = true;
    chosen.push_back(cand[best]);
  }
  std::sort(chosen.begin(), chosen.end());
  return chosen;
}

void check_mode_set(const std::vector<int>& modes, Eigen::Index n_basis_modes, const std::string& what) {
  if (modes.empty()) throw InvalidArgument(what + ": no modes given; expected at least one mode index");
  if (modes.size() > static_cast<size_t>(kMaxIdentificationModes))
    throw InvalidArgument(expected_got(what, "at most " + std::to_string(kMaxIdentificationModes) + " modes",
                                       std::to_string(modes.size())));
  std::map<int, size_t> seen;
  for (size_t p = 0; p < modes.size(); ++p) {
    const int k = modes[p];
    if (k < 0 || k >= n_basis_modes)
      throw InvalidArgument(expected_got(what + ": mode index " + std::to_string(k) + " (position " + std::to_string(p) + ")",
                                         "0 .. " + std::to_string(n_basis_modes - 1) + " (the calibration's modes)",
                                         std::to_string(k)));
    const auto [it, inserted] = seen.emplace(k, p);
    if (!inserted)
      throw InvalidArgument(what + ": mode " + std::to_string(k) + " appears twice (positions " +
                            std::to_string(it->second) + " and " + std::to_string(p) + "); each mode is measured once");
  }
}

namespace {

/// A non-negative decimal integer filling all of `t`, or nullopt.
std::optional<long long> parse_index(std::string_view t) {
  long long v = 0;
  if (t.empty()) return std::nullopt;
  const auto res = std::from_chars(t.data(), t.data() + t.size(), v);
  if (res.ec != std::errc() || res.ptr != t.data() + t.size() || v < 0) return std::nullopt;
  return v;
}

std::string_view trimmed(std::string_view t) {
  while (!t.empty() && std::isspace(static_cast<unsigned char>(t.front()))) t.remove_prefix(1);
  while (!t.empty() && std::isspace(static_cast<unsigned char>(t.back()))) t.remove_suffix(1);
  return t;
}

}  // namespace

ModeRequest parse_mode_request(std::string_view text, const std::string& what) {
  const std::string_view all = trimmed(text);
  ModeRequest r;
  const std::string form =
      " (expected a count N, or mode indices and ranges separated by commas: 2,5,9-14; one range alone: 0-29; "
      "one index alone: 7,)";
  if (all.empty()) throw InvalidArgument(what + ": empty" + form);
  // A count has neither a comma nor a range dash (a leading '-' is a negative count, refused below).
  if (all.find(',') == std::string_view::npos && all.find('-', 1) == std::string_view::npos) {
    const auto n = parse_index(all);
    if (!n) throw InvalidArgument(what + ": '" + std::string(all) + "' is not a count" + form);
    if (*n < 1 || *n > kMaxIdentificationModes)
      throw InvalidArgument(expected_got(what + " (a count)", "1 .. " + std::to_string(kMaxIdentificationModes),
                                         std::string(all)));
    r.count = static_cast<int>(*n);
    return r;
  }
  std::string_view rest = all;
  bool last = false;
  while (!last) {
    const size_t comma = rest.find(',');
    last = comma == std::string_view::npos;
    const std::string_view item = trimmed(rest.substr(0, comma));
    rest = last ? std::string_view{} : rest.substr(comma + 1);
    if (item.empty()) {
      if (last && !r.modes.empty()) break;  // one trailing comma ("7,")
      throw InvalidArgument(what + ": an empty item in '" + std::string(all) + "'" + form);
    }
    const size_t dash = item.find('-', 1);
    const auto lo = parse_index(trimmed(item.substr(0, dash)));
    const auto hi = dash == std::string_view::npos ? lo : parse_index(trimmed(item.substr(dash + 1)));
    if (!lo || !hi) throw InvalidArgument(what + ": '" + std::string(item) + "' is not a mode index or range i-j" + form);
    if (*hi < *lo)
      throw InvalidArgument(what + ": range '" + std::string(item) + "' is descending; expected i-j with i <= j");
    if (*hi > std::numeric_limits<int>::max() ||
        static_cast<long long>(r.modes.size()) + (*hi - *lo + 1) > kMaxIdentificationModes)
      throw InvalidArgument(expected_got(what, "at most " + std::to_string(kMaxIdentificationModes) + " modes",
                                         "'" + std::string(all) + "'"));
    for (long long k = *lo; k <= *hi; ++k) r.modes.push_back(static_cast<int>(k));
  }
  return r;
}

// ---- Identifier

namespace {

const IdentificationOptions& checked(const IdentificationOptions& options) {
  Problems problems;
  options.validate(problems, "misregistration");
  problems.throw_if_any("mis-registration identification options");
  return options;
}

bool same_point(const geometry::Misregistration& a, const geometry::Misregistration& b) {
  return a.shift_x_m == b.shift_x_m && a.shift_y_m == b.shift_y_m && a.rotation_deg == b.rotation_deg &&
         a.magnification_x == b.magnification_x && a.magnification_y == b.magnification_y;
}

}  // namespace

Identifier::Identifier(ModelInputs inputs, const IdentificationOptions& options)
    : model_(std::move(inputs), checked(options).vdm_fit_ridge), options_(options) {}

bool Identifier::cached(const std::vector<int>& modes, const geometry::Misregistration& at) const {
  return cache_ && cache_->modes == modes && same_point(cache_->at, at) &&
         cache_->step_edge_subapertures == options_.step_edge_subapertures;
}

const Sensitivities& Identifier::sensitivities(const std::vector<int>& modes, const geometry::Misregistration& at) {
  if (!cached(modes, at))
    cache_ = std::make_unique<Sensitivities>(model_.sensitivities(at, modes, options_.step_edge_subapertures));
  return *cache_;
}

void Identifier::set_sensitivities(Sensitivities s) {
  check_mode_set(s.modes, model_.n_modes(), "sensitivities");
  const Eigen::Index ns = model_.n_signals(), nm = static_cast<Eigen::Index>(s.modes.size());
  const auto check = [&](const Eigen::MatrixXd& m, const std::string& what) {
    if (m.rows() != ns || m.cols() != nm)
      throw DimensionMismatch(expected_got("sensitivities: " + what, size_text(ns, nm) + " (signals x modes)",
                                           size_text(m.rows(), m.cols())));
    check_finite(m, "sensitivities: " + what);
  };
  check(s.d0, "D");
  for (int i = 0; i < kNumParameters; ++i) check(s.d[i], "S of " + std::string(kParameterNames[i]));
  if (s.step_edge_subapertures != options_.step_edge_subapertures)
    throw InvalidArgument(expected_got("sensitivities: finite-difference step",
                                       value_text(options_.step_edge_subapertures) + " (step_edge_subapertures)",
                                       value_text(s.step_edge_subapertures)));
  cache_ = std::make_unique<Sensitivities>(std::move(s));
}

IdentificationResult Identifier::identify(const MeasuredIm& measured, const geometry::Misregistration& initial) {
  // ---- Checks of the measurement
  const Eigen::Index ns = model_.n_signals();
  const Eigen::Index nm = static_cast<Eigen::Index>(measured.modes.size());
  if (nm == 0) throw InvalidArgument("measured IM: no modes given (MeasuredIm::modes is empty)");
  check_mode_set(measured.modes, model_.n_modes(), "measured IM");
  if (measured.d.rows() != ns || measured.d.cols() != nm)
    throw DimensionMismatch(expected_got("measured IM", size_text(ns, nm) + " (the calibration's signals x the modes given)",
                                         size_text(measured.d.rows(), measured.d.cols()),
                                         "was it measured with another valid-subaperture set, or transposed?"));
  check_finite(measured.d, "measured IM");
  const double m_norm = measured.d.norm();
  if (!(m_norm > 0)) throw InvalidArgument("measured IM: every entry is zero (no signal was recorded)");
  Eigen::MatrixXd w;  // sqrt of the inverse noise variance, or empty
  bool noise_given = false;
  if (measured.noise_variance.size()) {
    if (measured.noise_variance.rows() != ns || measured.noise_variance.cols() != nm)
      throw DimensionMismatch(expected_got("measured IM noise variance", size_text(ns, nm),
                                           size_text(measured.noise_variance.rows(), measured.noise_variance.cols())));
    check_finite(measured.noise_variance, "measured IM noise variance");
    if (measured.noise_variance.maxCoeff() > 0) {
      if (!(measured.noise_variance.minCoeff() > 0))
        throw InvalidArgument("measured IM noise variance: entries must all be > 0 (or all 0 for a noise-free measurement), "
                              "smallest " + value_text(measured.noise_variance.minCoeff()));
      w = measured.noise_variance.cwiseInverse().cwiseSqrt();
      noise_given = true;
    }
  }

  IdentificationResult res;
  res.modes = measured.modes;
  auto& rep = res.report;
  rep.noise_given = noise_given;
  const bool hit = cached(measured.modes, initial);
  const Sensitivities& sens = sensitivities(measured.modes, initial);
  rep.time_sensitivities_s = hit ? 0.0 : sens.time_s;
  Timer timer;
  const ParameterScale& sc = model_.scale();

  // ---- Start: x0 = initial, gains by least squares on D(x0)
  Vec5 x = sc.to_edge_units(initial);
  const int ng = n_gains(options_.gain, nm);
  const double dof = residual_dof(ns, nm, ng);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(std::max(ng, 1));
  // One least-squares gain on D(x0) for every mode (per-mode gains start from it too: far from
  // the truth a single high-order column of D(x0) may correlate negatively with the measurement).
  if (options_.gain != GainModel::kNone) {
    const double g0 = measured.d.cwiseProduct(sens.d0).sum() / sens.d0.squaredNorm();
    if (!std::isfinite(g0) || !(g0 > 0))
      throw InvalidArgument("measured IM: its projection on the model IM gives an optical gain " + value_text(g0) +
                            " (expected > 0); is the measurement of other modes, of the opposite sign, or pure noise?");
    g.setConstant(g0);
  }

  // ---- Visibility of every parameter by this mode set (at the start point)
  {
    const Normal n0 = assemble(measured.d, sens.d0, sens.d, g, options_.gain, w);
    rep.visibility = visibility(n0.n);
    std::string blind;
    for (int i = 0; i < kNumParameters; ++i)
      if (rep.visibility[i] < options_.min_visibility)
        blind += (blind.empty() ? "" : ", ") + std::string(kParameterNames[i]) + " (visibility " + value_text(rep.visibility[i]) + ")";
    if (!blind.empty())
      throw InvalidArgument("mis-registration identification: the " + std::to_string(nm) +
                            " modes given cannot see " + blind + ", below min_visibility " +
                            value_text(options_.min_visibility) +
                            " (the sensitivity left after the other parameters and the optical gains, relative to the "
                            "strongest parameter's); use modes with azimuthal structure and both axes, e.g. the automatic "
                            "KL selection");
  }

  // ---- Gauss-Newton
  Eigen::MatrixXd d = sens.d0;
  std::array<Eigen::MatrixXd, kNumParameters> s = sens.d;
  Vec5 x_prev = x;
  Eigen::MatrixXd d_prev;
  for (int it = 0; it < options_.max_iterations; ++it) {
    if (it > 0) {
      const geometry::Misregistration p = sc.to_misregistration(x);
      if (options_.jacobian == Jacobian::kExact) {
        Sensitivities si = model_.sensitivities(p, measured.modes, options_.step_edge_subapertures);
        d = std::move(si.d0);
        s = std::move(si.d);
      } else {
        d_prev = std::move(d);
        d = model_.im(p, measured.modes);
        if (options_.jacobian == Jacobian::kBroyden) {
          // Broyden's secant update: the new S maps the step just taken onto the change of D it made,
          // over a baseline of at least h / 10 (h: the central differences' step). Shorter steps are
          // skipped (S is then frozen, as in the fixed variant): with a noisy measurement (residual
          // ~ the signal) the iterate crept in short steps whose secants kept moving S, and with it
          // the fixed point, so the steps never fell below the tolerance (full METIS, mK 8: 20
          // iterations, not converged; 13 and converged with the rule). h itself as the baseline
          // froze S too early on the 16 x 16 system (all five parameters: not converged).
          const Vec5 dx = x - x_prev;
          const double dx2 = dx.squaredNorm();
          if (dx.cwiseAbs().maxCoeff() >= 0.1 * options_.step_edge_subapertures) {
            Eigen::MatrixXd r = d - d_prev;
            for (int i = 0; i < kNumParameters; ++i) r -= dx(i) * s[i];
            for (int i = 0; i < kNumParameters; ++i) s[i] += (dx(i) / dx2) * r;
          }
        }
      }
    }
    x_prev = x;
    const Normal ne = assemble(measured.d, d, s, g, options_.gain, w);
    if (it == 0) rep.initial_residual_rel = std::sqrt(ne.r2_plain) / m_norm;
    const Eigen::MatrixXd n_inv = scaled_pinv(ne.n, nullptr);
    const Eigen::VectorXd delta = n_inv * ne.b;
    Vec5 dx = parameters_of(delta);
    double step = dx.cwiseAbs().maxCoeff();
    const double shrink = step > options_.max_step_edge_subapertures ? options_.max_step_edge_subapertures / step : 1.0;
    x += shrink * dx;
    if (ng) g += shrink * delta.tail(ng);
    step *= shrink;
    dx *= shrink;
    // The parameters' standard deviations at this linearisation (edge units; the covariance
    // formula at the top, with the residual before the step when no variances are given).
    const double scale2 = covariance_scale(ne, noise_given, dof);
    bool within = true;
    double step_std = 0.0;
    for (int i = 0; i < kNumParameters; ++i) {
      const double sd = std::sqrt(std::max(n_inv(i, i) * scale2, 0.0));
      if (sd > 0) step_std = std::max(step_std, std::abs(dx(i)) / sd);
      within = within && (std::abs(dx(i)) < options_.tolerance_edge_subapertures ||
                          std::abs(dx(i)) < options_.tolerance_std_fraction * sd);
    }
    rep.iterations = it + 1;
    rep.history.push_back({sc.to_misregistration(x), std::sqrt(ne.r2_plain) / m_norm, step, step_std});
    if (!x.allFinite() || !g.allFinite())
      throw NumericalError("mis-registration identification diverged at iteration " + std::to_string(it + 1));
    if (within) {
      rep.converged = true;
      rep.converged_on_noise = !(step < options_.tolerance_edge_subapertures);
      break;
    }
  }

  // ---- Final residual, conditioning and covariance at the estimate
  res.misregistration = sc.to_misregistration(x);
  {
    Sensitivities fin;
    if (options_.jacobian == Jacobian::kExact) {
      fin = model_.sensitivities(res.misregistration, measured.modes, options_.step_edge_subapertures);
    } else {
      fin.d0 = model_.im(res.misregistration, measured.modes);
      fin.d = s;
    }
    const Normal ne = assemble(measured.d, fin.d0, fin.d, g, options_.gain, w);
    rep.residual_rel = std::sqrt(ne.r2_plain) / m_norm;
    rep.noise_sigma = std::sqrt(ne.r2_plain / dof);
    const Eigen::MatrixXd cov_full = scaled_pinv(ne.n, &rep.rcond) * covariance_scale(ne, noise_given, dof);
    const Vec5 f = sc.natural_per_edge_unit();
    res.covariance = f.asDiagonal() * cov_full.topLeftCorner<kNumParameters, kNumParameters>() * f.asDiagonal();
    for (int i = 0; i < kNumParameters; ++i) res.std_dev[i] = std::sqrt(std::max(res.covariance(i, i), 0.0));
    res.gain_std_dev = Eigen::VectorXd::Zero(std::max(ng, 1));
    for (int k = 0; k < ng; ++k)
      res.gain_std_dev(k) = std::sqrt(std::max(cov_full(kNumParameters + k, kNumParameters + k), 0.0));
  }
  res.gains = g.head(std::max(ng, 1));
  if (ng == 0) res.gains(0) = 1.0;
  rep.time_s = timer.elapsed_s();
  rep.wall_time_s = rep.time_s + rep.time_sensitivities_s;
  if (!rep.converged) {
    rep.status = Status::kNoConvergence;
    rep.message = "no convergence in " + std::to_string(rep.iterations) + " iterations (last step " +
                  value_text(rep.history.back().step_edge_subapertures) + " edge subapertures); the mis-registration may "
                  "be beyond the capture range: start closer (initial estimate) or use the exact jacobian";
  } else if (rep.rcond < kIllConditionedRcond) {
    rep.status = Status::kIllConditioned;
    rep.message = "the Jacobian's reciprocal condition " + value_text(rep.rcond) + " is below " +
                  value_text(kIllConditionedRcond) + ": the parameters are nearly degenerate for these modes";
  } else {
    rep.status = Status::kSuccess;
  }
  return res;
}

}  // namespace srtc::misreg
