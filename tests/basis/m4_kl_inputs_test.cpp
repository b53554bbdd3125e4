// The KL basis of the shared sample ELT system (real pupil, analytic M4): sizes, normalisation,
// and the force advantage on a real layout.
#include "srtc/basis/m4_kl_inputs.hpp"

#include <gtest/gtest.h>

#include <cstdio>

#include "testing/sample_systems.hpp"

namespace srtc::basis {
namespace {

TEST(M4KlInputs, SampleSystemBasisIsOrthonormalAndForceAware) {
  const auto sys = testing::small_elt_24();
  const geometry::SquareGrid grid = kl_grid(sys->m4, 40.0, 3);
  const KlInputs in = make_kl_inputs(sys->m4, sys->pupil, grid);
  ASSERT_EQ(in.c2p.rows(), grid.size());
  ASSERT_EQ(in.c2p.cols(), sys->m4.n_actuators());
  EXPECT_EQ(in.petal_labels.maxCoeff(), sys->pupil.n_petals());
  const double r0 = 0.144, L0 = 25.0;
  const InfluenceCovariance cov = influence_covariance(in.c2p, in.grid, in.pupil, r0, L0);
  KlOptions o;
  const ModalBasis fa_all = compute_kl_basis(in, cov, o);
  ASSERT_TRUE(fa_all.report.ok()) << fa_all.report.message;
  const int n = fa_all.report.n_modes;
  const Eigen::Map<const Eigen::VectorXd> w(in.pupil.data(), in.pupil.size());
  const Eigen::MatrixXd b = in.c2p * fa_all.m2c;
  const Eigen::MatrixXd g = b.transpose() * w.asDiagonal() * b / w.sum();
  EXPECT_LT((g - Eigen::MatrixXd::Identity(n, n)).cwiseAbs().maxCoeff(), 1e-8);
  o.n_modes = n / 2;
  const ModalBasis fa = compute_kl_basis(in, cov, o);
  o.force_aware = false;
  const ModalBasis pl = compute_kl_basis(in, cov, o);
  std::printf("sample ELT (%d actuators, %d visible), %d modes: force-aware %.4g N rms, %.1f nm fitting; plain %.4g N, "
              "%.1f nm\n",
              fa.report.n_actuators, fa.report.n_visible_actuators, o.n_modes, fa.report.rms_force_n,
              1e9 * fa.report.fitting_error_m, pl.report.rms_force_n, 1e9 * pl.report.fitting_error_m);
  EXPECT_LT(fa.report.rms_force_n, pl.report.rms_force_n);
  EXPECT_LT(fa.report.fitting_error_m * fa.report.fitting_error_m,
            1.25 * pl.report.fitting_error_m * pl.report.fitting_error_m);
}

}  // namespace
}  // namespace srtc::basis
