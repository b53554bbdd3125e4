// The FFT path of HHt against the brute-force sum with the dense pixel covariance.
#include "srtc/basis/influence_covariance.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "srtc/atmos/von_karman.hpp"
#include "synthetic_m4.hpp"

namespace srtc::basis {
namespace {

TEST(InfluenceCovariance, FftPathMatchesBruteForce) {
  const auto s = testing_basis::make_synthetic_m4(32, 0.15, 2.2, 0.6, 0.15);
  const auto& in = s.inputs;
  const double r0 = 0.15, L0 = 25.0;
  const InfluenceCovariance fast = influence_covariance(in.c2p, in.grid, in.pupil, r0, L0);
  const InfluenceCovariance ref = influence_covariance_direct(in.c2p, in.grid, in.pupil, r0, L0);
  const double scale = ref.hht_m2.cwiseAbs().maxCoeff();
  const double err = (fast.hht_m2 - ref.hht_m2).cwiseAbs().maxCoeff() / scale;
  std::printf("HHt: %ld actuators, FFT %.3f s, brute force %.3f s, max relative difference %.2e\n",
              long(in.c2p.cols()), fast.time_s, ref.time_s, err);
  // Double-precision FFTs of size (2n)^2: rounding ~ eps log2(n^2) times the summed dynamic range
  // of the piston-removed terms (the unfiltered covariance is ~100x larger than the result).
  EXPECT_LT(err, 1e-9);
  EXPECT_NEAR(fast.pupil_variance_m2, ref.pupil_variance_m2, 1e-10 * ref.pupil_variance_m2);
  EXPECT_GT(ref.pupil_variance_m2, 0.0);
  // Symmetric and positive semi-definite.
  EXPECT_LT((fast.hht_m2 - fast.hht_m2.transpose()).cwiseAbs().maxCoeff(), 1e-14 * scale);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(fast.hht_m2);
  EXPECT_GT(es.eigenvalues().minCoeff(), -1e-10 * es.eigenvalues().maxCoeff());
}

// The piston-removed variance over a full disc against the independent Fourier-space formula
//   sigma^2 = int 2 pi f Phi(f) (1 - [2 J1(pi D f) / (pi D f)]^2) df   [rad^2],
// (Noll's 1.0299 (D/r0)^(5/3) in the Kolmogorov limit; the outer scale lowers it, mostly in tilt).
TEST(InfluenceCovariance, PupilVarianceMatchesFourierPistonFilter) {
  const int n = 48;
  const double diameter = 4.0, r0 = 0.2, L0 = 25.0;
  const geometry::SquareGrid grid{n, diameter / (n - 8)};
  geometry::Map disc = geometry::Map::Zero(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) disc(iy, ix) = std::hypot(grid.x_m(ix), grid.y_m(iy)) < diameter / 2 ? 1.0 : 0.0;
  Eigen::SparseMatrix<double> one(grid.size(), 1);
  one.insert(grid.index(n / 2, n / 2), 0) = 1.0;
  const InfluenceCovariance c = influence_covariance(one, grid, disc, r0, L0);
  const double to_rad2 = std::pow(2 * M_PI / 500e-9, 2);
  // Log-spaced midpoint rule from 1e-5 to 1e3 cycles/m (the integrand ~ f^-8/3 beyond 1/D).
  double fourier = 0.0;
  const int steps = 200000;
  const double lo = std::log(1e-5), hi = std::log(1e3), dl = (hi - lo) / steps;
  for (int k = 0; k < steps; ++k) {
    const double f = std::exp(lo + (k + 0.5) * dl), u = M_PI * diameter * f;
    const double airy = 2.0 * std::cyl_bessel_j(1.0, u) / u;
    fourier += 2 * M_PI * f * atmos::von_karman_psd(f, r0, L0) * (1.0 - airy * airy) * f * dl;
  }
  const double ratio = c.pupil_variance_m2 * to_rad2 / fourier;
  std::printf("piston-removed variance: pixel covariance %.4f rad^2, Fourier %.4f rad^2 (Noll %.4f), ratio %.4f\n",
              c.pupil_variance_m2 * to_rad2, fourier, 1.0299 * std::pow(diameter / r0, 5.0 / 3.0), ratio);
  // The 40-pixel disc has a staircase edge: a per-cent level difference.
  EXPECT_NEAR(ratio, 1.0, 0.02);
}

}  // namespace
}  // namespace srtc::basis
