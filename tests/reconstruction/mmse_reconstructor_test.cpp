// Tests of the MMSE reconstructor on a synthetic Fried-geometry gradient interaction matrix (no
// PWFS needed): limits in alpha, the identity on well-sensed patterns, the optimality of the dense
// MMSE against the bi-Laplacian approximation and least squares.
#include "srtc/reconstruction/mmse_reconstructor.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <cstdio>
#include <random>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"

namespace srtc::reconstruction {
namespace {

constexpr double kEps = 2.220446049250313e-16;

// Fried geometry: (n+1)^2 actuators at the corners of n x n subapertures of side d; signals are
// the x and y OPD differences across each subaperture averaged over its two edges (m of OPD per
// subaperture), x-signals first.
struct FriedSystem {
  int n = 0;
  double d = 0.0;
  Eigen::MatrixXd v2s;
  Eigen::MatrixX2d positions;
};

FriedSystem fried(int n, double d) {
  FriedSystem s;
  s.n = n;
  s.d = d;
  const int na = (n + 1) * (n + 1);
  auto a = [&](int ix, int iy) { return iy + (n + 1) * ix; };
  s.v2s = Eigen::MatrixXd::Zero(2 * n * n, na);
  s.positions.resize(na, 2);
  for (int ix = 0; ix <= n; ++ix)
    for (int iy = 0; iy <= n; ++iy) s.positions.row(a(ix, iy)) << (ix - 0.5 * n) * d, (iy - 0.5 * n) * d;
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      const int k = iy + n * ix;
      s.v2s(k, a(ix + 1, iy)) += 0.5;
      s.v2s(k, a(ix + 1, iy + 1)) += 0.5;
      s.v2s(k, a(ix, iy)) -= 0.5;
      s.v2s(k, a(ix, iy + 1)) -= 0.5;
      s.v2s(n * n + k, a(ix, iy + 1)) += 0.5;
      s.v2s(n * n + k, a(ix + 1, iy + 1)) += 0.5;
      s.v2s(n * n + k, a(ix, iy)) -= 0.5;
      s.v2s(n * n + k, a(ix + 1, iy)) -= 0.5;
    }
  return s;
}

constexpr double kR0 = 0.15, kL0 = 25.0;

TEST(VdmCovariance, MatchesVonKarmanAndIsPositiveDefinite) {
  const FriedSystem s = fried(6, 0.5);
  const Eigen::MatrixXd c = vdm_covariance(s.positions, kR0, kL0);
  const double to_opd = std::pow(500e-9 / (2 * M_PI), 2);
  for (int i = 0; i < c.rows(); i += 7)
    for (int j = 0; j < c.cols(); j += 5) {
      const double r = (s.positions.row(i) - s.positions.row(j)).norm();
      EXPECT_NEAR(c(i, j), to_opd * atmos::von_karman_covariance(r, kR0, kL0), 1e-12 * c(0, 0));
    }
  EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(c).info(), Eigen::Success);
}

// alpha -> 0 with a well-posed IM: MMSE -> least squares, and the difference is first order in alpha.
TEST(MmseReconstructor, SmallAlphaTendsToLeastSquares) {
  const FriedSystem geo = fried(5, 0.5);
  std::mt19937 rng(7);
  std::normal_distribution<double> g;
  // A full-rank IM of the same shape as the Fried one: Gaussian entries.
  // Gain: 1 signal unit per nm of OPD (physical scale, so that alpha C_v^-1 is small against the data).
  const double gain = 1e9;
  Eigen::MatrixXd v2s = Eigen::MatrixXd::NullaryExpr(geo.v2s.rows(), geo.v2s.cols(), [&] { return gain * g(rng); });
  // Noise std 100 signal units (100 nm equivalent): the prior is weak but far above rounding.
  Eigen::VectorXd noise = Eigen::VectorXd::Constant(v2s.rows(), 1e4);
  noise.head(10).array() = 4e4;  // non-uniform noise: the weighting matters
  const Reconstructor ls = compute_least_squares(v2s, noise);
  ASSERT_EQ(ls.report.status, Status::kSuccess);
  MmseOptions o;
  double diff[2];
  const double alphas[2] = {1e-2, 1e-4};
  for (int k = 0; k < 2; ++k) {
    o.alpha = alphas[k];
    const Reconstructor r = compute_mmse(v2s, noise, geo.positions, geo.d, o, kR0, kL0);
    ASSERT_TRUE(r.report.ok()) << r.report.message;
    diff[k] = (r.s2v - ls.s2v).norm() / ls.s2v.norm();
  }
  std::printf("relative |s2v_mmse - s2v_ls|: alpha 1e-2 %.3e, alpha 1e-4 %.3e\n", diff[0], diff[1]);
  // First order in alpha: the ratio of the two differences is the ratio of the alphas (100), up to
  // the second-order term (relative size diff[0]).
  EXPECT_NEAR(diff[0] / diff[1], 100.0, 100.0 * (10 * diff[0] + 1e-3));
  EXPECT_LT(diff[1], 1e-3);
}

