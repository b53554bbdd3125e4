// Tests of the per-angle petal correction (srtc/cm/petal_correction.hpp): the algebra against
// the bordered MMSE solved directly, and the physics on a small ELT whose spiders are as wide as
// a subaperture (as at METIS): an envelope CM does not see petal pistons; the corrected one does.
#include "srtc/cm/petal_correction.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/basis/kl_basis.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/core/error.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::cm {
namespace {

// The rank-n_petals update equals the joint MMSE estimate of (VDM, petal pistons) from the
// bordered normal equations, solved densely in double.
TEST(PetalCorrection, EqualsTheBorderedMmseSolvedDirectly) {
  std::srand(11);
  const int ns = 60, nv = 20, np = 3, nm = 12;
  const Eigen::MatrixXd v = Eigen::MatrixXd::Random(ns, nv);
  const Eigen::MatrixXd p = Eigen::MatrixXd::Random(ns, np);
  const Eigen::VectorXd noise = 0.5 + Eigen::ArrayXd::Random(ns).abs();
  const double alpha = 0.3, sigma_v2 = 2.0, sigma_p2 = 0.7;
  const Eigen::MatrixXd prior_inv = Eigen::MatrixXd::Identity(nv, nv) / sigma_v2;
  const reconstruction::Reconstructor rec = reconstruction::compute_mmse_with_prior(v, noise, prior_inv, alpha);
  ASSERT_TRUE(rec.report.ok()) << rec.report.message;
  // Brute force: [V P]^T C^-1 [V P] + alpha diag(C_v^-1, I / sigma_p^2).
  Eigen::MatrixXd vp(ns, nv + np);
  vp << v, p;
  const Eigen::MatrixXd ci = noise.cwiseInverse().asDiagonal();
  Eigen::MatrixXd n = vp.transpose() * ci * vp;
  n.topLeftCorner(nv, nv) += alpha * prior_inv;
  n.bottomRightCorner(np, np).diagonal().array() += alpha / sigma_p2;
  const Eigen::MatrixXd joint = n.ldlt().solve(vp.transpose() * ci);  // (nv + np) x ns
  // Fast path.
  PetalPrior prior{noise, alpha, sigma_p2};
  const Eigen::MatrixXf v_f = v.cast<float>(), s2v_t = rec.s2v.transpose().cast<float>();
  const Eigen::MatrixXd s2p = petal_estimator(v_f, s2v_t, p, prior);
  EXPECT_LT((s2p - joint.bottomRows(np)).norm() / joint.bottomRows(np).norm(), 1e-4);
  // The modal CM: v2m v + p2m p, against s2m = v2m s2v updated.
  const Eigen::MatrixXd v2m = Eigen::MatrixXd::Random(nm, nv), p2m = Eigen::MatrixXd::Random(nm, np);
  Eigen::MatrixXf s2m = (v2m * rec.s2v).cast<float>();
  apply_petal_correction(p2m, p, s2p, s2m);
  const Eigen::MatrixXd ref = v2m * joint.topRows(nv) + p2m * joint.bottomRows(np);
  EXPECT_LT((s2m.cast<double>() - ref).norm() / ref.norm(), 1e-4);
  // Bad sizes and priors are refused.
  EXPECT_THROW(petal_estimator(v_f, s2v_t, p.topRows(ns - 1), prior), DimensionMismatch);
  prior.petal_variance_m2 = 0;
  EXPECT_THROW(petal_estimator(v_f, s2v_t, p, prior), InvalidArgument);
}

/// Envelope calibration of a 16 x 16 small ELT with 3 m spiders (about one subaperture, as the
/// 0.54 m spiders are at METIS), the updater for it, and the true PWFS (actual pupil).
struct EnvelopeSystem {
  testing::SampleOptions o = wide_spider_options();
  geometry::WfsGrid wgrid{o.wfs};
  dm::M4 m4{o.m4};
  geometry::PupilOptions pupil0 = o.pupil;
  std::unique_ptr<geometry::ElPupil> elp = std::make_unique<geometry::ElPupil>(o.pupil);
  geometry::Map pupil_map;
  wfs::PyramidOptions wfs;
  Calibration cal;
  Eigen::MatrixXd v2s;
  Eigen::VectorXd noise;
  wfs::BoolMap valid;
  double petal_variance_m2 = 0;

