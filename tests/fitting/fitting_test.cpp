// Tests of the regularised modal fitting (srtc/fitting/fitting.hpp) on a small synthetic system.
#include "srtc/fitting/fitting.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <algorithm>
#include <limits>

#include "srtc/core/error.hpp"
#include "synthetic_system.hpp"

namespace srtc::fitting {
namespace {

using testing_fit::SyntheticSystem;
constexpr double kEpsF = std::numeric_limits<float>::epsilon();

struct Fixture {
  SyntheticSystem sys;
  Eigen::MatrixXd m2c;
  Eigen::VectorXd lambda;
  Eigen::SparseMatrix<double> v2p;
  Eigen::VectorXd w0;
  FittingOptions options;
  FittingCache cache;
  explicit Fixture(double pixel_m = 0.1, int n = 56) : sys(pixel_m, n) {
    sys.kl_basis(m2c, lambda);
    v2p = sys.v2p();
    w0 = sys.pupil(0);
    cache = build_fitting_cache(sys.c2p(0), w0, m2c, lambda, options);
  }
};

double rel_diff(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / b.norm(); }

TEST(FittingOptions, ValidateNamesEveryViolation) {
  FittingOptions o;
  o.alpha_f = -1;
  o.projector_drop_tolerance = 2;
  Problems p;
  o.validate(p, "fitting");
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p.items()[0].path, "fitting.alpha_f");
  EXPECT_EQ(p.items()[1].path, "fitting.projector_drop_tolerance");
  FittingMode m;
  EXPECT_TRUE(parse("exact", m));
  EXPECT_EQ(m, FittingMode::kExact);
  EXPECT_EQ(to_string(FittingMode::kFast), "fast");
  EXPECT_FALSE(parse("quick", m));
}

TEST(Projector, SparseMinusRankOneEqualsDenseDefinition) {
  Fixture f;
  const auto c2p = f.sys.c2p(12.5);
  const Eigen::VectorXd w = f.sys.pupil(12.5);
  const Projector p = make_projector(c2p, w, f.v2p);
  const double sw = w.sum();
  const Eigen::MatrixXd wm = (Eigen::MatrixXd(w.asDiagonal()) - w * w.transpose() / sw) / sw;
  const Eigen::MatrixXd ref = Eigen::MatrixXd(c2p).transpose() * wm * Eigen::MatrixXd(f.v2p);
  // Float storage of S, a, b: relative error a few float epsilons.
  EXPECT_LT(rel_diff(p.dense(), ref), 10 * kEpsF);
  // Each actuator touches only the VDM actuators within its support: P is sparse.
  EXPECT_LT(double(p.s.nonZeros()), 0.5 * double(p.n_act()) * double(p.n_vdm()));
}

TEST(Projector, BlockedThreadedProductEqualsDenseProduct) {
  Fixture f;
  const Projector p = make_projector(f.sys.c2p(7), f.sys.pupil(7), f.v2p);
  // More signals than one block (1024) and not a multiple of it, to exercise the blocking.
  const Eigen::Index n_sig = 1500;
  const Eigen::MatrixXf s2v_t = Eigen::MatrixXf::Random(n_sig, p.n_vdm());
  Eigen::MatrixXf x_t(n_sig, p.n_act());
  apply_projector_transposed(p, s2v_t, x_t);
  const Eigen::MatrixXd ref = (p.dense() * s2v_t.cast<double>().transpose()).transpose();
  // Float accumulation over ~nnz per row terms.
  EXPECT_LT(rel_diff(x_t.cast<double>(), ref), 50 * kEpsF);
  Eigen::MatrixXf bad(n_sig, p.n_act() + 1);
  EXPECT_THROW(apply_projector_transposed(p, s2v_t, bad), DimensionMismatch);
}

TEST(Fitting, FastPathEqualsDirectFormulaAtZeroRotation) {
  Fixture f;
  const auto c2p = f.sys.c2p(0);
  const Eigen::MatrixXd fast = v2m(f.cache, make_projector(c2p, f.w0, f.v2p));
  const Eigen::MatrixXd direct = v2m_direct(c2p, f.w0, f.m2c, f.lambda, f.v2p, f.options.alpha_f);
  // Q and P are float: relative error a few float epsilons times the conditioning of the fit.
  EXPECT_LT(rel_diff(fast, direct), 1e3 * kEpsF) << rel_diff(fast, direct);
}

TEST(Fitting, FastPathAtAnAngleConvergesToDirectFormulaWithSampling) {
  // At theta != 0 the direct formula samples B(theta) on the fixed grid, the fast path uses
  // G(0): they differ only by the pixel sampling of the rotated pupil and influence functions,
  // so the difference must shrink when the pixels shrink.
  const double theta = 17.0;
  double err[2];
  int i = 0;
  for (auto [pix, n] : {std::pair{0.2, 28}, std::pair{0.1, 56}}) {
    Fixture f(pix, n);
    const auto c2p = f.sys.c2p(theta);
    const Eigen::VectorXd w = f.sys.pupil(theta);
    const Eigen::MatrixXd fast = v2m(f.cache, make_projector(c2p, w, f.v2p));
    const Eigen::MatrixXd direct = v2m_direct(c2p, w, f.m2c, f.lambda, f.v2p, f.options.alpha_f, f.cache.scale_s);
    err[i++] = rel_diff(fast, direct);
  }
  std::cout << "fast vs direct at 17 deg: pixel 0.2 m " << err[0] << ", pixel 0.1 m " << err[1] << "\n";
  EXPECT_LT(err[1], err[0]);
  EXPECT_LT(err[1], 0.05);
}

TEST(Fitting, SymmetrisedCacheIsTheSameFromAnyOfTheSixOrientations) {
  // Averaging A over the 60-degree permutation group makes G independent of which of the six
  // equivalent orientations it is built from (without it they differ by the square-grid sampling).
  Fixture f;
  std::vector<std::vector<int>> group{{}};
  for (int a = 0; a < f.sys.n_act(); ++a) group[0].push_back(a);
  const auto p60 = f.sys.perm60();
  for (int k = 1; k < 6; ++k) {
    std::vector<int> next(f.sys.n_act());
    for (int a = 0; a < f.sys.n_act(); ++a) next[a] = p60[group.back()[a]];
    group.push_back(next);
  }
  ASSERT_EQ(*std::min_element(p60.begin(), p60.end()), 0);  // every actuator has an image
  const FittingCache c0 = build_fitting_cache(f.sys.c2p(0), f.w0, f.m2c, f.lambda, f.options, group);
  const FittingCache c60 = build_fitting_cache(f.sys.c2p(60), f.sys.pupil(60), f.m2c, f.lambda, f.options, group);
  const FittingCache plain60 = build_fitting_cache(f.sys.c2p(60), f.sys.pupil(60), f.m2c, f.lambda, f.options);
  const double sym = rel_diff(c60.q.cast<double>(), c0.q.cast<double>());
  const double plain = rel_diff(plain60.q.cast<double>(), f.cache.q.cast<double>());
  std::cout << "Q(60) vs Q(0): symmetrised " << sym << ", plain " << plain << "\n";
  EXPECT_LT(sym, 1e3 * kEpsF);
  EXPECT_GT(plain, sym);
}

TEST(Fitting, M4ModeSampledOnTheVdmIsFittedBackToItself) {
  Fixture f;
  const auto c2p = f.sys.c2p(0);
  const Eigen::MatrixXd fit = v2m(f.cache, make_projector(c2p, f.w0, f.v2p));
  const Eigen::MatrixXd b = Eigen::MatrixXd(c2p) * f.m2c;
  const double sw = f.w0.sum();
  const Eigen::MatrixXd wm = (Eigen::MatrixXd(f.w0.asDiagonal()) - f.w0 * f.w0.transpose() / sw) / sw;
  Eigen::MatrixXd g = b.transpose() * wm * b;
  g.diagonal() += f.cache.penalty;
  for (int k : {1, 2, 3, 5, 8}) {  // low-order modes (0 is the near-piston mode: invisible in W)
    // VDM coefficients = OPD of the mode at the VDM actuators.
    Eigen::VectorXd v(f.sys.n_vdm());
    for (int j = 0; j < f.sys.n_vdm(); ++j) v[j] = f.sys.opd_at(f.m2c.col(k), f.sys.vdm.row(j).transpose());
    const Eigen::VectorXd m = fit * v;
    // Without interpolation error the fit is m_ideal = G^-1 B^T W B e_k = e_k - G^-1 R e_k.
    Eigen::VectorXd ek = Eigen::VectorXd::Unit(f.m2c.cols(), k);
    const Eigen::VectorXd m_ideal = g.ldlt().solve(b.transpose() * wm * b * ek);
    // The fit is a W-contraction: ||m - m_ideal||_G <= ||v2p v - B e_k||_W.
    const Eigen::VectorXd r = f.v2p * v - b * ek;
    const Eigen::VectorXd dm = m - m_ideal;
    const double lhs = std::sqrt(dm.dot(g * dm)), rhs = std::sqrt(r.dot(wm * r));
    EXPECT_LE(lhs, rhs * (1 + 1e3 * kEpsF) + 1e3 * kEpsF * std::sqrt(ek.dot(g * ek))) << "mode " << k;
    // And the mode comes back as itself: coefficient near 1, the rest small.
    EXPECT_NEAR(m[k], 1.0, 0.15) << "mode " << k;
    Eigen::VectorXd others = m;
    others[k] = 0;
    EXPECT_LT(others.norm(), 0.3) << "mode " << k;
  }
}

TEST(Fitting, RegularisationShrinkageVanishesWithAlpha) {
  // Fitting the mode's exact pupil OPD: m = e_k - G^-1 R e_k, and R -> 0 with alpha_f -> 0.
  Fixture f;
  const auto c2p = f.sys.c2p(0);
  const Eigen::SparseMatrix<double> p2p = [&] {  // VDM = the pupil pixels themselves (v2p = I)
    Eigen::SparseMatrix<double> i(f.sys.n_pix(), f.sys.n_pix());
    i.setIdentity();
    return i;
  }();
  const int k = 3;
  const Eigen::VectorXd opd = Eigen::MatrixXd(c2p) * f.m2c.col(k);
  double prev = std::numeric_limits<double>::infinity();
  for (double alpha : {1e-1, 1e-3, 1e-5}) {
    FittingOptions o;
    o.alpha_f = alpha;
    const FittingCache c = build_fitting_cache(c2p, f.w0, f.m2c, f.lambda, o);
    const Eigen::VectorXd m = v2m(c, make_projector(c2p, f.w0, p2p)) * opd;
    const double err = (m - Eigen::VectorXd::Unit(f.m2c.cols(), k)).norm();
    EXPECT_LT(err, prev);
    prev = err;
  }
  EXPECT_LT(prev, 1e-2);
}

TEST(Fitting, ExactMisregistrationModeQuantifiesTheFastApproximation) {
  Fixture f;
  // Reference brute force with the mis-registered M4 (same penalty as the cache).
  double err_fast[3], err_exact[3];
  const double shifts[3] = {0.01, 0.02, 0.04};
  for (int i = 0; i < 3; ++i) {
    geometry::Misregistration m;
    m.shift_x_m = shifts[i];
    const auto c2p = f.sys.c2p(0, m);
    const Projector p = make_projector(c2p, f.w0, f.v2p);
    const Eigen::MatrixXd direct = v2m_direct(c2p, f.w0, f.m2c, f.lambda, f.v2p, f.options.alpha_f, f.cache.scale_s);
    const FittingCache exact = build_fitting_cache_with_penalty(c2p, f.w0, f.m2c, f.cache);
    err_exact[i] = rel_diff(v2m(exact, p), direct);
    err_fast[i] = rel_diff(v2m(f.cache, p), direct);
    std::cout << "shift " << shifts[i] << " m (" << shifts[i] / f.sys.pitch_m * 100
              << " % of the pitch): fast-path relative error " << err_fast[i] << ", exact mode " << err_exact[i]
              << "\n";
    EXPECT_LT(err_exact[i], 1e3 * kEpsF);
  }
  // The fast path's error is first order in the shift: doubling the shift doubles it.
  EXPECT_NEAR(err_fast[1] / err_fast[0], 2.0, 0.5);
  EXPECT_NEAR(err_fast[2] / err_fast[1], 2.0, 0.5);
}

TEST(Fitting, RejectsBadInputs) {
  Fixture f;
  const auto c2p = f.sys.c2p(0);
  EXPECT_THROW(build_fitting_cache(c2p, Eigen::VectorXd::Ones(3), f.m2c, f.lambda, f.options), DimensionMismatch);
  Eigen::VectorXd bad = f.lambda;
  bad[0] = 0;
  EXPECT_THROW(build_fitting_cache(c2p, f.w0, f.m2c, bad, f.options), InvalidArgument);
  FittingOptions o;
  o.alpha_f = 0;
  EXPECT_THROW(build_fitting_cache(c2p, f.w0, f.m2c, f.lambda, o), ConfigError);
}

}  // namespace
}  // namespace srtc::fitting