// Huge alpha: the estimate tends to zero as C_v v2s^T C_n^-1 / alpha.
TEST(MmseReconstructor, HugeAlphaTendsToScaledPriorTimesMatchedFilter) {
  const FriedSystem s = fried(5, 0.5);
  const Eigen::VectorXd noise = Eigen::VectorXd::Constant(s.v2s.rows(), 1e-16);
  MmseOptions o;
  const Eigen::MatrixXd cv = vdm_covariance(s.positions, kR0, kL0);
  const Eigen::MatrixXd limit = cv * s.v2s.transpose() * noise.cwiseInverse().asDiagonal();
  // rel. error ~ lambda_max(v2s^T C_n^-1 v2s) lambda_max(C_v) / alpha; choose alpha so that it is 1e-6.
  const double lam_n = 4.0 / 1e-16 * 2.0;                     // bound on ||v2s||^2 / sigma^2 (row sums <= 2)
  const double lam_c = cv.rowwise().sum().maxCoeff();         // bound on lambda_max(C_v) (positive entries)
  o.alpha = 1e6 * lam_n * lam_c;
  const Reconstructor r = compute_mmse(s.v2s, noise, s.positions, s.d, o, kR0, kL0);
  ASSERT_TRUE(r.report.ok());
  const double rel = (o.alpha * r.s2v - limit).norm() / limit.norm();
  EXPECT_LT(rel, 1e-5);
  const Eigen::VectorXd x = Eigen::VectorXd::LinSpaced(s.v2s.cols(), -1e-6, 1e-6);
  EXPECT_LT((r.s2v * s.v2s * x).norm(), 1e-5 * x.norm());
}

// s2v v2s ~ identity on well-sensed (smooth, piston-free) patterns; the unsensed piston and waffle
// are not reconstructed.
TEST(MmseReconstructor, IdentityOnWellSensedPatterns) {
  const FriedSystem s = fried(12, 0.5);
  const double sigma = 1e-9;  // 1 nm OPD difference noise per signal
  const Eigen::VectorXd noise = Eigen::VectorXd::Constant(s.v2s.rows(), sigma * sigma);
  MmseOptions o;
  o.alpha = 1.0;
  const Reconstructor r = compute_mmse(s.v2s, noise, s.positions, s.d, o, kR0, kL0);
  ASSERT_TRUE(r.report.ok()) << r.report.message;
  EXPECT_GT(r.report.rcond, 0.0);
  const Eigen::MatrixXd rg = r.s2v * s.v2s;
  const double span = s.n * s.d / 2;
  auto pattern = [&](auto f) {
    Eigen::VectorXd x(s.positions.rows());
    for (int i = 0; i < x.size(); ++i) x(i) = f(s.positions(i, 0) / span, s.positions(i, 1) / span);
    return Eigen::VectorXd(x.array() - x.mean());
  };
  const double amp = 1e-6;  // 1 um OPD: signal/noise ~ 100 per subaperture for the lowest modes
  const Eigen::VectorXd patterns[] = {
      pattern([&](double x, double) { return amp * x; }),
      pattern([&](double, double y) { return amp * y; }),
      pattern([&](double x, double y) { return amp * (x * x + y * y); }),
      pattern([&](double x, double y) { return amp * x * y; }),
      pattern([&](double x, double y) { return amp * std::cos(M_PI * x) * std::sin(M_PI * y / 2); }),
  };
  for (const auto& x : patterns) {
    // Piston is not sensed; the prior correlates it with the sensed modes, so compare without it.
    Eigen::VectorXd e = rg * x - x;
    e.array() -= e.mean();
    const double err = e.norm() / x.norm();
    std::printf("s2v v2s on a smooth pattern: relative error %.2e\n", err);
    EXPECT_LT(err, 0.02);
  }
  Eigen::VectorXd waffle(s.positions.rows());
  for (int ix = 0; ix <= s.n; ++ix)
    for (int iy = 0; iy <= s.n; ++iy) waffle(iy + (s.n + 1) * ix) = ((ix + iy) % 2 ? 1.0 : -1.0) * amp;
  EXPECT_LT((s.v2s * waffle).norm(), 1e3 * kEps * amp);  // waffle is invisible to the Fried gradient
  EXPECT_LT((rg * waffle).norm(), 1e-3 * waffle.norm());
}