  static testing::SampleOptions wide_spider_options() {
    testing::SampleOptions so = testing::sample_options(16);
    so.pupil.spider_widths_m = {3.0};
    return so;
  }

  EnvelopeSystem() {
    const geometry::SquareGrid grid = wgrid.pupil_grid();
    pupil_map = elp->sample(grid);
    calibration::ImOptions im_options;
    im_options.n_threads = 1;
    im_options.pupil = calibration::CalibrationPupil::kEnvelope;
    const geometry::Map env = calibration::calibration_pupil(o.pupil, wgrid, im_options);
    wfs.grid = o.wfs;
    wfs.modulation_radius_lambda_over_d = 3.0;
    wfs.n_threads = 1;
    wfs::PyramidWfs pwfs(env, wfs);
    valid = pwfs.valid_subapertures();
    noise = pwfs.noise_variance();
    const dm::VirtualDm vdm(wgrid, env, o.vdm);
    const calibration::ImResult im = calibration::compute_interaction_matrix(pwfs, vdm, im_options);
    v2s = im.v2s;
    Eigen::MatrixX2d positions(im.kept.size(), 2);
    std::vector<Eigen::Triplet<double>> t;
    for (std::size_t j = 0; j < im.kept.size(); ++j) {
      positions.row(j) = vdm.position_m(im.kept[j]).transpose();
      for (Eigen::SparseMatrix<double>::InnerIterator it(vdm.v2p(), im.kept[j]); it; ++it)
        t.emplace_back(it.row(), static_cast<int>(j), it.value());
    }
    cal.v2p.resize(grid.size(), static_cast<Eigen::Index>(im.kept.size()));
    cal.v2p.setFromTriplets(t.begin(), t.end());
    const double r0 = atmos::r0_at_zenith(0.8, 30.0), L0 = 25.0;
    reconstruction::MmseOptions mo;
    const reconstruction::Reconstructor rec =
        reconstruction::compute_mmse(v2s, noise, positions, wgrid.subaperture_m(), mo, r0, L0);
    cal.s2v = rec.s2v;
    cal.alpha = mo.alpha;
    const Eigen::SparseMatrix<double> c2p = m4.c2p(grid, 0.0, {});
    const basis::KlInputs kin{c2p, grid, pupil_map, elp->petal_labels(grid), m4.stiffness_n_per_m()};
    const basis::ModalBasis b = basis::compute_kl_basis(kin, r0, L0, basis::KlOptions{});
    cal.m2c = b.m2c;
    cal.lambda = b.variance_m2.cwiseMax(1e-20);
    cal.pupil_grid = grid;
    const Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(pupil_map.data(), pupil_map.size());
    cal.fitting = fitting::build_fitting_cache(c2p, w, cal.m2c, cal.lambda, fitting::FittingOptions{});
    petal_variance_m2 = b.variance_m2.head(6).cwiseMax(0.0).mean();
  }

