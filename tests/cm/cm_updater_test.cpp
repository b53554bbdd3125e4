// Tests of the on-the-fly CM updates (srtc/cm/cm_updater.hpp) on the synthetic system of
// tests/fitting/synthetic_system.hpp, with a random (angle-independent) reconstructor s2v.
#include "srtc/cm/cm_updater.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <limits>

#include "srtc/core/error.hpp"
#include "../fitting/synthetic_system.hpp"

namespace srtc::cm {
namespace {

using testing_fit::SyntheticSystem;
constexpr double kEpsF = std::numeric_limits<float>::epsilon();

double rel_diff(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / b.norm(); }

std::vector<std::vector<int>> rotation_group(const SyntheticSystem& sys) {
  std::vector<std::vector<int>> g(1);
  for (int a = 0; a < sys.n_act(); ++a) g[0].push_back(a);
  const auto p60 = sys.perm60();
  for (int k = 1; k < 6; ++k) {
    std::vector<int> next(sys.n_act());
    for (int a = 0; a < sys.n_act(); ++a) next[a] = p60[g.back()[a]];
    g.push_back(next);
  }
  return g;
}

struct System {
  SyntheticSystem sys;
  Calibration cal;
  AngleModel model;
  fitting::FittingOptions options;
  explicit System(bool spiders = true, bool symmetrise = false, int n_signals = 300) {
    sys.kl_basis(cal.m2c, cal.lambda);
    cal.v2p = sys.v2p();
    cal.pupil_grid = sys.grid;
    // The reconstructor does not depend on the angle; any s2v exercises the algebra.
    std::srand(7);
    cal.s2v = Eigen::MatrixXd::Random(sys.n_vdm(), n_signals);
    cal.alpha = 0.1;
    cal.config_hash = "0123456789abcdef";
    model.c2p = [this](double deg, const geometry::Misregistration& m) { return sys.c2p(deg, m); };
    model.pupil = [this, spiders](double deg) { return sys.pupil(deg, spiders); };
    cal.fitting = fitting::build_fitting_cache(sys.c2p(0), model.pupil(0), cal.m2c, cal.lambda, options,
                                               symmetrise ? rotation_group(sys) : std::vector<std::vector<int>>{});
  }
};

TEST(CmUpdater, FastUpdateEqualsTheDirectFormula) {
  System s;
  CmUpdater up(s.cal, s.model, s.options);
  const CmUpdate u = up.update(0.0, {});
  const CommandMatrix& cm = u.cm;
  const Eigen::MatrixXd ref = s2m_direct(s.cal, s.model, 0.0, {}, s.options.alpha_f);
  ASSERT_EQ(cm.data.rows(), s.cal.n_modes());
  ASSERT_EQ(cm.data.cols(), s.cal.n_signals());
  EXPECT_LT(rel_diff(cm.data.cast<double>(), ref), 1e3 * kEpsF);
  EXPECT_EQ(cm.kind, CmKind::kModal);
  EXPECT_EQ(cm.config_hash, s.cal.config_hash);
  EXPECT_EQ(cm.n_modes, s.cal.n_modes());
  EXPECT_GT(u.timing.projector_nnz, 0);
  EXPECT_GE(u.timing.total_s, u.timing.projector_s);
}

// A factored reconstructor R = A^-1 B (angle tables) gives the CM of R itself, F A^-1 B with
// F = Q P, without forming R: modal and zonal, fast and exact fitting.
TEST(CmUpdater, FactoredReconstructorGivesTheCmOfItsS2v) {
  System s;
  std::srand(11);
  const Eigen::MatrixXf v2s = Eigen::MatrixXf::Random(s.cal.n_signals(), s.cal.n_vdm());
  const Eigen::VectorXd noise = 0.5 + Eigen::ArrayXd::Random(s.cal.n_signals()).abs();
  const Eigen::MatrixXd a = Eigen::MatrixXd::Random(s.cal.n_vdm(), s.cal.n_vdm());
  const Eigen::MatrixXd prior = a * a.transpose() + s.cal.n_vdm() * Eigen::MatrixXd::Identity(s.cal.n_vdm(), s.cal.n_vdm());
  auto f = std::make_shared<const reconstruction::FactoredMmse>(reconstruction::factor_mmse_with_prior(v2s, noise, prior, 0.3));
  ASSERT_TRUE(f->report.ok());
  const reconstruction::Reconstructor r = reconstruction::compute_mmse_with_prior(v2s, noise, prior, 0.3);
  ASSERT_TRUE(r.report.ok());
  const geometry::Misregistration m{0.02, -0.01, 0.3, 1.01, 0.99};
  for (auto mode : {fitting::FittingMode::kFast, fitting::FittingMode::kExact}) {
    s.options.misregistration_mode = mode;
    CmUpdater dense(s.cal, s.model, s.options), factored(s.cal, s.model, s.options);
    dense.set_reconstructor(r.s2v_f);
    factored.set_reconstructor(f);
    for (CmKind kind : {CmKind::kModal, CmKind::kZonal}) {
      const CommandMatrix cd = dense.update(12.5, m, kind).cm;
      const CmUpdate uf = factored.update(12.5, m, kind);
      const CommandMatrix& cf = uf.cm;
      ASSERT_EQ(cf.data.rows(), cd.data.rows());
      ASSERT_EQ(cf.data.cols(), cd.data.cols());
      EXPECT_LT(rel_diff(cf.data.cast<double>(), cd.data.cast<double>()), 1e3 * kEpsF) << to_string(kind);  // float rounding of two orders
      EXPECT_GE(uf.timing.solve_s, 0.0);
    }
  }
  // Switching back to a dense s2v works; a failed factorisation and the petal correction are refused.
  CmUpdater up(s.cal, s.model, s.options);
  up.set_reconstructor(f);
  up.set_reconstructor(r.s2v_f);
  EXPECT_EQ(up.update(3.0, {}).cm.data.rows(), s.cal.n_modes());
  reconstruction::FactoredMmse bad;
  bad.report.status = Status::kNumericalIssue;
  EXPECT_THROW(up.set_reconstructor(std::make_shared<const reconstruction::FactoredMmse>(bad)), InvalidArgument);
}

TEST(CmUpdater, ExactModeEqualsTheDirectFormulaForAnyAngleAndMisregistration) {
  System s;
  s.options.misregistration_mode = fitting::FittingMode::kExact;
  CmUpdater up(s.cal, s.model, s.options);
  geometry::Misregistration m{0.02, -0.01, 0.3, 1.01, 0.99};
  const CommandMatrix cm = up.update(12.5, m).cm;
  EXPECT_EQ(cm.fitting_mode, fitting::FittingMode::kExact);
  EXPECT_DOUBLE_EQ(cm.misregistration.shift_x_m, 0.02);
  const Eigen::MatrixXd ref = s2m_direct(s.cal, s.model, 12.5, m, s.options.alpha_f);
  EXPECT_LT(rel_diff(cm.data.cast<double>(), ref), 1e3 * kEpsF);
}

TEST(CmUpdater, ZonalCmIsM2cTimesModalCm) {
  System s;
  CmUpdater up(s.cal, s.model, s.options);
  const CommandMatrix modal = up.update(5.0, {}).cm;
  const CommandMatrix zonal = up.update(5.0, {}, CmKind::kZonal).cm;
  ASSERT_EQ(zonal.data.rows(), s.cal.n_act());
  const Eigen::MatrixXd ref = s.cal.m2c * modal.data.cast<double>();
  EXPECT_LT(rel_diff(zonal.data.cast<double>(), ref), 100 * kEpsF);
}

// update(..., out): the CM of update() computed in the caller's buffer, overwritten in place by
// the next update of the same kind (what the Python module's zero-copy arrays view); a buffer of
// another size is resized.
TEST(CmUpdater, UpdateIntoABufferOverwritesItInPlace) {
  System s;
  CmUpdater up(s.cal, s.model, s.options);
  for (const CmKind kind : {CmKind::kModal, CmKind::kZonal}) {
    CommandMatrix out;
    up.update(5.0, {}, kind, out);
    EXPECT_EQ(out.data, up.update(5.0, {}, kind).cm.data);
    const float* buffer = out.data.data();
    const Eigen::MatrixXf first = out.data;
    up.update(17.0, {}, kind, out);
    EXPECT_EQ(out.data.data(), buffer);  // the same storage
    EXPECT_EQ(out.data, up.update(17.0, {}, kind).cm.data);
    EXPECT_GT((out.data - first).norm(), 0.0f);
    EXPECT_EQ(out.rotation_deg, 17.0);
    EXPECT_EQ(out.kind, kind);
  }
  CommandMatrix wrong;
  wrong.data = Eigen::MatrixXf::Zero(3, 4);
  up.update(5.0, {}, CmKind::kModal, wrong);
  EXPECT_EQ(wrong.data, up.update(5.0, {}).cm.data);
}

TEST(CmUpdater, ZonalCmAtThetaPlus60IsThePermutedCmAtTheta) {
  // Rotation-invariant calibration (s2v fixed) + 6-fold symmetric pupil and M4 lattice: the M4
  // actuator a at theta + 60 sits where actuator perm[a] sat at theta, so row a of s2c(theta+60)
  // equals row perm[a] of s2c(theta). Exact with the symmetrised G (up to float rounding).
  System s(true, true);
  CmUpdater up(s.cal, s.model, s.options);
  const double theta = 12.5;
  const Eigen::MatrixXd c0 = up.update(theta, {}, CmKind::kZonal).cm.data.cast<double>();
  const Eigen::MatrixXd c60 = up.update(theta + 60, {}, CmKind::kZonal).cm.data.cast<double>();
  const auto perm = s.sys.perm60();
  Eigen::MatrixXd permuted(c0.rows(), c0.cols());
  for (int a = 0; a < s.sys.n_act(); ++a) permuted.row(a) = c0.row(perm[a]);
  const double err = rel_diff(c60, permuted);
  std::cout << "s2c(theta+60) vs permuted s2c(theta): " << err << " (unpermuted: " << rel_diff(c60, c0) << ")\n";
  EXPECT_LT(err, 1e3 * kEpsF);
  EXPECT_GT(rel_diff(c60, c0), 100 * err);  // the permutation is not trivial
}

TEST(CmUpdater, TinyRotationChangesTheCmLinearly) {
  // On the spider-free envelope W does not depend on theta; c2p(theta) is smooth, so
  // s2m(theta + h) - s2m(theta - h) = 2 h ds2m/dtheta + O(h^3): the first difference scales as h
  // and the second difference is O(h^2).
  System s(false);
  CmUpdater up(s.cal, s.model, s.options);
  const double theta = 10.0;
  const Eigen::MatrixXd m0 = up.update(theta, {}).cm.data.cast<double>();
  double d1[2], d2[2];
  const double hs[2] = {0.2, 0.1};
  for (int i = 0; i < 2; ++i) {
    const Eigen::MatrixXd mp = up.update(theta + hs[i], {}).cm.data.cast<double>();
    const Eigen::MatrixXd mm = up.update(theta - hs[i], {}).cm.data.cast<double>();
    d1[i] = (mp - mm).norm() / m0.norm();
    d2[i] = (mp - 2 * m0 + mm).norm() / m0.norm();
  }
  std::cout << "relative first difference h=0.2: " << d1[0] << ", h=0.1: " << d1[1] << "; second: " << d2[0] << ", "
            << d2[1] << "\n";
  EXPECT_NEAR(d1[0] / d1[1], 2.0, 0.1);  // linear in h
  EXPECT_LT(d2[1], 0.1 * d1[1]);         // the curvature term is small against the linear one
  EXPECT_GT(d1[1], 1e3 * kEpsF);         // and the change is above float noise
}

TEST(CmUpdater, RejectsAnInconsistentCalibration) {
  System s;
  Calibration bad = s.cal;
  bad.lambda.conservativeResize(bad.lambda.size() - 1);
  EXPECT_THROW(CmUpdater(bad, s.model, s.options), DimensionMismatch);
  AngleModel empty;
  EXPECT_THROW(CmUpdater(s.cal, empty, s.options), InvalidArgument);
}

}  // namespace
}  // namespace srtc::cm
