// Tests of the simulated modal-IM measurement (srtc/misreg/modal_im_measurement.hpp): the
// noise-free push-pull through the PWFS agrees with the identification's synthetic model (VDM
// fit) to the model error, is linear in the push amplitude, and its stated noise variance is the
// empirical one.
#include "srtc/misreg/modal_im_measurement.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <limits>

#include "misreg_system.hpp"
#include "srtc/core/error.hpp"

namespace srtc::misreg {
namespace {

using testing_misreg::MisregSystem;

const MisregSystem& system() {
  static const MisregSystem s;
  return s;
}

TEST(ModalImMeasurement, NoiseFreePushPullAgreesWithTheSyntheticModel) {
  const MisregSystem& s = system();
  const SyntheticModalIm model(s.model_inputs(), IdentificationOptions{}.vdm_fit_ridge);
  const std::vector<int> modes = {0, 1, 2, 5, 10, 20, 40};
  const geometry::Misregistration p{0.5, -0.3, 0.4, 1.004, 0.997};
  wfs::PyramidWfs pwfs = s.true_wfs(false, 0.0);
  std::mt19937_64 rng(1);
  MeasurementOptions o;
  const MeasuredIm m = measure_modal_im(pwfs, s.m4->c2p(s.grid, 0.0, p), s.basis.m2c, modes, o, rng);
  ASSERT_EQ(m.d.cols(), static_cast<Eigen::Index>(modes.size()));
  EXPECT_EQ(m.noise_variance.maxCoeff(), 0.0);
  const Eigen::MatrixXd d = model.im(p, modes);
  for (size_t k = 0; k < modes.size(); ++k) {
    const double rel = (m.d.col(k) - d.col(k)).norm() / d.col(k).norm();
    std::cout << "mode " << modes[k] << ": |measured - model| / |model| = " << rel << "\n";
    EXPECT_LT(rel, 0.15) << "mode " << modes[k];  // the VDM model of M4 at 16 x 16 (coarse Fried grid)
  }
  // Linear in the amplitude: half-amplitude pushes agree far better than the model error.
  MeasurementOptions half_o = o;
  half_o.opd_rms_m = o.opd_rms_m / 2;
  const MeasuredIm half = measure_modal_im(pwfs, s.m4->c2p(s.grid, 0.0, p), s.basis.m2c, modes, half_o, rng);
  std::cout << "|IM(a/2) - IM(a)| / |IM(a)| = " << (half.d - m.d).norm() / m.d.norm() << "\n";
  EXPECT_LT((half.d - m.d).norm() / m.d.norm(), 1e-2);
  // An optical gain G scales the signals by G (to the same linearity).
  MeasurementOptions og = half_o;
  og.optical_gain = 0.7;
  const MeasuredIm g = measure_modal_im(pwfs, s.m4->c2p(s.grid, 0.0, p), s.basis.m2c, modes, og, rng);
  EXPECT_LT((g.d - 0.7 * half.d).norm() / (0.7 * half.d.norm()), 1e-2);
  EXPECT_THROW(measure_modal_im(pwfs, s.m4->c2p(s.grid, 0.0, p), s.basis.m2c, {100000}, o, rng), InvalidArgument);
  o.n_average = 0;
  EXPECT_THROW(measure_modal_im(pwfs, s.m4->c2p(s.grid, 0.0, p), s.basis.m2c, modes, o, rng), ConfigError);
}

TEST(ModalImMeasurement, StatedNoiseVarianceIsTheEmpiricalOne) {
  const MisregSystem& s = system();
  wfs::PyramidWfs pwfs = s.true_wfs(true, 8.0);
  std::mt19937_64 rng(2);
  const std::vector<int> modes = {3, 7, 15};
  const Eigen::SparseMatrix<double> c2p = s.m4->c2p(s.grid, 0.0, {});
  const MeasuredIm a = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, {}, rng);
  const MeasuredIm b = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, {}, rng);
  // var(a - b) = 2 var: the mean of (a - b)^2 / (2 var) is 1 within its sampling error
  // (n_signals x 3 entries: a few percent; Poisson noise is not exactly Gaussian).
  const double ratio = ((a.d - b.d).array().square() / (2 * a.noise_variance.array())).mean();
  std::cout << "empirical / stated noise variance: " << ratio << "\n";
  EXPECT_NEAR(ratio, 1.0, 0.15);
}

