// Tests of the simulated modal-IM measurement (srtc/misreg/modal_im_measurement.hpp): the
// noise-free push-pull through the PWFS agrees with the identification's synthetic model (VDM
// fit) to the model error, is linear in the push amplitude, and its stated noise variance is the
// empirical one.
#include "srtc/misreg/modal_im_measurement.hpp"

#include <gtest/gtest.h>

#include <iostream>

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

}  // namespace
}  // namespace srtc::misreg
