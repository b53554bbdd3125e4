#pragma once
// Von Karman turbulence statistics. Phases in radians at the wavelength where r0 is given
// (500 nm by convention); multiply by (lambda / 2 pi)^2 for OPD variances in m^2.
//
//   PSD        Phi(f) = 0.0229 r0^(-5/3) (f^2 + 1/L0^2)^(-11/6)                [rad^2 m^2]
//   covariance C(r)   = (L0/r0)^(5/3) c_vk (2 pi r/L0)^(5/6) K_{5/6}(2 pi r/L0)  [rad^2]
//              c_vk   = Gamma(11/6) / (2^(5/6) pi^(8/3)) (24/5 Gamma(6/5))^(5/6)
//   structure  D(r)   = 2 (C(0) - C(r)); tends to 6.88 (r/r0)^(5/3) for r << L0.
namespace srtc::atmos {

/// Spatial power spectral density at spatial frequency f_per_m [rad^2 m^2].
double von_karman_psd(double f_per_m, double r0_m, double L0_m);
/// Phase covariance at separation r_m [rad^2].
double von_karman_covariance(double r_m, double r0_m, double L0_m);
/// Phase structure function at separation r_m [rad^2].
double von_karman_structure_function(double r_m, double r0_m, double L0_m);
/// r0 at another wavelength: r0 (lambda / 500 nm)^(6/5).
double r0_at_wavelength(double r0_500nm_m, double wavelength_m);
/// r0 at zenith angle z: r0 cos(z)^(3/5).
double r0_at_zenith(double r0_zenith_m, double zenith_deg);

}  // namespace srtc::atmos