// Expected squared error, piston excluded (it is not sensed), of the linear estimator R for
// x ~ C_v and noise ~ C_n, with Pi = I - 1 1^T / n:
//   E|Pi (R (G x + n) - x)|^2 = tr(Pi (RG - I) C_v (RG - I)^T Pi) + tr(Pi R C_n R^T Pi).
double mse(const Eigen::MatrixXd& r, const Eigen::MatrixXd& g, const Eigen::MatrixXd& cv, const Eigen::VectorXd& cn) {
  const Eigen::Index n = cv.rows();
  const Eigen::MatrixXd pi = Eigen::MatrixXd::Identity(n, n) - Eigen::MatrixXd::Constant(n, n, 1.0 / n);
  const Eigen::MatrixXd e = pi * (r * g - Eigen::MatrixXd::Identity(n, n));
  const Eigen::MatrixXd pr = pi * r;
  return (e * cv * e.transpose()).trace() + (pr * cn.asDiagonal() * pr.transpose()).trace();
}

// The dense MMSE at alpha = 1 is the optimal linear estimator: no other (bi-Laplacian, least
// squares) has a lower expected error; the bi-Laplacian approximation comes close.
TEST(MmseReconstructor, DenseMmseIsOptimalAndBiLaplacianIsClose) {
  const FriedSystem s = fried(12, 0.5);
  const double sigma = 20e-9;  // noisy regime, where the prior matters
  const Eigen::VectorXd noise = Eigen::VectorXd::Constant(s.v2s.rows(), sigma * sigma);
  const Eigen::MatrixXd cv = vdm_covariance(s.positions, kR0, kL0);
  MmseOptions o;
  o.alpha = 1.0;
  const Reconstructor dense = compute_mmse(s.v2s, noise, s.positions, s.d, o, kR0, kL0);
  o.prior = PriorModel::kBiLaplacian;
  const Reconstructor bilap = compute_mmse(s.v2s, noise, s.positions, s.d, o, kR0, kL0);
  ASSERT_TRUE(dense.report.ok() && bilap.report.ok());
  EXPECT_GT(bilap.report.prior_scale, 0.0);
  // Least squares (pseudo-inverse) estimates the unseen waffle as zero and amplifies the noise.
  const Reconstructor ls = compute_least_squares(s.v2s, noise);
  const double m_dense = mse(dense.s2v, s.v2s, cv, noise);
  const double m_bilap = mse(bilap.s2v, s.v2s, cv, noise);
  const double m_ls = mse(ls.s2v, s.v2s, cv, noise);
  const double n = double(cv.rows());
  std::printf("rms error per actuator, piston removed [nm]: dense MMSE %.2f, bi-Laplacian %.2f, least squares %.2f\n",
              1e9 * std::sqrt(m_dense / n), 1e9 * std::sqrt(m_bilap / n), 1e9 * std::sqrt(m_ls / n));
  const double tol = 1e-9 * m_dense;  // rounding of the traces
  EXPECT_LE(m_dense, m_bilap + tol);
  EXPECT_LE(m_dense, m_ls + tol);
  EXPECT_LT(m_bilap, 1.1 * m_dense);  // measured: +0.8 % in variance
  // Alpha away from 1 is worse too.
  o.prior = PriorModel::kVonKarman;
  o.alpha = 0.1;
  const Reconstructor a01 = compute_mmse(s.v2s, noise, s.positions, s.d, o, kR0, kL0);
  EXPECT_LE(m_dense, mse(a01.s2v, s.v2s, cv, noise) + tol);
}

