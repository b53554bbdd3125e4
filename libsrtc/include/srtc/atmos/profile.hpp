#pragma once
// Turbulence profiles: the ESO-258292 Armazones 35-layer profiles (median and quartiles Q1..Q4,
// embedded: numerical modules do no file I/O; ../shared/data/eso_35_layer_profile.csv is the
// cross-check read by the tests), zenith scaling and compression to fewer equivalent layers.
// Derivations: libsrtc/doc/atmosphere.md.
#include <array>
#include <string_view>
#include <vector>

namespace srtc::atmos {

/// The five ESO-258292 profiles.
enum class ProfileName { kMedian, kQ1, kQ2, kQ3, kQ4 };
std::string_view to_string(ProfileName p);
bool parse(std::string_view text, ProfileName& out);
std::vector<std::string_view> enum_names(ProfileName);

/// One turbulent layer.
struct Layer {
  double height_m = 0.0;            ///< Altitude above the telescope (along the line of sight after zenith scaling) [m].
  double cn2_fraction = 0.0;        ///< Fraction of the integrated Cn2 (the fractions of a profile sum to 1).
  double wind_speed_m_s = 0.0;      ///< Wind speed [m/s].
  double wind_direction_deg = 0.0;  ///< Direction the turbulence moves to, counter-clockwise from +x [deg].
};

/// One row of the ESO 35-layer table (physics.md section 4): Cn2 fractions in percent.
struct EsoLayerRow {
  double height_m;
  std::array<double, 5> pct;  ///< median, Q1, Q2, Q3, Q4 [%]
  double wind_m_s;            ///< base wind speed (before the profile's wind factor) [m/s]
  double wind_dir_deg;        ///< METIS-team wind direction [deg]
};
inline constexpr int kEsoLayers = 35;
const std::array<EsoLayerRow, kEsoLayers>& eso_35_layer_table();

/// r0 at 500 nm at zenith of the profile [m]: 0.157 (median), 0.234, 0.178, 0.139, 0.097.
double eso_r0_m(ProfileName p);
/// Wind scaling factor of the profile: 1.052 (median), 0.925, 0.968, 1.079, 1.370.
double eso_wind_factor(ProfileName p);
/// The 35 layers at zenith, fractions normalised to sum to 1, base wind times the profile's
/// factor when scale_wind.
std::vector<Layer> eso_layers(ProfileName p, bool scale_wind = true);

/// Heights h / cos(z) (r0 is scaled separately: r0_at_zenith in von_karman.hpp).
std::vector<Layer> at_zenith_angle(std::vector<Layer> layers, double zenith_deg);

/// Compresses adjacent layers into n_layers equivalent layers. The grouping minimises the
/// Cn2-weighted spread of the heights within the groups (exact dynamic programme over the
/// contiguous partitions); per group: c = sum c_i, h = (sum c_i h_i^(5/3) / c)^(3/5),
/// v = (sum c_i v_i^(5/3) / c)^(3/5), direction = direction of sum c_i v_i^(5/3) e_i (e_i unit
/// vector of layer i's direction). Preserves the total Cn2 (hence r0), and the 5/3 moments of h
/// and v (hence theta0 and tau0) exactly. n_layers >= layers.size() returns the layers unchanged.
std::vector<Layer> compress_layers(const std::vector<Layer>& layers, int n_layers);

/// (sum c_i x_i^(5/3) / sum c_i)^(3/5) of x = height (moment of heights) or wind speed.
double height_moment_m(const std::vector<Layer>& layers);
double wind_moment_m_s(const std::vector<Layer>& layers);

}  // namespace srtc::atmos
