#include "srtc/reconstruction/mmse_reconstructor.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_map>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/blas.hpp"
#include "srtc/linalg/dense_solvers.hpp"

namespace srtc::reconstruction {
namespace {

constexpr EnumName<PriorModel> kPriorNames[] = {
    {PriorModel::kVonKarman, "von_karman"},
    {PriorModel::kBiLaplacian, "bi_laplacian"},
};

// (500 nm / 2 pi)^2: phase rad^2 at the r0 wavelength -> OPD m^2.
double opd_per_phase2() {
  const double s = units::kR0ReferenceWavelength_m / (2.0 * units::kPi);
  return s * s;
}

// Squared distances are rounded to this resolution [m^2] to reuse covariance values: lattice
// positions repeat the same few thousand distances; 1e-12 m^2 is far below any physical scale.
constexpr double kDistance2Resolution_m2 = 1e-12;

// Positions are rounded to the lattice; a position further than this fraction of the pitch from
// a lattice node is rejected (the bi-Laplacian needs a lattice).
constexpr double kLatticeTolerance = 1e-3;

template <class Matrix>
void check_inputs(const Matrix& v2s, const Eigen::VectorXd& noise_variance) {
  if (noise_variance.size() != v2s.rows())
    throw DimensionMismatch(expected_got("noise_variance size", std::to_string(v2s.rows()) + " (v2s rows)",
                                         std::to_string(noise_variance.size())));
  if (!(noise_variance.array() > 0.0).all() || !noise_variance.allFinite())
    throw InvalidArgument(expected_got("noise_variance", "all entries finite and > 0", "a zero, negative or NaN entry",
                                       "give every signal its noise variance from the PWFS noise model"));
  if (v2s.cols() == 0 || v2s.rows() == 0)
    throw InvalidArgument(expected_got("v2s", "a non-empty matrix", "0 rows or columns"));
}

/// The inputs of an MMSE with a given prior: sizes, noise, alpha (and finiteness of a float IM).
template <class Matrix>
void check_mmse_inputs(const Matrix& v2s, const Eigen::VectorXd& noise_variance, const Eigen::MatrixXd& prior_inverse,
                       double alpha) {
  check_inputs(v2s, noise_variance);
  const Eigen::Index n = v2s.cols();
  if (prior_inverse.rows() != n || prior_inverse.cols() != n)
    throw DimensionMismatch(expected_got("prior_inverse", std::to_string(n) + " x " + std::to_string(n),
                                         std::to_string(prior_inverse.rows()) + " x " + std::to_string(prior_inverse.cols())));
  if (!(alpha >= 0.0)) throw InvalidArgument(expected_got("alpha", ">= 0", value_text(alpha)));
}

}  // namespace

std::string_view to_string(PriorModel m) { return enum_to_string(m, kPriorNames); }
bool parse(std::string_view text, PriorModel& out) { return enum_parse(text, out, kPriorNames); }
std::vector<std::string_view> enum_names(PriorModel) { return enum_names_of(kPriorNames); }

void MmseOptions::validate(Problems& problems, const std::string& path) const {
  check_greater(problems, join_path(path, "alpha"), alpha, 0.0);
  check_range(problems, join_path(path, "min_rcond"), min_rcond, 0.0, 1.0);
}

Eigen::MatrixXd vdm_covariance(const Eigen::MatrixX2d& positions_m, double r0_m, double L0_m) {
  if (!(r0_m > 0.0) || !(L0_m > 0.0))
    throw InvalidArgument(expected_got("r0_m, L0_m", "> 0", value_text(r0_m) + ", " + value_text(L0_m)));
  const Eigen::Index n = positions_m.rows();
  const double to_opd = opd_per_phase2();
  Eigen::MatrixXd c(n, n);
  std::unordered_map<long long, double> cache;
  cache.reserve(1 << 16);
  for (Eigen::Index j = 0; j < n; ++j) {
    for (Eigen::Index i = j; i < n; ++i) {
      const double r2 = (positions_m.row(i) - positions_m.row(j)).squaredNorm();
      const long long key = std::llround(r2 / kDistance2Resolution_m2);
      auto it = cache.find(key);
      double v;
      if (it == cache.end()) {
        v = to_opd * atmos::von_karman_covariance(std::sqrt(r2), r0_m, L0_m);
        cache.emplace(key, v);
      } else {
        v = it->second;
      }
      c(i, j) = v;
      c(j, i) = v;
    }
  }
  return c;
}

Eigen::SparseMatrix<double> bilaplacian_prior(const Eigen::MatrixX2d& positions_m, double pitch_m, double r0_m,
                                              double L0_m, double* scale_out) {
  if (!(pitch_m > 0.0)) throw InvalidArgument(expected_got("pitch_m", "> 0", value_text(pitch_m)));
  const Eigen::Index n = positions_m.rows();
  if (n == 0) throw InvalidArgument(expected_got("positions_m", "at least one position", "none"));
  const Eigen::Vector2d lo = positions_m.colwise().minCoeff().transpose();
  std::map<std::pair<long, long>, Eigen::Index> node;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d u = (positions_m.row(i).transpose() - lo) / pitch_m;
    const long ix = std::lround(u.x()), iy = std::lround(u.y());
    if (std::abs(u.x() - ix) > kLatticeTolerance || std::abs(u.y() - iy) > kLatticeTolerance)
      throw InvalidArgument(expected_got("position " + std::to_string(i), "on a square lattice of pitch " +
                                         value_text(pitch_m) + " m", "off-lattice offset",
                                         "use the dense von_karman prior for irregular layouts"));
    node[{ix, iy}] = i;
  }
  // L: (L phi)_i = sum over lattice neighbours k present of (phi_k - phi_i).
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(5 * n);
  for (const auto& [key, i] : node) {
    int count = 0;
    const long d[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
    for (const auto& o : d) {
      auto it = node.find({key.first + o[0], key.second + o[1]});
      if (it == node.end()) continue;
      t.emplace_back(i, it->second, 1.0);
      ++count;
    }
    t.emplace_back(i, i, -double(count));
  }
  Eigen::SparseMatrix<double> lap(n, n);
  lap.setFromTriplets(t.begin(), t.end());
  // Var(L phi) for the full 5-point stencil of a stationary field, from the structure function D:
  //   Var = 16 D(d) - 4 D(sqrt2 d) - 2 D(2 d)   (phase rad^2 at 500 nm, converted to OPD m^2).
  const double to_opd = opd_per_phase2();
  auto dstruct = [&](double r) { return to_opd * atmos::von_karman_structure_function(r, r0_m, L0_m); };
  const double var_lap = 16.0 * dstruct(pitch_m) - 4.0 * dstruct(std::sqrt(2.0) * pitch_m) - 2.0 * dstruct(2.0 * pitch_m);
  const double s = 1.0 / var_lap;
  const double c0 = to_opd * atmos::von_karman_covariance(0.0, r0_m, L0_m);
  Eigen::SparseMatrix<double> prior = s * (Eigen::SparseMatrix<double>(lap.transpose()) * lap);
  Eigen::SparseMatrix<double> id(n, n);
  id.setIdentity();
  prior += (1.0 / (double(n) * c0)) * id;
  if (scale_out) *scale_out = s;
  return prior;
}

Reconstructor compute_mmse_with_prior(const Eigen::MatrixXd& v2s, const Eigen::VectorXd& noise_variance,
                                      const Eigen::MatrixXd& prior_inverse, double alpha, double min_rcond) {
  check_mmse_inputs(v2s, noise_variance, prior_inverse, alpha);
  const Eigen::Index n = v2s.cols(), m = v2s.rows();
  Timer total;
  Reconstructor out;
  auto& rep = out.report;
  rep.status = Status::kSuccess;  // the failures below say otherwise
  rep.n_signals = m;
  rep.n_vdm = n;

  // Y = C_n^-1/2 v2s, so that v2s^T C_n^-1 v2s = Y^T Y and v2s^T C_n^-1 = Y^T C_n^-1/2.
  const Eigen::VectorXd inv_sigma = noise_variance.array().rsqrt().matrix();
  Timer t;
  Eigen::MatrixXd normal(n, n);
  {
    Eigen::MatrixXd y = inv_sigma.asDiagonal() * v2s;
    linalg::syrk_transposed(1.0, y, 0.0, normal);
    normal.noalias() += alpha * prior_inverse;
    rep.time_normal_s = t.elapsed_s();
    // Right-hand side R = Y^T C_n^-1/2 (n x m), solved in place below.
    out.s2v = y.transpose() * inv_sigma.asDiagonal();
  }
  t.reset();
  linalg::DenseCholesky chol;
  const Status st = chol.compute(normal);
  rep.time_factor_s = t.elapsed_s();
  rep.rcond = chol.rcond();
  if (st != Status::kSuccess && st != Status::kIllConditioned) {
    rep.status = Status::kNumericalIssue;
    rep.message = "Cholesky of v2s^T C_n^-1 v2s + alpha C_v^-1 failed (not positive definite): increase alpha or "
                  "remove unsensed VDM actuators";
    out.s2v.resize(0, 0);
    rep.wall_time_s = total.elapsed_s();
    return out;
  }
  normal.resize(0, 0);
  t.reset();
  chol.solve_in_place(out.s2v);
  rep.time_solve_s = t.elapsed_s();
  if (rep.rcond < min_rcond) {
    rep.status = Status::kIllConditioned;
    rep.message = "normal matrix rcond " + value_text(rep.rcond) + " < " + value_text(min_rcond);
  }
  rep.wall_time_s = total.elapsed_s();
  return out;
}

FactoredMmse factor_mmse_with_prior(const Eigen::MatrixXf& v2s, const Eigen::VectorXd& noise_variance,
                                    const Eigen::MatrixXd& prior_inverse, double alpha, double min_rcond) {
  check_mmse_inputs(v2s, noise_variance, prior_inverse, alpha);
  const Eigen::Index n = v2s.cols(), m = v2s.rows();
  if (!v2s.allFinite()) throw InvalidArgument(expected_got("v2s", "finite entries", "a NaN or Inf"));
  Timer total;
  FactoredMmse out;
  auto& rep = out.report;
  rep.status = Status::kSuccess;  // the failures below say otherwise
  rep.n_signals = m;
  rep.n_vdm = n;
  const Eigen::VectorXd inv_sigma = noise_variance.array().rsqrt().matrix();
  const Eigen::VectorXf inv_var_f = noise_variance.array().inverse().cast<float>().matrix();
  Timer t;
  Eigen::MatrixXd normal(n, n);
  linalg::prefer_huge_pages(normal.data(), sizeof(double) * static_cast<std::size_t>(normal.size()));
  {
    // Y = C_n^-1/2 v2s in double (the float32 entries are exact in double) and Y^T Y by dsyrk:
    // rounding the normal matrix to float makes it indefinite at full METIS scale (rcond 7e-9).
    Eigen::MatrixXd y(m, n);
    linalg::prefer_huge_pages(y.data(), sizeof(double) * static_cast<std::size_t>(y.size()));
    y = inv_sigma.asDiagonal() * v2s.cast<double>();
    linalg::syrk_transposed(1.0, y, 0.0, normal);
  }
  normal.noalias() += alpha * prior_inverse;
  // B = v2s^T C_n^-1, the transpose of C_n^-1 v2s written tile by tile (a whole-matrix
  // transposed copy walks memory with a stride of m).
  out.b.resize(n, m);
  linalg::prefer_huge_pages(out.b.data(), sizeof(float) * static_cast<std::size_t>(out.b.size()));
  constexpr Eigen::Index kTile = 64;
  for (Eigen::Index i0 = 0; i0 < m; i0 += kTile) {
    const Eigen::Index ni = std::min(kTile, m - i0);
    const auto w = inv_var_f.segment(i0, ni);
    for (Eigen::Index j0 = 0; j0 < n; j0 += kTile) {
      const Eigen::Index nj = std::min(kTile, n - j0);
      out.b.block(j0, i0, nj, ni) = (w.asDiagonal() * v2s.block(i0, j0, ni, nj)).transpose();
    }
  }
  rep.time_normal_s = t.elapsed_s();
  t.reset();
  const Status st = out.cholesky.compute(normal);
  rep.time_factor_s = t.elapsed_s();
  rep.rcond = out.cholesky.rcond();
  if (st != Status::kSuccess && st != Status::kIllConditioned) {
    rep.status = Status::kNumericalIssue;
    rep.message = "Cholesky of v2s^T C_n^-1 v2s + alpha C_v^-1 failed (not positive definite): increase alpha or "
                  "remove unsensed VDM actuators";
  } else if (rep.rcond < min_rcond) {
    rep.status = Status::kIllConditioned;
    rep.message = "normal matrix rcond " + value_text(rep.rcond) + " < " + value_text(min_rcond);
  }
  rep.wall_time_s = total.elapsed_s();
  return out;
}

namespace {
/// Runs solve(X) in float when rcond >= min_rcond_single, else on a double copy rounded back
/// once (float solves would perturb the result by ~ eps_f / rcond). True when double ran.
template <class Solve>
bool solve_with_precision(const FactoredMmse& f, Eigen::MatrixXf& x, Eigen::Index got, const char* what, Solve solve) {
  if (got != f.cholesky.rows())
    throw DimensionMismatch(expected_got(what, std::to_string(f.cholesky.rows()) + " (n_vdm)", std::to_string(got)));
  if (f.report.rcond >= f.min_rcond_single) {
    solve(x);
    return false;
  }
  Eigen::MatrixXd xd = x.cast<double>();
  solve(xd);
  x = xd.cast<float>();
  return true;
}
}  // namespace

bool FactoredMmse::solve_in_place(Eigen::MatrixXf& x) const {
  return solve_with_precision(*this, x, x.rows(), "FactoredMmse::solve_in_place rows",
                              [this](auto& m) { cholesky.solve_in_place(m); });
}

bool FactoredMmse::solve_right_in_place(Eigen::MatrixXf& x) const {
  return solve_with_precision(*this, x, x.cols(), "FactoredMmse::solve_right_in_place columns",
                              [this](auto& m) { cholesky.solve_right_in_place(m); });
}

Reconstructor compute_mmse_with_prior(const Eigen::MatrixXf& v2s, const Eigen::VectorXd& noise_variance,
                                      const Eigen::MatrixXd& prior_inverse, double alpha, double min_rcond,
                                      double min_rcond_single) {
  Timer total;
  FactoredMmse f = factor_mmse_with_prior(v2s, noise_variance, prior_inverse, alpha, min_rcond);
  Reconstructor out;
  out.report = f.report;
  if (!f.report.ok()) {
    out.report.wall_time_s = total.elapsed_s();
    return out;
  }
  Timer t;
  f.min_rcond_single = min_rcond_single;
  out.s2v_f = std::move(f.b);  // R = A^-1 B, solved in place
  out.report.double_fallback = f.solve_in_place(out.s2v_f);
  out.report.time_solve_s = t.elapsed_s();
  out.report.wall_time_s = total.elapsed_s();
  return out;
}

PriorInverse prior_inverse(const Eigen::MatrixX2d& vdm_positions_m, double pitch_m, PriorModel model, double r0_m,
                           double L0_m) {
  Timer t;
  PriorInverse out;
  out.status = Status::kSuccess;  // unless the factorisation below fails
  if (model == PriorModel::kVonKarman) {
    const Eigen::MatrixXd cv = vdm_covariance(vdm_positions_m, r0_m, L0_m);
    linalg::DenseCholesky chol;
    const Status st = chol.compute(cv);
    out.rcond = chol.rcond();
    if (st != Status::kSuccess && st != Status::kIllConditioned) {
      out.status = Status::kNumericalIssue;
      out.message = "Cholesky of the von Karman covariance C_v failed (coincident VDM actuators?)";
      out.wall_time_s = t.elapsed_s();
      return out;
    }
    out.inverse = chol.inverse();
  } else {
    out.inverse = Eigen::MatrixXd(bilaplacian_prior(vdm_positions_m, pitch_m, r0_m, L0_m, &out.scale));
  }
  out.wall_time_s = t.elapsed_s();
  return out;
}

Reconstructor compute_mmse(const Eigen::MatrixXd& v2s, const Eigen::VectorXd& noise_variance,
                           const Eigen::MatrixX2d& vdm_positions_m, double pitch_m, const MmseOptions& options,
                           double r0_m, double L0_m) {
  Problems problems;
  options.validate(problems, "reconstruction");
  problems.throw_if_any("MMSE reconstructor options");
  check_inputs(v2s, noise_variance);
  if (vdm_positions_m.rows() != v2s.cols())
    throw DimensionMismatch(expected_got("vdm_positions_m rows", std::to_string(v2s.cols()) + " (v2s columns)",
                                         std::to_string(vdm_positions_m.rows())));
  const PriorInverse prior = prior_inverse(vdm_positions_m, pitch_m, options.prior, r0_m, L0_m);
  if (!prior.ok()) {
    Reconstructor out;
    out.report.status = prior.status;
    out.report.message = prior.message;
    out.report.n_signals = v2s.rows();
    out.report.n_vdm = v2s.cols();
    return out;
  }
  Reconstructor out = compute_mmse_with_prior(v2s, noise_variance, prior.inverse, options.alpha, options.min_rcond);
  out.report.time_prior_s = prior.wall_time_s;
  out.report.rcond_prior = prior.rcond;
  out.report.prior_scale = prior.scale;
  out.report.wall_time_s += prior.wall_time_s;
  return out;
}

StaticError static_error(const Eigen::MatrixXd& s2v, const Eigen::MatrixXd& v2s, const Eigen::MatrixXd& covariance,
                         const Eigen::VectorXd& noise_variance, const Eigen::SparseMatrix<double>& v2p,
                         const Eigen::VectorXd& pupil_weight) {
  const Eigen::Index n = s2v.rows(), m = s2v.cols();
  if (v2s.rows() != m || v2s.cols() != n || covariance.rows() != n || covariance.cols() != n ||
      noise_variance.size() != m || v2p.cols() != n || v2p.rows() != pupil_weight.size())
    throw DimensionMismatch(expected_got("static_error operands",
                                         "s2v n x m, v2s m x n, C_v n x n, noise m, v2p N_pix x n, weight N_pix",
                                         "s2v " + std::to_string(n) + " x " + std::to_string(m) + ", v2s " +
                                             std::to_string(v2s.rows()) + " x " + std::to_string(v2s.cols()) + ", v2p " +
                                             std::to_string(v2p.rows()) + " x " + std::to_string(v2p.cols())));
  const double sw = pupil_weight.sum();
  if (!(sw > 0)) throw InvalidArgument(expected_got("static_error pupil weight", "a positive sum", value_text(sw)));
  const Eigen::SparseMatrix<double> wv = pupil_weight.asDiagonal() * v2p;
  const Eigen::SparseMatrix<double> h = Eigen::SparseMatrix<double>(v2p.transpose()) * wv;  // v2p^T W v2p
  const Eigen::VectorXd u = v2p.transpose() * pupil_weight;
  auto weighted = [&](const Eigen::MatrixXd& x) {
    double tr = 0.0;
    for (int k = 0; k < h.outerSize(); ++k)
      for (Eigen::SparseMatrix<double>::InnerIterator it(h, k); it; ++it) tr += x(it.col(), it.row()) * it.value();
    return std::max(0.0, (tr - u.dot(x * u) / sw) / sw);
  };
  Eigen::MatrixXd e = -linalg::multiply(s2v, v2s);
  e.diagonal().array() += 1.0;
  const Eigen::MatrixXd ec = linalg::multiply(e, covariance);
  const Eigen::MatrixXd xm = linalg::multiply(ec, e, false, true);
  const Eigen::MatrixXd rn = s2v * noise_variance.cwiseSqrt().asDiagonal();
  const Eigen::MatrixXd xn = linalg::multiply(rn, rn, false, true);
  StaticError out;
  const double vm = weighted(xm), vn = weighted(xn);
  out.model_rms_m = std::sqrt(vm);
  out.noise_rms_m = std::sqrt(vn);
  out.total_rms_m = std::sqrt(vm + vn);
  return out;
}

Reconstructor compute_least_squares(const Eigen::MatrixXd& v2s, const Eigen::VectorXd& noise_variance,
                                    double rcond_cut) {
  check_inputs(v2s, noise_variance);
  Timer total;
  const Eigen::VectorXd inv_sigma = noise_variance.array().rsqrt().matrix();
  const Eigen::MatrixXd y = inv_sigma.asDiagonal() * v2s;
  const linalg::Svd d = linalg::svd(y);
  Reconstructor out;
  out.report.status = Status::kSuccess;  // unless the SVD fails or truncates
  out.report.n_signals = v2s.rows();
  out.report.n_vdm = v2s.cols();
  if (d.status != Status::kSuccess || d.s.size() == 0) {
    out.report.status = Status::kNumericalIssue;
    out.report.message = "SVD of C_n^-1/2 v2s failed";
    return out;
  }
  const double smax = d.s(0);
  Eigen::Index kept = 0;
  while (kept < d.s.size() && d.s(kept) > rcond_cut * smax) ++kept;
  // pinv(Y) = V S^-1 U^T; s2v = pinv(Y) C_n^-1/2.
  const Eigen::MatrixXd vs = d.v.leftCols(kept) * d.s.head(kept).cwiseInverse().asDiagonal();
  out.s2v = vs * (d.u.leftCols(kept).transpose() * inv_sigma.asDiagonal());
  out.report.rcond = kept ? (d.s(kept - 1) * d.s(kept - 1)) / (smax * smax) : 0.0;
  if (kept < d.s.size()) {
    out.report.status = Status::kIllConditioned;
    out.report.message = std::to_string(d.s.size() - kept) + " singular directions truncated (rank deficient IM)";
  }
  out.report.wall_time_s = total.elapsed_s();
  return out;
}

}  // namespace srtc::reconstruction
