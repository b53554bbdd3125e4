#include "testing/sample_systems.hpp"

#include <cmath>

namespace srtc::testing {
namespace {
/// METIS ratio of the M4 pitch on M1 to the PWFS subaperture size: 0.5 m / (40 m / 90).
constexpr double kM4PitchPerSubaperture = 0.5 / (40.0 / 90.0);
/// Baseline M4: 892 actuators per petal at a pitch of 0.5 m.
constexpr double kBaselineActuatorsPerPetal = 892.0;
constexpr double kBaselinePitchM = 0.5;
}  // namespace

geometry::Map annulus(int n, double pixel_m, double r_out_m, double r_in_m, int sub) {
  geometry::Map m(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      int in = 0;
      for (int a = 0; a < sub; ++a)
        for (int b = 0; b < sub; ++b) {
          const double x = (ix - 0.5 * (n - 1) + (a + 0.5) / sub - 0.5) * pixel_m;
          const double y = (iy - 0.5 * (n - 1) + (b + 0.5) / sub - 0.5) * pixel_m;
          const double r = std::hypot(x, y);
          in += (r <= r_out_m && r >= r_in_m) ? 1 : 0;
        }
      m(iy, ix) = static_cast<double>(in) / (sub * sub);
    }
  return m;
}

SampleOptions sample_options(int n_subapertures, int pixels_per_subaperture) {
  SampleOptions o;
  o.wfs.n_subapertures = n_subapertures;
  o.wfs.pixels_per_subaperture = pixels_per_subaperture;
  const double subap = o.wfs.grid_span_m / n_subapertures;
  o.m4.pitch_m = kM4PitchPerSubaperture * subap;
  const double ratio = kBaselinePitchM / o.m4.pitch_m;
  o.m4.actuators_per_petal = std::max(1, static_cast<int>(std::lround(kBaselineActuatorsPerPetal * ratio * ratio)));
  return o;
}

std::unique_ptr<SampleSystem> make_sample_system(int n_subapertures, int pixels_per_subaperture) {
  const SampleOptions o = sample_options(n_subapertures, pixels_per_subaperture);
  geometry::ElPupil pupil(o.pupil);
  geometry::WfsGrid wfs(o.wfs);
  geometry::Map map = pupil.sample(wfs.pupil_grid());
  dm::VirtualDm vdm(wfs, map, o.vdm);
  dm::M4 m4(o.m4);
  return std::unique_ptr<SampleSystem>(
      new SampleSystem{o, std::move(pupil), std::move(wfs), std::move(map), std::move(vdm), std::move(m4)});
}

std::unique_ptr<SampleSystem> small_elt_16() { return make_sample_system(16); }
std::unique_ptr<SampleSystem> small_elt_24() { return make_sample_system(24); }

}  // namespace srtc::testing
