// Force-aware and plain KL bases of a small synthetic M4: orthonormality, ordering, span of the
// specific modes, and the force advantage of the force-aware set.
#include "srtc/basis/kl_basis.hpp"

#include <gtest/gtest.h>

#include <cstdio>

#include "synthetic_m4.hpp"

namespace srtc::basis {
namespace {

constexpr double kR0 = 0.15, kL0 = 25.0;

struct Fixture {
  testing_basis::SyntheticM4 m4 = testing_basis::make_synthetic_m4();
  InfluenceCovariance cov = influence_covariance(m4.inputs.c2p, m4.inputs.grid, m4.inputs.pupil, kR0, kL0);
};
const Fixture& fixture() {
  static const Fixture f;
  return f;
}

// B^T W B / N with B = c2p m2c.
Eigen::MatrixXd gram(const KlInputs& in, const Eigen::MatrixXd& m2c) {
  const Eigen::Map<const Eigen::VectorXd> w(in.pupil.data(), in.pupil.size());
  const Eigen::MatrixXd b = in.c2p * m2c;
  return b.transpose() * w.asDiagonal() * b / w.sum();
}

// Relative W-norm residual of fitting target t with the columns of B (orthonormal basis).
double fit_residual(const KlInputs& in, const Eigen::MatrixXd& m2c, const Eigen::VectorXd& t) {
  const Eigen::Map<const Eigen::VectorXd> w(in.pupil.data(), in.pupil.size());
  const Eigen::MatrixXd b = in.c2p * m2c;
  const Eigen::VectorXd coef = b.transpose() * (w.asDiagonal() * t) / w.sum();
  const Eigen::VectorXd r = t - b * coef;
  return std::sqrt(r.dot(w.asDiagonal() * r) / t.dot(w.asDiagonal() * t));
}

class KlBasisTest : public ::testing::TestWithParam<bool> {};

TEST_P(KlBasisTest, OrthonormalOrderedAndDiagonal) {
  const auto& f = fixture();
  KlOptions o;
  o.force_aware = GetParam();
  const ModalBasis b = compute_kl_basis(f.m4.inputs, f.cov, o);
  ASSERT_TRUE(b.report.ok()) << b.report.message;
  const int n = b.report.n_modes;
  EXPECT_EQ(n, b.report.n_visible_actuators);  // the full set
  EXPECT_EQ(b.report.n_specific, 8);
  EXPECT_EQ(b.kind[0], ModeKind::kPetal);
  EXPECT_EQ(b.kind[6], ModeKind::kTip);
  EXPECT_EQ(b.kind[7], ModeKind::kTilt);
  const Eigen::MatrixXd g = gram(f.m4.inputs, b.m2c);
  // Rounding through the seed and KL eigen-decompositions: eps x condition of Delta x n.
  const double tol = 1e-9;
  EXPECT_LT((g - Eigen::MatrixXd::Identity(n, n)).cwiseAbs().maxCoeff(), tol);
  // KL part by decreasing variance, and uncorrelated (double diagonalisation).
  const Eigen::Map<const Eigen::VectorXd> w(f.m4.inputs.pupil.data(), f.m4.inputs.pupil.size());
  const double np = w.sum();
  const Eigen::MatrixXd cmo = b.m2c.transpose() * f.cov.hht_m2 * b.m2c / (np * np);
  const double vmax = b.variance_m2.maxCoeff();
  for (int k = 9; k < n; ++k) EXPECT_LE(b.variance_m2(k), b.variance_m2(k - 1) + 1e-12 * vmax) << k;
  const Eigen::MatrixXd kl = cmo.bottomRightCorner(n - 8, n - 8);
  EXPECT_LT((kl - Eigen::MatrixXd(kl.diagonal().asDiagonal())).cwiseAbs().maxCoeff(), 1e-9 * vmax);
  // Diagnostics: the fitting error decreases and the full set leaves less than the pupil variance.
  EXPECT_GT(b.fitting_error_m2(n - 1), -1e-9 * b.report.pupil_variance_m2);
  EXPECT_LT(b.fitting_error_m2(n - 1), b.report.pupil_variance_m2);
  for (int k = 1; k < n; ++k) EXPECT_LE(b.fitting_error_m2(k), b.fitting_error_m2(k - 1) + 1e-12 * vmax);
}

TEST_P(KlBasisTest, PetalPistonsTipTiltAreInTheSpan) {
  const auto& f = fixture();
  const auto& in = f.m4.inputs;
  KlOptions o;
  o.force_aware = GetParam();
  o.n_modes = 30;  // a truncated set still holds the specific modes
  const ModalBasis b = compute_kl_basis(in, f.cov, o);
  ASSERT_TRUE(b.report.ok()) << b.report.message;
  ASSERT_EQ(b.report.n_modes, 30);
  EXPECT_LT((gram(in, b.m2c) - Eigen::MatrixXd::Identity(30, 30)).cwiseAbs().maxCoeff(), 1e-9);
  // Best possible fit with every actuator (least squares) as the reference.
  const Eigen::Map<const Eigen::VectorXd> w(in.pupil.data(), in.pupil.size());
  const Eigen::MatrixXd h = Eigen::MatrixXd(in.c2p);
  const Eigen::MatrixXd delta = h.transpose() * w.asDiagonal() * h;
  for (int k = 0; k < 8; ++k) {
    Eigen::VectorXd t = Eigen::VectorXd::Zero(in.grid.size());
    for (int ix = 0; ix < in.grid.n; ++ix)
      for (int iy = 0; iy < in.grid.n; ++iy) {
        const auto p = in.grid.index(ix, iy);
        t(p) = k < 6 ? double(in.petal_labels(iy, ix) == k + 1) : (k == 6 ? in.grid.x_m(ix) : in.grid.y_m(iy));
      }
    const Eigen::VectorXd c_ls = delta.ldlt().solve(h.transpose() * (w.asDiagonal() * t));
    const Eigen::VectorXd r_ls = t - h * c_ls;
    const double ls = std::sqrt(r_ls.dot(w.asDiagonal() * r_ls) / t.dot(w.asDiagonal() * t));
    const double res = fit_residual(in, b.m2c, t);
    std::printf("target %d: relative misfit basis %.4f, best M4 fit %.4f\n", k, res, ls);
    // The force penalty may cost a little accuracy on the specific modes; not more than 5 % of the target.
    EXPECT_LT(res, ls + 0.05);
  }
}

INSTANTIATE_TEST_SUITE_P(ForceAwareAndPlain, KlBasisTest, ::testing::Bool());

// The force-aware set needs less actuator force for the same turbulence and number of modes, at a
// comparable fitting error.
TEST(KlBasis, ForceAwareNeedsLessForceThanPlain) {
  const auto& f = fixture();
  KlOptions o;
  const int n_vis = compute_kl_basis(f.m4.inputs, f.cov, o).report.n_visible_actuators;
  for (double fraction : {0.5, 0.8}) {
    o.n_modes = int(fraction * n_vis);
    o.force_aware = true;
    const ModalBasis fa = compute_kl_basis(f.m4.inputs, f.cov, o);
    o.force_aware = false;
    const ModalBasis pl = compute_kl_basis(f.m4.inputs, f.cov, o);
    ASSERT_TRUE(fa.report.ok() && pl.report.ok());
    std::printf("%d of %d modes, r0 %.2f m: force-aware rms force %.4g N, fitting error %.2f nm; plain KL %.4g N, "
                "%.2f nm\n",
                o.n_modes, n_vis, kR0, fa.report.rms_force_n, 1e9 * fa.report.fitting_error_m, pl.report.rms_force_n,
                1e9 * pl.report.fitting_error_m);
    EXPECT_LT(fa.report.rms_force_n, pl.report.rms_force_n);
    // "Comparable": the force-aware set keeps at least 80 % of the correction of the plain set
    // (residual variance within 1.25 x).
    EXPECT_LT(fa.report.fitting_error_m * fa.report.fitting_error_m,
              1.25 * pl.report.fitting_error_m * pl.report.fitting_error_m);
  }
}

// Minimum-force slaving: every mode extends onto the actuators that do not take part with the
// shape of least bending, so those carry no force (f_u = K_uu x_u + K_uv x_v = 0 to rounding),
// and the same visible shapes cost less force than against actuators clamped at zero.
TEST(KlBasis, MinForceSlavingLeavesSlavedActuatorsForceFree) {
  const auto& f = fixture();
  KlOptions o;
  o.min_actuator_overlap = 0.6;  // the outer ring slaved on the small mirror
  o.slaving = Slaving::kMinForce;
  const ModalBasis mf = compute_kl_basis(f.m4.inputs, f.cov, o);
  o.slaving = Slaving::kZero;
  const ModalBasis zr = compute_kl_basis(f.m4.inputs, f.cov, o);
  ASSERT_TRUE(mf.report.ok() && zr.report.ok()) << mf.report.message << zr.report.message;
  const int n_act = mf.report.n_actuators;
  const int n_slaved = n_act - mf.report.n_visible_actuators;
  ASSERT_GT(n_slaved, 5);
  EXPECT_EQ(mf.report.n_slaved_actuators, n_slaved);
  EXPECT_EQ(zr.report.n_slaved_actuators, 0);
  const Eigen::MatrixXd forces_mf = f.m4.inputs.stiffness_n_per_m * mf.m2c;
  const Eigen::MatrixXd forces_zr = f.m4.inputs.stiffness_n_per_m * zr.m2c;
  double slaved_mf = 0, slaved_zr = 0;
  int moving = 0;
  for (int a = 0; a < n_act; ++a) {
    const bool slaved_a = zr.m2c.row(a).cwiseAbs().maxCoeff() == 0.0;
    if (!slaved_a) continue;
    slaved_mf = std::max(slaved_mf, forces_mf.row(a).cwiseAbs().maxCoeff());
    slaved_zr = std::max(slaved_zr, forces_zr.row(a).cwiseAbs().maxCoeff());
    if (mf.m2c.row(a).cwiseAbs().maxCoeff() > 0) ++moving;
  }
  std::printf("slaved %d of %d: max |force| on them %.3g N (min_force) vs %.3g N (zero); rms force %.4g vs %.4g N, "
              "fitting error %.2f vs %.2f nm\n",
              n_slaved, n_act, slaved_mf, slaved_zr, mf.report.rms_force_n, zr.report.rms_force_n,
              1e9 * mf.report.fitting_error_m, 1e9 * zr.report.fitting_error_m);
  EXPECT_EQ(moving, n_slaved);                       // the slaved actuators follow the modes
  EXPECT_LT(slaved_mf, 1e-8 * forces_mf.cwiseAbs().maxCoeff());
  EXPECT_GT(slaved_zr, 1e-2 * forces_zr.cwiseAbs().maxCoeff());  // clamped ones are loaded
  EXPECT_LT(mf.report.rms_force_n, zr.report.rms_force_n);
  // Still an orthonormal basis on the pupil (the slaved actuators' influence functions included).
  const Eigen::MatrixXd g = gram(f.m4.inputs, mf.m2c);
  EXPECT_LT((g - Eigen::MatrixXd::Identity(g.rows(), g.cols())).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(KlBasis, RejectsBadOptionsAndSizes) {
  const auto& f = fixture();
  KlOptions o;
  o.position_damping_m_per_n = 0;
  EXPECT_THROW(compute_kl_basis(f.m4.inputs, f.cov, o), ConfigError);
  Slaving sl = Slaving::kZero;
  EXPECT_FALSE(parse("clamped", sl));
  EXPECT_TRUE(parse("min_force", sl));
  EXPECT_EQ(sl, Slaving::kMinForce);
  KlInputs bad = f.m4.inputs;
  bad.stiffness_n_per_m.resize(3, 3);
  EXPECT_THROW(compute_kl_basis(bad, f.cov, KlOptions{}), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::basis
