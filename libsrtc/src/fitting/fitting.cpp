// Regularised modal fitting (see srtc/fitting/fitting.hpp and libsrtc/doc/fitting.md).
#include "srtc/fitting/fitting.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <thread>

#include "srtc/core/error.hpp"
#include "srtc/core/threads.hpp"
#include "srtc/core/shape.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/linalg/blas.hpp"
#include "srtc/linalg/dense_solvers.hpp"

namespace srtc::fitting {
namespace {

constexpr EnumName<FittingMode> kModeNames[] = {{FittingMode::kFast, "fast"}, {FittingMode::kExact, "exact"}};

/// Signals per block of the sparse x dense kernel: 1024 floats = 4 KiB per row of s2v, so the
/// ~50 rows of s2v one actuator touches (and its neighbours share) stay in L2.
constexpr Eigen::Index kSignalBlock = 1024;

void check_pupil(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w, const char* what) {
  check_size(std::string(what) + " pupil weight", w.size(), c2p.rows(), " (N_pix of c2p)", "sample the pupil on the c2p grid");
  if (!(w.sum() > 0))
    throw InvalidArgument(expected_got(what, "a pupil with positive total transmission", value_text(w.sum()),
                                       "check the pupil options and the grid"));
}

/// Sparse part of A = c2p^T W c2p: c2p^T D c2p / sum(w); rank-one part u u^T with u = c2p^T w / sum(w).
struct SparseMetric {
  Eigen::SparseMatrix<double> s;
  Eigen::VectorXd u;
};
SparseMetric sparse_metric(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w) {
  const double sw = w.sum();
  Eigen::SparseMatrix<double> dc2p = (w / sw).asDiagonal() * c2p;
  SparseMetric m;
  m.s = (c2p.transpose() * dc2p).pruned();
  m.u = c2p.transpose() * w / sw;
  return m;
}

/// G = m2c^T (S - mean_k u_k u_k^T) m2c (double, n_modes x n_modes).
Eigen::MatrixXd modal_metric(const Eigen::SparseMatrix<double>& s, const std::vector<Eigen::VectorXd>& u,
                             const Eigen::MatrixXd& m2c) {
  const Eigen::MatrixXd sm = s * m2c;  // n_act x n_modes
  Eigen::MatrixXd g(m2c.cols(), m2c.cols());
  linalg::gemm(1.0, m2c, true, sm, false, 0.0, g);
  for (const auto& uk : u) {
    const Eigen::VectorXd um = m2c.transpose() * uk;
    g.noalias() -= um * um.transpose() / double(u.size());
  }
  return 0.5 * (g + g.transpose());
}
Eigen::MatrixXd modal_metric(const SparseMetric& a, const Eigen::MatrixXd& m2c) { return modal_metric(a.s, {a.u}, m2c); }

/// Group average of A = S - u u^T over actuator permutations: A_sym(a, b) = mean_k A(p_k[a], p_k[b]).
Eigen::MatrixXd symmetrised_modal_metric(const SparseMetric& a, const std::vector<std::vector<int>>& perms,
                                         const Eigen::MatrixXd& m2c) {
  const Eigen::Index n = a.s.rows();
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<size_t>(a.s.nonZeros()) * perms.size());
  std::vector<Eigen::VectorXd> u;
  for (const auto& perm : perms) {
    check_size("fitting symmetry permutation", static_cast<long long>(perm.size()), n, " entries");
    std::vector<int> inv(n, -1);
    for (Eigen::Index i = 0; i < n; ++i) {
      if (perm[i] < 0 || perm[i] >= n || inv[perm[i]] >= 0)
        throw InvalidArgument(expected_got("fitting symmetry permutation", "a permutation of 0..n_act-1",
                                           "repeated or out-of-range index at " + std::to_string(i)));
      inv[perm[i]] = static_cast<int>(i);
    }
    // A_k(a, b) = A(perm[a], perm[b]): entry (i, j) of A lands at (inv[i], inv[j]).
    for (Eigen::Index k = 0; k < a.s.outerSize(); ++k)
      for (Eigen::SparseMatrix<double>::InnerIterator it(a.s, k); it; ++it)
        t.emplace_back(inv[it.row()], inv[it.col()], it.value() / double(perms.size()));
    Eigen::VectorXd uk(n);
    for (Eigen::Index i = 0; i < n; ++i) uk[i] = a.u[perm[i]];
    u.push_back(std::move(uk));
  }
  Eigen::SparseMatrix<double> s(n, n);
  s.setFromTriplets(t.begin(), t.end());
  return modal_metric(s, u, m2c);
}

FittingCache factor_and_solve(Eigen::MatrixXd g, const Eigen::MatrixXd& m2c, Eigen::VectorXd penalty, double alpha_f,
                              double scale_s, FittingReport* report, const Timer& timer) {
  g.diagonal() += penalty;
  linalg::DenseCholesky chol;  // dpotrf + dpocon (LAPACKE, OpenBLAS threads)
  if (chol.compute(g) != Status::kSuccess && chol.info() != Status::kIllConditioned)
    throw NumericalError(expected_got("fitting normal matrix G = B^T W B + alpha_f s Lambda^-1",
                                      "positive definite", "Cholesky failed",
                                      "increase fitting.alpha_f or check that every modal variance is > 0"));
  FittingCache cache;
  Eigen::MatrixXd q = m2c.transpose();
  chol.solve_in_place(q);  // Q = G^-1 m2c^T (dpotrs)
  cache.q = q.cast<float>();
  cache.penalty = std::move(penalty);
  cache.alpha_f = alpha_f;
  cache.scale_s = scale_s;
  cache.rcond = chol.rcond();
  if (report) {
    report->rcond = cache.rcond;
    report->n_modes = cache.q.rows();
    report->n_act = cache.q.cols();
    // Below this reciprocal condition number float32 products of Q lose every significant digit.
    constexpr double kMinRcond = 1e-7;
    report->status = cache.rcond < kMinRcond ? Status::kIllConditioned : Status::kSuccess;
    report->message = report->status == Status::kSuccess ? "" : "G is ill-conditioned: increase fitting.alpha_f";
    report->wall_time_s = timer.elapsed_s();
  }
  return cache;
}

// One block of signals [s0, s0 + len) for actuators [a_begin, a_end):
//   out(:, a) = -a_a r + sum_k S(a, k) s2v_t(:, k).
// Compiled for AVX-512, AVX2 and a baseline; the loader picks the best for the running CPU.
__attribute__((target_clones("avx512f", "avx2", "default"))) void projector_block(
    const int* outer, const int* inner, const float* values, const float* a, const float* r, const float* src,
    Eigen::Index ld_src, float* dst, Eigen::Index ld_dst, Eigen::Index a_begin, Eigen::Index a_end, Eigen::Index s0,
    Eigen::Index len) {
  for (Eigen::Index act = a_begin; act < a_end; ++act) {
    float* __restrict out = dst + act * ld_dst + s0;
    const float pa = -a[act];
    const float* __restrict rr = r + s0;
    for (Eigen::Index i = 0; i < len; ++i) out[i] = pa * rr[i];
    for (int k = outer[act]; k < outer[act + 1]; ++k) {
      const float v = values[k];
      const float* __restrict col = src + Eigen::Index(inner[k]) * ld_src + s0;
      for (Eigen::Index i = 0; i < len; ++i) out[i] += v * col[i];
    }
  }
}

}  // namespace

