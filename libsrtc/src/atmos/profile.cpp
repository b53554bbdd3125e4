#include "srtc/atmos/profile.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/fields.hpp"
#include "srtc/core/units.hpp"

namespace srtc::atmos {
namespace {
constexpr EnumName<ProfileName> kProfileNames[] = {{ProfileName::kMedian, "median"}, {ProfileName::kQ1, "q1"},
                                                   {ProfileName::kQ2, "q2"},         {ProfileName::kQ3, "q3"},
                                                   {ProfileName::kQ4, "q4"}};
// ESO-258292 integrated r0 at 500 nm, zenith [m] and wind factors (physics.md section 4).
constexpr std::array<double, 5> kR0_m = {0.157, 0.234, 0.178, 0.139, 0.097};
constexpr std::array<double, 5> kWindFactor = {1.052, 0.925, 0.968, 1.079, 1.370};
constexpr double k53 = 5.0 / 3.0;

double moment(const std::vector<Layer>& layers, double Layer::*x) {
  double s = 0.0, c = 0.0;
  for (const auto& l : layers) {
    s += l.cn2_fraction * std::pow(l.*x, k53);
    c += l.cn2_fraction;
  }
  return c > 0.0 ? std::pow(s / c, 0.6) : 0.0;
}

Layer merge(const std::vector<Layer>& layers, std::size_t a, std::size_t b) {  // [a, b)
  std::vector<Layer> g(layers.begin() + a, layers.begin() + b);
  Layer out;
  double wx = 0.0, wy = 0.0;
  for (const auto& l : g) {
    out.cn2_fraction += l.cn2_fraction;
    const double w = l.cn2_fraction * std::pow(l.wind_speed_m_s, k53);
    wx += w * std::cos(units::deg_to_rad(l.wind_direction_deg));
    wy += w * std::sin(units::deg_to_rad(l.wind_direction_deg));
  }
  out.height_m = moment(g, &Layer::height_m);
  out.wind_speed_m_s = moment(g, &Layer::wind_speed_m_s);
  out.wind_direction_deg = (wx == 0.0 && wy == 0.0) ? g.front().wind_direction_deg : units::rad_to_deg(std::atan2(wy, wx));
  if (out.wind_direction_deg < 0.0) out.wind_direction_deg += 360.0;
  return out;
}
}  // namespace

std::string_view to_string(ProfileName p) { return enum_to_string(p, kProfileNames); }
bool parse(std::string_view text, ProfileName& out) { return enum_parse(text, out, kProfileNames); }
std::vector<std::string_view> enum_names(ProfileName) { return enum_names_of(kProfileNames); }

const std::array<EsoLayerRow, kEsoLayers>& eso_35_layer_table() {
  // ESO-258292 (physics.md section 4): height [m], Cn2 % (median, Q1..Q4), base wind [m/s], direction [deg].
  static const std::array<EsoLayerRow, kEsoLayers> table = {{
      {30, {24.2, 22.6, 25.1, 25.5, 23.6}, 5.5, 69.40},
      {90, {12.0, 11.2, 11.6, 11.9, 13.1}, 5.5, 69.73},
      {150, {9.68, 10.1, 9.57, 9.32, 9.81}, 5.1, 70.06},
      {200, {5.90, 6.40, 5.84, 5.57, 5.77}, 5.5, 70.33},
      {245, {4.73, 4.15, 3.70, 4.50, 6.58}, 5.6, 70.58},
      {300, {4.73, 4.15, 3.70, 4.50, 6.58}, 5.7, 70.88},
      {390, {4.73, 4.15, 3.70, 4.50, 6.58}, 5.8, 71.38},
      {600, {4.73, 4.15, 3.70, 4.50, 6.58}, 6.0, 72.65},
      {1130, {3.99, 3.10, 3.25, 4.19, 5.40}, 6.5, 76.79},
      {1880, {3.24, 2.26, 3.47, 4.04, 3.20}, 7.0, 93.52},
      {2630, {1.62, 1.13, 1.74, 2.02, 1.60}, 7.5, 185.61},
      {3500, {2.60, 2.21, 3.00, 3.04, 2.18}, 8.5, 267.12},
      {4500, {1.56, 1.33, 1.80, 1.82, 1.31}, 9.5, 281.42},
      {5500, {1.04, 0.88, 1.20, 1.21, 0.87}, 11.5, 284.26},
      {6500, {1.00, 1.47, 1.30, 0.86, 0.37}, 17.5, 286.76},
      {7500, {1.20, 1.77, 1.56, 1.03, 0.45}, 23.0, 288.82},
      {8500, {0.40, 0.59, 0.52, 0.34, 0.15}, 26.0, 281.51},
      {9500, {1.40, 2.06, 1.82, 1.20, 0.52}, 29.0, 274.20},
      {10500, {1.30, 1.92, 1.70, 1.11, 0.49}, 32.0, 276.93},
      {11500, {0.70, 1.03, 0.91, 0.60, 0.26}, 27.0, 277.96},
      {12500, {1.60, 2.30, 1.87, 1.43, 0.80}, 22.0, 277.64},
      {13500, {2.59, 3.75, 3.03, 2.31, 1.29}, 14.5, 275.87},
      {14500, {1.90, 2.76, 2.23, 1.70, 0.95}, 9.5, 276.18},
      {15500, {0.99, 1.43, 1.15, 0.88, 0.49}, 6.3, 278.88},
      {16500, {0.62, 0.89, 0.72, 0.55, 0.31}, 5.5, 281.44},
      {17500, {0.40, 0.58, 0.47, 0.36, 0.20}, 6.0, 275.80},
      {18500, {0.25, 0.36, 0.30, 0.22, 0.12}, 6.5, 270.16},
      {19500, {0.22, 0.31, 0.25, 0.19, 0.10}, 7.0, 272.54},
      {20500, {0.19, 0.27, 0.22, 0.17, 0.09}, 7.5, 276.16},
      {21500, {0.14, 0.20, 0.16, 0.12, 0.07}, 8.0, 275.62},
      {22500, {0.11, 0.16, 0.13, 0.10, 0.06}, 8.5, 274.08},
      {23500, {0.06, 0.09, 0.07, 0.06, 0.03}, 9.0, 272.54},
      {24500, {0.09, 0.12, 0.11, 0.08, 0.05}, 9.5, 262.66},
      {25500, {0.05, 0.07, 0.06, 0.04, 0.02}, 10.0, 247.51},
      {26500, {0.04, 0.06, 0.05, 0.04, 0.02}, 10.0, 232.35},
  }};
  return table;
}

double eso_r0_m(ProfileName p) { return kR0_m[static_cast<int>(p)]; }
double eso_wind_factor(ProfileName p) { return kWindFactor[static_cast<int>(p)]; }

std::vector<Layer> eso_layers(ProfileName p, bool scale_wind) {
  const int k = static_cast<int>(p);
  const double factor = scale_wind ? kWindFactor[k] : 1.0;
  std::vector<Layer> out;
  double total = 0.0;
  for (const auto& r : eso_35_layer_table()) total += r.pct[k];
  for (const auto& r : eso_35_layer_table())
    out.push_back({r.height_m, r.pct[k] / total, r.wind_m_s * factor, r.wind_dir_deg});
  // The published percentages sum to 100 within their rounding (tested); normalising by their
  // sum makes the fractions sum to 1 exactly.
  return out;
}

std::vector<Layer> at_zenith_angle(std::vector<Layer> layers, double zenith_deg) {
  const double c = std::cos(units::deg_to_rad(zenith_deg));
  if (!(zenith_deg >= 0.0 && zenith_deg < 90.0)) throw InvalidArgument(expected_got("zenith_deg", "in [0, 90)", std::to_string(zenith_deg)));
  for (auto& l : layers) l.height_m /= c;
  return layers;
}

std::vector<Layer> compress_layers(const std::vector<Layer>& layers, int n_layers) {
  if (n_layers < 1) throw InvalidArgument(expected_got("n_layers", ">= 1", std::to_string(n_layers)));
  const std::size_t n = layers.size();
  const std::size_t m = static_cast<std::size_t>(n_layers);
  if (m >= n) return layers;
  // cost(a, b) = sum_{i in [a,b)} c_i (h_i - hbar)^2, hbar the Cn2-weighted mean height; DP over
  // partitions of the ordered layers into m contiguous groups (n <= a few hundred: O(m n^2)).
  std::vector<double> sc(n + 1, 0.0), sh(n + 1, 0.0), shh(n + 1, 0.0);
  for (std::size_t i = 0; i < n; ++i) {
    const double c = layers[i].cn2_fraction, h = layers[i].height_m;
    sc[i + 1] = sc[i] + c;
    sh[i + 1] = sh[i] + c * h;
    shh[i + 1] = shh[i] + c * h * h;
  }
  auto cost = [&](std::size_t a, std::size_t b) {
    const double c = sc[b] - sc[a];
    if (c <= 0.0) return 0.0;
    const double s = sh[b] - sh[a];
    return std::max(0.0, (shh[b] - shh[a]) - s * s / c);
  };
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<std::vector<double>> best(m + 1, std::vector<double>(n + 1, inf));
  std::vector<std::vector<std::size_t>> cut(m + 1, std::vector<std::size_t>(n + 1, 0));
  best[0][0] = 0.0;
  for (std::size_t g = 1; g <= m; ++g)
    for (std::size_t b = g; b <= n; ++b)
      for (std::size_t a = g - 1; a < b; ++a) {
        const double v = best[g - 1][a] + cost(a, b);
        if (v < best[g][b]) {
          best[g][b] = v;
          cut[g][b] = a;
        }
      }
  std::vector<std::size_t> bounds(m + 1);
  bounds[m] = n;
  for (std::size_t g = m; g >= 1; --g) bounds[g - 1] = cut[g][bounds[g]];
  std::vector<Layer> out;
  for (std::size_t g = 0; g < m; ++g) out.push_back(merge(layers, bounds[g], bounds[g + 1]));
  return out;
}

double height_moment_m(const std::vector<Layer>& layers) { return moment(layers, &Layer::height_m); }
double wind_moment_m_s(const std::vector<Layer>& layers) { return moment(layers, &Layer::wind_speed_m_s); }

}  // namespace srtc::atmos
