#include "srtc/atmos/von_karman.hpp"

#include <cmath>

#include "srtc/core/units.hpp"

namespace srtc::atmos {
namespace {
// 0.0229 = (24/5 Gamma(6/5))^(5/6) Gamma(11/6)^2 / (2 pi^(11/3)) ... the usual rounded constant
// of the Kolmogorov/von Karman phase PSD.
constexpr double kPsdConstant = 0.022896;
double covariance_constant() {
  const double pi = units::kPi;
  return std::tgamma(11.0 / 6.0) / (std::pow(2.0, 5.0 / 6.0) * std::pow(pi, 8.0 / 3.0)) *
         std::pow(24.0 / 5.0 * std::tgamma(6.0 / 5.0), 5.0 / 6.0);
}
}  // namespace

double von_karman_psd(double f_per_m, double r0_m, double L0_m) {
  return kPsdConstant * std::pow(r0_m, -5.0 / 3.0) * std::pow(f_per_m * f_per_m + 1.0 / (L0_m * L0_m), -11.0 / 6.0);
}

double von_karman_covariance(double r_m, double r0_m, double L0_m) {
  const double scale = std::pow(L0_m / r0_m, 5.0 / 3.0) * covariance_constant();
  const double u = 2.0 * units::kPi * std::abs(r_m) / L0_m;
  if (u < 1e-10) return scale * std::tgamma(5.0 / 6.0) / std::pow(2.0, 1.0 / 6.0);
  return scale * std::pow(u, 5.0 / 6.0) * std::cyl_bessel_k(5.0 / 6.0, u);
}

double von_karman_structure_function(double r_m, double r0_m, double L0_m) {
  return 2.0 * (von_karman_covariance(0.0, r0_m, L0_m) - von_karman_covariance(r_m, r0_m, L0_m));
}

double r0_at_wavelength(double r0_500nm_m, double wavelength_m) {
  return r0_500nm_m * std::pow(wavelength_m / units::kR0ReferenceWavelength_m, 6.0 / 5.0);
}

double r0_at_zenith(double r0_zenith_m, double zenith_deg) {
  return r0_zenith_m * std::pow(std::cos(units::deg_to_rad(zenith_deg)), 3.0 / 5.0);
}

}  // namespace srtc::atmos