std::string_view to_string(FittingMode mode) { return enum_to_string(mode, kModeNames); }
bool parse(std::string_view text, FittingMode& mode) { return enum_parse(text, mode, kModeNames); }
std::vector<std::string_view> enum_names(FittingMode) { return enum_names_of(kModeNames); }

namespace {
constexpr EnumName<PetalModes> kPetalModeNames[] = {
    {PetalModes::kNone, "none"}, {PetalModes::kPiston, "piston"}, {PetalModes::kPistonTipTilt, "piston_tip_tilt"}};
}  // namespace
std::string_view to_string(PetalModes m) { return enum_to_string(m, kPetalModeNames); }
bool parse(std::string_view text, PetalModes& out) { return enum_parse(text, out, kPetalModeNames); }
std::vector<std::string_view> enum_names(PetalModes) { return enum_names_of(kPetalModeNames); }

void FittingOptions::validate(Problems& problems, const std::string& path) const {
  check_greater(problems, join_path(path, "alpha_f"), alpha_f, 0.0);
  check_range(problems, join_path(path, "projector_drop_tolerance"), projector_drop_tolerance, 0.0, 1.0);
}

Eigen::MatrixXd Projector::dense() const {
  Eigen::MatrixXd p = Eigen::MatrixXd(s.cast<double>());
  p.noalias() -= a.cast<double>() * b.cast<double>().transpose();
  return p;
}