/// F frames of a residual-like OPD [m]: random high-order modes of the basis (the modes a loop
/// does not correct), each frame scaled to `rms_m` pupil-weighted rms.
Eigen::MatrixXd high_order_background(const MisregSystem& s, double rms_m, int frames, std::uint64_t seed) {
  const Eigen::SparseMatrix<double> c2p = s.m4->c2p(s.grid, 0.0, {});
  const Eigen::Index n_modes = s.basis.m2c.cols(), first = n_modes / 3;
  const Eigen::Map<const Eigen::VectorXd> w(s.pupil_map.data(), s.pupil_map.size());
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  Eigen::MatrixXd out(c2p.rows(), frames);
  for (int f = 0; f < frames; ++f) {
    Eigen::VectorXd c = Eigen::VectorXd::Zero(n_modes);
    for (Eigen::Index k = first; k < n_modes; ++k) c(k) = normal(rng);
    Eigen::VectorXd opd = c2p * (s.basis.m2c * c);
    const double mean = w.dot(opd) / w.sum();
    opd.array() -= mean;
    const double rms = std::sqrt(w.dot(opd.cwiseAbs2()) / w.sum());
    out.col(f) = opd * (rms_m / rms);
  }
  return out;
}

TEST(ModalImMeasurement, OnAResidualThePwfsLosesOpticalGainAsTheResidualGrows) {
  const MisregSystem& s = system();
  const std::vector<int> modes = {0, 1, 2, 5, 10, 20};
  const Eigen::SparseMatrix<double> c2p = s.m4->c2p(s.grid, 0.0, {});
  wfs::PyramidWfs pwfs = s.true_wfs(false, 0.0);
  std::mt19937_64 rng(3);
  MeasurementOptions o;
  o.opd_rms_m = 10e-9;
  const MeasuredIm flat = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng);
  // A zero frame is the flat wavefront, bit for bit; a piston frame changes nothing the PWFS sees.
  const Eigen::MatrixXd zero = Eigen::MatrixXd::Zero(c2p.rows(), 1);
  EXPECT_EQ(measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng, {}, zero).d, flat.d);
  const MeasuredIm piston = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng, {},
                                             Eigen::MatrixXd::Constant(c2p.rows(), 1, 0.7e-6));
  // (to the PWFS's single-precision propagation: 2 rad of piston phase carries ~1e-7 rad of
  // rounding, against the 0.03 rad of a 10 nm push)
  EXPECT_LT((piston.d - flat.d).norm() / flat.d.norm(), 2e-5);

  // Pair r is about frame r mod F: two frames with n_average 2 are the mean of each frame alone.
  const Eigen::MatrixXd two = high_order_background(s, 150e-9, 2, 7);
  MeasurementOptions o2 = o;
  o2.n_average = 2;
  const MeasuredIm both = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o2, rng, {}, two);
  const MeasuredIm f0 = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng, {}, two.col(0));
  const MeasuredIm f1 = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng, {}, two.col(1));
  EXPECT_LT((both.d - 0.5 * (f0.d + f1.d)).norm() / both.d.norm(), 1e-12);

  // The modulated PWFS's optical gain: ~1 about a small residual, falling as the residual grows
  // (sensitivity moves into the speckle halo; K band, lambda = 2.2 um: 300 nm is 0.86 rad rms).
  MeasurementOptions o8 = o;
  o8.n_average = 8;
  std::vector<double> mean_gain;
  for (const double rms_m : {5e-9, 150e-9, 300e-9}) {
    const MeasuredIm m = measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o8, rng, {},
                                          high_order_background(s, rms_m, 8, 11));
    const Eigen::VectorXd g = modal_optical_gains(m, flat);
    std::cout << "background " << rms_m * 1e9 << " nm rms: optical gains " << g.transpose() << "\n";
    mean_gain.push_back(g.mean());
    if (rms_m < 10e-9) {
      EXPECT_LT((g.array() - 1.0).abs().maxCoeff(), 0.02);
    }
  }
  EXPECT_GT(mean_gain[0], mean_gain[1]);
  EXPECT_GT(mean_gain[1], mean_gain[2]);
  EXPECT_LT(mean_gain[2], 0.9);
  EXPECT_NEAR(modal_optical_gains(flat, flat).minCoeff(), 1.0, 1e-15);

  // Bad backgrounds are named.
  EXPECT_THROW(measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng, {}, Eigen::MatrixXd::Zero(7, 1)),
               DimensionMismatch);
  Eigen::MatrixXd nan = zero;
  nan(3, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(measure_modal_im(pwfs, c2p, s.basis.m2c, modes, o, rng, {}, nan), InvalidArgument);
  MeasuredIm other = flat;
  other.modes[0] = 99;
  EXPECT_THROW(modal_optical_gains(flat, other), DimensionMismatch);
}

}  // namespace
}  // namespace srtc::misreg