// The float32-IM path (angle tables: double normal matrix and Cholesky, float solves when the
// factor is well conditioned) against the double path on the same float32 IM: where rcond is
// large the reconstructors agree and the expected error does not move; in the bright-star regime
// (noise far below the prior, rcond ~1e-11 from the Fried waffle) float solves cost 9.5 % of the
// expected error, and the solves run in double.
TEST(MmseReconstructor, FloatImPathMatchesTheDoublePathOrFallsBack) {
  const FriedSystem s = fried(16, 0.5);
  const Eigen::MatrixXf g_f = s.v2s.cast<float>();
  const Eigen::MatrixXd g = g_f.cast<double>();
  const Eigen::MatrixXd cv = vdm_covariance(s.positions, kR0, kL0);
  const Eigen::MatrixXd cvi = cv.inverse();
  int n_float = 0, n_fallback = 0;
  for (double sigma : {2000e-9, 200e-9, 0.2e-9}) {
    const Eigen::VectorXd noise = Eigen::VectorXd::Constant(g.rows(), sigma * sigma);
    const Reconstructor d = compute_mmse_with_prior(g, noise, cvi, 1.0);
    const Reconstructor f = compute_mmse_with_prior(g_f, noise, cvi, 1.0);
    ASSERT_TRUE(d.report.ok() && f.report.ok()) << f.report.message;
    ASSERT_EQ(f.s2v_f.rows(), d.s2v.rows());
    ASSERT_EQ(f.s2v_f.cols(), d.s2v.cols());
    EXPECT_EQ(f.s2v.size(), 0);
    const double rel = (f.s2v_f.cast<double>() - d.s2v).norm() / d.s2v.norm();
    const double md = mse(d.s2v, g, cv, noise), mf = mse(f.s2v_f.cast<double>(), g, cv, noise);
    std::printf("[ measured ] float-IM path, noise %.1f nm: rcond %.1e, %s, ||R_f - R_d|| / ||R_d|| = %.2e, "
                "mse ratio - 1 = %.2e\n",
                sigma * 1e9, d.report.rcond, f.report.double_fallback ? "double fallback" : "float", rel, mf / md - 1.0);
    // Float solves forced (min_rcond_single 0), whatever the conditioning.
    const Reconstructor ff = compute_mmse_with_prior(g_f, noise, cvi, 1.0, 1e-12, 0.0);
    std::printf("[ measured ]   float solves forced: ||R - R_d|| / ||R_d|| = %.2e, mse ratio - 1 = %.2e\n",
                (ff.s2v_f.cast<double>() - d.s2v).norm() / d.s2v.norm(), mse(ff.s2v_f.cast<double>(), g, cv, noise) / md - 1.0);
    EXPECT_EQ(f.report.double_fallback, d.report.rcond < kMinRcondSingleSolve);
    if (f.report.double_fallback) {
      ++n_fallback;
      EXPECT_LT(rel, 1e-6);  // the double result rounded to float
    } else {
      ++n_float;
      EXPECT_LT(rel, 1e-3);
      EXPECT_LT(std::abs(mf / md - 1.0), 1e-6);
    }
  }
  EXPECT_GE(n_float, 1);
  EXPECT_GE(n_fallback, 1);
  // Bad input is refused as on the double path.
  Eigen::MatrixXf bad = g_f;
  bad(3, 4) = std::nanf("");
  const Eigen::VectorXd noise = Eigen::VectorXd::Constant(g.rows(), 1e-18);
  EXPECT_THROW(compute_mmse_with_prior(bad, noise, Eigen::MatrixXd::Identity(g.cols(), g.cols()), 1.0), InvalidArgument);
  EXPECT_THROW(compute_mmse_with_prior(g_f, noise.head(3), Eigen::MatrixXd::Identity(g.cols(), g.cols()), 1.0),
               DimensionMismatch);
}