Projector make_projector(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w,
                         const Eigen::SparseMatrix<double>& v2p, double drop_tolerance) {
  check_pupil(c2p, w, "make_projector");
  check_size("make_projector v2p rows", v2p.rows(), c2p.rows(), " (N_pix of c2p)", "c2p and v2p must share the pupil grid");
  const double sw = w.sum();
  const Eigen::SparseMatrix<double> dv2p = (w / sw).asDiagonal() * v2p;
  Eigen::SparseMatrix<double> s = c2p.transpose() * dv2p;  // n_act x n_vdm
  double max_abs = 0;
  for (Eigen::Index k = 0; k < s.outerSize(); ++k)
    for (Eigen::SparseMatrix<double>::InnerIterator it(s, k); it; ++it) max_abs = std::max(max_abs, std::abs(it.value()));
  s.prune([&](Eigen::Index, Eigen::Index, double v) { return v != 0.0 && std::abs(v) > drop_tolerance * max_abs; });
  Projector p;
  p.s = s.cast<float>();
  p.s.makeCompressed();
  p.a = (c2p.transpose() * w / sw).cast<float>();
  p.b = (v2p.transpose() * w / sw).cast<float>();
  return p;
}

namespace {
/// work(begin, end) over [0, n) split into equal ranges, one thread each (linalg::threads(),
/// 0 = all cores); serial when there are fewer than two items per thread.
template <class Work>
void for_ranges(Eigen::Index n, const Work& work) {
  const int n_threads = resolve_threads(linalg::threads());
  if (n_threads == 1 || n < 2 * n_threads) {
    work(Eigen::Index(0), n);
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 0; t < n_threads; ++t) pool.emplace_back(work, n * t / n_threads, n * (t + 1) / n_threads);
  for (auto& th : pool) th.join();
}
}  // namespace

// X^T(:, a) = sum_j S(a, j) s2v_t(:, j) - s2v_t b a_a: per actuator a an axpy over contiguous
// columns of s2v_t, blocked over signals; threads split the actuators (disjoint output columns).
void apply_projector_transposed(const Projector& p, const Eigen::Ref<const Eigen::MatrixXf>& s2v_t,
                                Eigen::Ref<Eigen::MatrixXf> x_t) {
  const Eigen::Index n_sig = s2v_t.rows();
  if (s2v_t.cols() != p.n_vdm() || x_t.rows() != n_sig || x_t.cols() != p.n_act())
    throw DimensionMismatch(expected_got("apply_projector_transposed",
                                         "s2v_t n_signals x " + std::to_string(p.n_vdm()) + ", x_t n_signals x " +
                                             std::to_string(p.n_act()),
                                         std::to_string(s2v_t.rows()) + "x" + std::to_string(s2v_t.cols()) + ", " +
                                             std::to_string(x_t.rows()) + "x" + std::to_string(x_t.cols())));
  // Rank-one part: r = s2v_t b (n_signals), X^T -= r a^T.
  const Eigen::VectorXf r = s2v_t * p.b;
  const auto* outer = p.s.outerIndexPtr();
  const auto* inner = p.s.innerIndexPtr();
  const float* values = p.s.valuePtr();
  const float* src = s2v_t.data();
  const Eigen::Index ld_src = s2v_t.outerStride();
  float* dst = x_t.data();
  const Eigen::Index ld_dst = x_t.outerStride();
  auto work = [&](Eigen::Index a_begin, Eigen::Index a_end) {
    for (Eigen::Index s0 = 0; s0 < n_sig; s0 += kSignalBlock)
      projector_block(outer, inner, values, p.a.data(), r.data(), src, ld_src, dst, ld_dst, a_begin, a_end, s0,
                      std::min(kSignalBlock, n_sig - s0));
  };
  for_ranges(p.n_act(), work);
}

Eigen::MatrixXf left_apply_projector(const Projector& p, const Eigen::Ref<const Eigen::MatrixXf>& q) {
  check_size("left_apply_projector Q columns", q.cols(), p.n_act(), " (M4 actuators)");
  const Eigen::Index k = q.rows(), n_vdm = p.n_vdm();
  const Eigen::SparseMatrix<float, Eigen::ColMajor> s = p.s;  // one column per VDM actuator
  const Eigen::VectorXf qa = q * p.a;
  Eigen::MatrixXf f(k, n_vdm);
  linalg::prefer_huge_pages(f.data(), sizeof(float) * static_cast<std::size_t>(f.size()));
  auto work = [&](Eigen::Index j_begin, Eigen::Index j_end) {
    for (Eigen::Index j = j_begin; j < j_end; ++j) {
      auto col = f.col(j);
      col = -p.b[j] * qa;
      for (Eigen::SparseMatrix<float, Eigen::ColMajor>::InnerIterator it(s, j); it; ++it) col += it.value() * q.col(it.index());
    }
  };
  for_ranges(n_vdm, work);
  return f;
}

Eigen::MatrixXd actuator_metric(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w) {
  check_pupil(c2p, w, "actuator_metric");
  const SparseMetric m = sparse_metric(c2p, w);
  Eigen::MatrixXd a = Eigen::MatrixXd(m.s);
  a.noalias() -= m.u * m.u.transpose();
  return a;
}

