#pragma once
// Small sample systems shared by the tests, examples and benchmarks: the real 798-segment ELT pupil
// on a coarse PWFS grid and a proportionally coarser M4. Each builds in milliseconds.
#include <memory>

#include "srtc/dm/m4.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"

namespace srtc::testing {

/// Options of a sample system with n_subapertures across 40 m (the METIS span) and p pixels per
/// subaperture. The M4 pitch keeps the METIS ratio pitch / subaperture = 0.5 / 0.444 = 1.125 and
/// actuators_per_petal scales as (0.5 / pitch)^2 * 892, so the mirror covers the same area.
struct SampleOptions {
  geometry::PupilOptions pupil;
  geometry::WfsGridOptions wfs;
  dm::VdmOptions vdm;
  dm::M4Options m4;
};
SampleOptions sample_options(int n_subapertures = 16, int pixels_per_subaperture = 2);

/// A built sample system: pupil, PWFS grid, pupil map on the pupil grid, VDM and M4.
struct SampleSystem {
  SampleOptions options;
  geometry::ElPupil pupil;
  geometry::WfsGrid wfs;
  geometry::Map pupil_map;  ///< Transmission on wfs.pupil_grid().
  dm::VirtualDm vdm;
  dm::M4 m4;
};

/// Annulus transmission (outer radius r_out_m, inner r_in_m) on an n x n grid of pixel_m, with
/// fractional coverage from sub x sub point sampling of each pixel (symmetric under x/y mirrors and
/// 90-degree rotations).
geometry::Map annulus(int n, double pixel_m, double r_out_m, double r_in_m, int sub = 8);

/// 16 x 16 subapertures (pupil grid 32 x 32 px of 1.25 m; M4 of 6 x 28 actuators, pitch 2.81 m).
std::unique_ptr<SampleSystem> small_elt_16();
/// 24 x 24 subapertures (pupil grid 48 x 48 px of 0.83 m; M4 of 6 x 63 actuators, pitch 1.875 m).
std::unique_ptr<SampleSystem> small_elt_24();
/// Any size (same rules as above).
std::unique_ptr<SampleSystem> make_sample_system(int n_subapertures, int pixels_per_subaperture = 2);

}  // namespace srtc::testing
