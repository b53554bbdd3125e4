#pragma once
// Physical constants and unit conversions. Every interface of srtc is SI (metres of OPD,
// radians, seconds); names carry the unit (_m, _rad, _deg, _s, _hz, _n).
#include <numbers>

namespace srtc::units {

inline constexpr double kPi = std::numbers::pi;
inline constexpr double kDegToRad = kPi / 180.0;
inline constexpr double kRadToDeg = 180.0 / kPi;
inline constexpr double kRadToArcsec = 180.0 * 3600.0 / kPi;
inline constexpr double kRadToMas = kRadToArcsec * 1e3;
inline constexpr double kNanometre = 1e-9;
inline constexpr double kMicrometre = 1e-6;
/// Wavelength at which r0 is specified (500 nm), by convention.
inline constexpr double kR0ReferenceWavelength_m = 500e-9;

constexpr double deg_to_rad(double deg) { return deg * kDegToRad; }
constexpr double rad_to_deg(double rad) { return rad * kRadToDeg; }
/// Phase in radians at wavelength_m of an OPD in metres: phi = 2 pi opd / lambda.
constexpr double opd_to_phase_rad(double opd_m, double wavelength_m) { return 2.0 * kPi * opd_m / wavelength_m; }
constexpr double phase_to_opd_m(double phase_rad, double wavelength_m) { return phase_rad * wavelength_m / (2.0 * kPi); }

}  // namespace srtc::units