FittingCache build_fitting_cache(const Eigen::SparseMatrix<double>& c2p0, const Eigen::VectorXd& w,
                                 const Eigen::MatrixXd& m2c, const Eigen::VectorXd& lambda,
                                 const FittingOptions& options, const std::vector<std::vector<int>>& symmetry) {
  return build_fitting(c2p0, w, m2c, lambda, options, symmetry).cache;
}

FittingBuild build_fitting(const Eigen::SparseMatrix<double>& c2p0, const Eigen::VectorXd& w, const Eigen::MatrixXd& m2c,
                           const Eigen::VectorXd& lambda, const FittingOptions& options,
                           const std::vector<std::vector<int>>& symmetry) {
  Timer timer;
  Problems problems;
  options.validate(problems, "fitting");
  problems.throw_if_any("fitting options");
  check_pupil(c2p0, w, "build_fitting_cache");
  if (m2c.rows() != c2p0.cols() || lambda.size() != m2c.cols())
    throw DimensionMismatch(expected_got("build_fitting_cache",
                                         "m2c n_act x n_modes with n_act = " + std::to_string(c2p0.cols()) +
                                             " and lambda of n_modes",
                                         "m2c " + std::to_string(m2c.rows()) + "x" + std::to_string(m2c.cols()) +
                                             ", lambda " + std::to_string(lambda.size())));
  if (!(lambda.minCoeff() > 0))
    throw InvalidArgument(expected_got("build_fitting_cache", "positive modal variances",
                                       "min = " + value_text(lambda.minCoeff()), "drop the modes of zero variance"));
  const SparseMetric metric = sparse_metric(c2p0, w);
  Eigen::MatrixXd g = symmetry.empty() ? modal_metric(metric, m2c) : symmetrised_modal_metric(metric, symmetry, m2c);
  const double s = g.diagonal().mean() * lambda.minCoeff();
  const Eigen::VectorXd penalty = options.alpha_f * s * lambda.cwiseInverse();
  FittingBuild out;
  out.cache = factor_and_solve(std::move(g), m2c, penalty, options.alpha_f, s, &out.report, timer);
  return out;
}

FittingCache build_fitting_cache_with_penalty(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w,
                                              const Eigen::MatrixXd& m2c, const FittingCache& reference) {
  Timer timer;
  check_pupil(c2p, w, "build_fitting_cache_with_penalty");
  if (m2c.rows() != c2p.cols() || reference.penalty.size() != m2c.cols())
    throw DimensionMismatch(expected_got("build_fitting_cache_with_penalty", "m2c matching c2p and the reference cache",
                                         std::to_string(m2c.rows()) + "x" + std::to_string(m2c.cols())));
  Eigen::MatrixXd g = modal_metric(sparse_metric(c2p, w), m2c);
  return factor_and_solve(std::move(g), m2c, reference.penalty, reference.alpha_f, reference.scale_s, nullptr, timer);
}

Eigen::MatrixXd v2m(const FittingCache& cache, const Projector& p) {
  if (cache.n_act() != p.n_act())
    throw DimensionMismatch(expected_got("v2m", "projector with n_act = " + std::to_string(cache.n_act()),
                                         std::to_string(p.n_act())));
  const Eigen::MatrixXd q = cache.q.cast<double>();
  Eigen::MatrixXd out = q * p.s.cast<double>();
  out.noalias() -= (q * p.a.cast<double>()) * p.b.cast<double>().transpose();
  return out;
}

Eigen::MatrixXd v2m_direct(const Eigen::SparseMatrix<double>& c2p, const Eigen::VectorXd& w,
                           const Eigen::MatrixXd& m2c, const Eigen::VectorXd& lambda,
                           const Eigen::SparseMatrix<double>& v2p, double alpha_f, double scale_s) {
  const double sw = w.sum();
  const Eigen::MatrixXd b = Eigen::MatrixXd(c2p) * m2c;                           // B = c2p m2c
  const Eigen::MatrixXd wm = (Eigen::MatrixXd(w.asDiagonal()) - w * w.transpose() / sw) / sw;  // W
  Eigen::MatrixXd g = b.transpose() * wm * b;
  const double s = scale_s > 0 ? scale_s : g.diagonal().mean() * lambda.minCoeff();
  g.diagonal() += alpha_f * s * lambda.cwiseInverse();
  const Eigen::MatrixXd rhs = b.transpose() * wm * Eigen::MatrixXd(v2p);
  return g.ldlt().solve(rhs);
}

}  // namespace srtc::fitting
