// Von Karman statistics against independent paths: numerical integrals of the PSD, the
// small-separation Kolmogorov limit with its first L0 correction, sourced r0 values.
#include "srtc/atmos/von_karman.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "srtc/core/units.hpp"

namespace srtc::atmos {
namespace {
constexpr double kPi = units::kPi;
// The PSD constant 0.022896 is rounded to 5 digits: relative error up to 5e-5 (the exact value
// is (24/5 Gamma(6/5))^(5/6) Gamma(11/6)^2 / (2 pi^(11/3)) = 0.0228956).
constexpr double kConstantRounding = 5e-5;

// Simpson rule of g over [a, b] with n (even) intervals.
template <class G>
double simpson(G g, double a, double b, int n) {
  const double h = (b - a) / n;
  double s = g(a) + g(b);
  for (int i = 1; i < n; ++i) s += (i % 2 ? 4.0 : 2.0) * g(a + i * h);
  return s * h / 3.0;
}

TEST(VonKarman, VarianceEqualsIntegralOfPsd) {
  for (double L0 : {10.0, 25.0, 100.0}) {
    const double r0 = 0.157;
    // sigma^2 = int 2 pi f Phi(f) df, in t = ln f (integrand 2 pi f^2 Phi); the tails beyond
    // e^-12 / L0 and e^12 / L0 weigh < 1e-8.
    const double var = simpson([&](double t) {
      const double f = std::exp(t) / L0;
      return 2.0 * kPi * f * f * von_karman_psd(f, r0, L0);
    }, -12.0, 12.0, 20000);
    const double c0 = von_karman_covariance(0.0, r0, L0);
    EXPECT_NEAR(c0 / var, 1.0, kConstantRounding + 1e-7) << "L0 " << L0;
    // The textbook form 0.0863 (L0/r0)^(5/3) (3 digits).
    EXPECT_NEAR(c0 / (0.0863 * std::pow(L0 / r0, 5.0 / 3.0)), 1.0, 0.0005 / 0.0863);
  }
}

TEST(VonKarman, StructureFunctionEqualsHankelIntegralOfPsd) {
  const double r0 = 0.157, L0 = 25.0;
  const double fmax = 100.0;
  const double c = 0.022896 * std::pow(r0, -5.0 / 3.0);
  for (double r : {0.1, 1.0, 10.0}) {
    // D(r) = 2 int 2 pi f Phi(f) (1 - J0(2 pi f r)) df; beyond fmax only the non-oscillating
    // part matters: 2 * 2 pi c int_fmax^inf f^(-8/3) df = 4 pi c (3/5) fmax^(-5/3).
    const double d = simpson([&](double f) {
      return 4.0 * kPi * f * von_karman_psd(f, r0, L0) * (1.0 - std::cyl_bessel_j(0.0, 2.0 * kPi * f * r));
    }, 0.0, fmax, 200000) + 4.0 * kPi * c * 0.6 * std::pow(fmax, -5.0 / 3.0);
    EXPECT_NEAR(von_karman_structure_function(r, r0, L0) / d, 1.0, kConstantRounding + 1e-5) << "r " << r;
  }
}

TEST(VonKarman, SmallSeparationsTendToKolmogorovWithFirstOuterScaleCorrection) {
  // D(r) = 6.8839 (r/r0)^(5/3) [1 - k (r/L0)^(1/3) + O((2 pi r/L0)^2)], from the series of
  // u^(5/6) K_(5/6)(u): k = 2^(5/3) Gamma(11/6) (2 pi)^(1/3) / (4 (1/6) Gamma(1/6)) = 1.485.
  const double kol = 2.0 * std::pow(24.0 / 5.0 * std::tgamma(6.0 / 5.0), 5.0 / 6.0);
  EXPECT_NEAR(kol, 6.88, 0.005);
  const double k = std::pow(2.0, 5.0 / 3.0) * std::tgamma(11.0 / 6.0) * std::cbrt(2.0 * kPi) /
                   (4.0 / 6.0 * std::tgamma(1.0 / 6.0));
  const double r0 = 0.157, L0 = 25.0;
  for (double x : {1e-3, 1e-4, 1e-5}) {
    const double r = x * L0;
    const double ratio = von_karman_structure_function(r, r0, L0) / (kol * std::pow(r / r0, 5.0 / 3.0));
    const double next = 10.0 * std::pow(2.0 * kPi * x, 2.0);  // bound on the next term
    EXPECT_NEAR(ratio, 1.0 - k * std::cbrt(x), next + 1e-9) << "r/L0 " << x;
  }
  // Large separations: D -> 2 C(0).
  EXPECT_NEAR(von_karman_structure_function(50.0 * L0, r0, L0) / (2.0 * von_karman_covariance(0.0, r0, L0)), 1.0, 1e-6);
}

TEST(VonKarman, R0ScalingsMatchPhysicsTable) {
  // physics.md section 4: median r0 0.929 m at 2.2 um, 1.734 m at 3.7 um; 0.144 m at 30 deg.
  EXPECT_NEAR(r0_at_wavelength(0.157, 2.2e-6), 0.929, 0.0005);
  EXPECT_NEAR(r0_at_wavelength(0.157, 3.7e-6), 1.734, 0.0005);
  EXPECT_NEAR(r0_at_zenith(0.157, 30.0), 0.144, 0.0005);
  EXPECT_DOUBLE_EQ(r0_at_zenith(0.157, 0.0), 0.157);
}

}  // namespace
}  // namespace srtc::atmos