TEST(MmseReconstructor, RejectsBadInputs) {
  const FriedSystem s = fried(3, 0.5);
  MmseOptions o;
  EXPECT_THROW(compute_mmse(s.v2s, Eigen::VectorXd::Ones(3), s.positions, s.d, o, kR0, kL0), DimensionMismatch);
  EXPECT_THROW(compute_mmse(s.v2s, Eigen::VectorXd::Zero(s.v2s.rows()), s.positions, s.d, o, kR0, kL0),
               InvalidArgument);
  o.alpha = -1;
  EXPECT_THROW(compute_mmse(s.v2s, Eigen::VectorXd::Ones(s.v2s.rows()), s.positions, s.d, o, kR0, kL0), ConfigError);
  Problems p;
  MmseOptions().validate(p, "reconstruction");
  EXPECT_TRUE(p.empty());
}


// The static error against a brute-force evaluation with dense matrices, and its two limits: a
// perfect noise-free reconstructor has none; R = 0 leaves the whole piston-removed prior.
TEST(StaticError, MatchesTheDenseDefinitionAndItsLimits) {
  std::srand(5);
  const int n = 12, m = 30, npix = 40;
  const Eigen::MatrixXd g = Eigen::MatrixXd::Random(m, n);
  const Eigen::MatrixXd a = Eigen::MatrixXd::Random(n, n);
  const Eigen::MatrixXd cv = a * a.transpose() + Eigen::MatrixXd::Identity(n, n);
  const Eigen::VectorXd noise = 0.1 + Eigen::ArrayXd::Random(m).abs();
  Eigen::MatrixXd pd = (Eigen::MatrixXd::Random(npix, n).array() > 0.3).cast<double>();
  const Eigen::SparseMatrix<double> v2p = pd.sparseView();
  const Eigen::VectorXd w = Eigen::ArrayXd::Random(npix).abs();
  const Eigen::MatrixXd r = Eigen::MatrixXd::Random(n, m) * 0.1;
  // Dense: e = P (I - R G) v - P R n; sigma^2 = E[e^T W' e] / S with W' = W - w w^T / S.
  const double s = w.sum();
  const Eigen::MatrixXd wp = Eigen::MatrixXd(w.asDiagonal()) - w * w.transpose() / s;
  const Eigen::MatrixXd e = Eigen::MatrixXd::Identity(n, n) - r * g;
  const double model = (pd * e * cv * e.transpose() * pd.transpose() * wp).trace() / s;
  const double nois = (pd * r * noise.asDiagonal() * r.transpose() * pd.transpose() * wp).trace() / s;
  const StaticError se = static_error(r, g, cv, noise, v2p, w);
  EXPECT_NEAR(se.model_rms_m, std::sqrt(model), 1e-10 * std::sqrt(model));
  EXPECT_NEAR(se.noise_rms_m, std::sqrt(nois), 1e-10 * std::sqrt(nois));
  EXPECT_NEAR(se.total_rms_m, std::sqrt(model + nois), 1e-10);
  // Perfect reconstructor of a square invertible sensor, no noise.
  const Eigen::MatrixXd gs = Eigen::MatrixXd::Random(n, n) + 3 * Eigen::MatrixXd::Identity(n, n);
  const StaticError perfect = static_error(gs.inverse(), gs, cv, Eigen::VectorXd::Constant(n, 1e-300), v2p, w);
  EXPECT_LT(perfect.total_rms_m, 1e-6);
  const StaticError none = static_error(Eigen::MatrixXd::Zero(n, m), g, cv, noise, v2p, w);
  EXPECT_NEAR(none.total_rms_m, std::sqrt((pd * cv * pd.transpose() * wp).trace() / s), 1e-9);
  EXPECT_THROW(static_error(r, g.topRows(m - 1), cv, noise, v2p, w), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::reconstruction