  /// Petal pistons (pupil mean removed) of the M4 shape commanded by the modal vector a [m].
  Eigen::VectorXd petal_pistons(const Eigen::VectorXd& opd, double rotation_deg) const {
    const geometry::SquareGrid grid = wgrid.pupil_grid();
    const geometry::ElPupil pr = elp->rotated(rotation_deg);
    const geometry::Map tr = pr.sample(grid);
    const Eigen::ArrayXXi labels = pr.petal_labels(grid);
    Eigen::VectorXd sum = Eigen::VectorXd::Zero(6), wsum = Eigen::VectorXd::Zero(6);
    double all = 0, wall = 0;
    for (Eigen::Index i = 0; i < tr.size(); ++i) {
      all += tr(i) * opd[i];
      wall += tr(i);
      if (labels(i) > 0) sum[labels(i) - 1] += tr(i) * opd[i], wsum[labels(i) - 1] += tr(i);
    }
    return (sum.array() / wsum.array() - all / wall).matrix();
  }
};

class PetalCorrectionModes : public ::testing::TestWithParam<PetalModes> {};

TEST_P(PetalCorrectionModes, EnvelopeCmSeesPetalPistonsOnlyWithTheCorrection) {
  static const EnvelopeSystem e;
  const double theta = 10.0;  // not a multiple of 60 deg: the spiders are not where the IM had none anyway
  AngleModel model = make_angle_model(e.m4, *e.elp, e.cal.pupil_grid);
  CmUpdater plain(e.cal, model, fitting::FittingOptions{});
  CmUpdater corrected(e.cal, model, fitting::FittingOptions{});
  auto petals = std::make_shared<PetalModel>(e.pupil0, e.wfs, e.valid, 50e-9, GetParam());
  EXPECT_EQ(petals->n_unknowns(), GetParam() == PetalModes::kPiston ? 6 : 18);
  corrected.set_petal_correction(petals, e.v2s, PetalPrior{e.noise, e.cal.alpha, e.petal_variance_m2});
  const Eigen::MatrixXf s2m_plain = plain.update(theta, {}).cm.data;
  const CmUpdate corrected_update = corrected.update(theta, {});
  const Eigen::MatrixXf& s2m_corr = corrected_update.cm.data;
  EXPECT_GT(corrected_update.timing.petal_s, 0.0);
  EXPECT_EQ(plain.update(theta, {}).timing.petal_s, 0.0);

  // A petal-piston pattern (pupil mean zero) seen by the PWFS of the actual rotated pupil.
  const geometry::SquareGrid grid = e.cal.pupil_grid;
  const geometry::ElPupil pr = e.elp->rotated(theta);
  const Eigen::ArrayXXi labels = pr.petal_labels(grid);
  const double truth_nm[6] = {40, -30, 20, -10, 25, -45};
  geometry::Map opd = geometry::Map::Zero(grid.n, grid.n);
  for (Eigen::Index i = 0; i < opd.size(); ++i)
    if (labels(i) > 0) opd(i) = truth_nm[labels(i) - 1] * 1e-9;
  wfs::PyramidOptions wo = e.wfs;
  wo.noise.enabled = false;
  wfs::PyramidWfs real(pr.sample(grid), wo);
  real.set_valid_subapertures(e.valid);
  const Eigen::VectorXd s = real.signals(real.detector_image(opd));
  const Eigen::VectorXd truth = e.petal_pistons(Eigen::Map<const Eigen::VectorXd>(opd.data(), opd.size()), theta);

  const Eigen::SparseMatrix<double> c2p = e.m4.c2p(grid, theta, {});
  auto error = [&](const Eigen::MatrixXf& s2m) {
    const Eigen::VectorXd a = (s2m * s.cast<float>()).cast<double>();
    const Eigen::VectorXd rec = e.petal_pistons(c2p * (e.cal.m2c * a), theta);
    return (rec - truth).norm() / truth.norm();
  };
  const double err_plain = error(s2m_plain), err_corr = error(s2m_corr);
  std::printf("%s: petal pistons through the actual PWFS at %.0f deg: relative error %.3f (envelope CM) vs %.3f "
              "(corrected)\n",
              std::string(fitting::to_string(GetParam())).c_str(), theta, err_plain, err_corr);
  EXPECT_LT(err_corr, 0.25);
  EXPECT_LT(err_corr, 0.5 * err_plain);
}

INSTANTIATE_TEST_SUITE_P(PistonAndTipTilt, PetalCorrectionModes,
                         ::testing::Values(PetalModes::kPiston, PetalModes::kPistonTipTilt),
                         [](const ::testing::TestParamInfo<PetalModes>& info) {
                           return std::string(fitting::to_string(info.param));
                         });

TEST(PetalCorrection, ModelRefusesNone) {
  EXPECT_THROW(PetalModel(geometry::PupilOptions{}, wfs::PyramidOptions{}, wfs::BoolMap(), 50e-9, PetalModes::kNone),
               InvalidArgument);
}

}  // namespace
}  // namespace srtc::cm
