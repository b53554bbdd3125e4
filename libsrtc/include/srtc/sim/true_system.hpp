#pragma once
// The TRUE system of a validation where it differs from the one the CM was calibrated for (issue
// 15 item 1; libsrtc/doc/simulation.md, "The true system: mis-modulation, pupil offset, IF
// errors, missing segments"). Each error is a `validation` key (SimOptions), off by default; the
// calibration, the CM, the valid subapertures and the PWFS reference signals stay the nominal ones.
//
//   Mis-modulation:  r_true = r_cal + e [lambda/D], r_cal = wfs.modulation_radius_lambda_over_d x
//                    wfs.modulation_error_factor, e = validation.modulation_error_lambda_over_d; the
//                    true sensor has modulation_error_factor r_true / r_nominal (the same points).
//   Pupil offset:    pupil image q (1..4) moves by (sx_q c + dx_q, sy_q c + dy_q) detector pixels,
//                    c = validation.pupil_face_shift_px (every image outwards, sx_q, sy_q the signs
//                    of the quadrant, pyramid_wfs.hpp), (dx_q, dy_q) = validation.pupil_face_shifts_px
//                    (x1, y1, ..., x4, y4); in pupil pixels p times that (p = pixels_per_subaperture),
//                    added to wfs.face_shifts_px: a phase ramp on face q of the focal-plane mask, i.e.
//                    a Fourier (sub-pixel) shift of that pupil image.
//   IF model error:  c2p_true(:, a) = g_a f_a, f_a(r) = f(r / s_a) (support s_a x the model's),
//                    g_a = 1 + sigma_g n_a, s_a = exp(sigma_s m_a), n_a, m_a ~ N(0, 1) drawn from
//                    std::mt19937_64(seed): all n_a, then all m_a (sigma_g = true_m4_gain_error_rms,
//                    sigma_s = true_m4_shape_error_rms); on top of validation.true_m4_coupling.
//   Missing segments: the simulated pupil's pupil.missing_segments / missing_flowers plus
//                    validation.true_missing_segments / true_missing_flowers (pupil_model.md numbering).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <cstdint>
#include <memory>
#include <vector>

#include "srtc/geometry/grid.hpp"
#include "srtc/geometry/misregistration.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/wfs/pyramid_options.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::dm {
class M4;
}

namespace srtc::sim {

/// Bound of validation.true_m4_gain_error_rms and true_m4_shape_error_rms: at 0.3 a gain is 1 -
/// 3.3 sigma = 0 with probability 4e-4 per actuator, so larger values would flip actuators.
inline constexpr double kMaxIfErrorRms = 0.3;
/// Bound of |validation.pupil_face_shift_px| and of each pupil_face_shifts_px value [detector px].
inline constexpr double kMaxFaceShiftPx = 100.0;
/// Bound of |validation.modulation_error_lambda_over_d| [lambda/D].
inline constexpr double kMaxModulationErrorLambdaOverD = 100.0;

/// The errors of the true system as loop inputs (LoopInputs::true_errors). Default: none.
struct TrueSystemErrors {
  /// Modulation radius error e of the true PWFS [lambda/D].
  double modulation_error_lambda_over_d = 0.0;
  /// Extra shifts of the true PWFS's pupil images, x1, y1, ..., x4, y4 [detector pixels]; empty = none.
  std::vector<double> face_shifts_px;
  /// Per-actuator gains g_a and width factors s_a of the true M4's influence functions; empty = 1.
  Eigen::VectorXd m4_gain;
  Eigen::VectorXd m4_width_factor;
  /// True when the true PWFS differs from the nominal one (then the loop keeps the nominal
  /// sensor's reference signals and valid subapertures).
  bool wfs_differs() const;
};

/// The options of the true PWFS: nominal with the modulation radius r_cal + e (factor
/// modulation_error_factor + e / modulation_radius_lambda_over_d) and p x face_shifts_px added to
/// wfs.face_shifts_px. Without errors the nominal options unchanged. ConfigError naming
/// validation.modulation_error_lambda_over_d when the nominal radius is 0 or r_cal + e <= 0, and
/// validation.pupil_face_shifts_px when face_shifts_px is neither empty nor 8 values.
wfs::PyramidOptions true_wfs_options(const wfs::PyramidOptions& nominal, const TrueSystemErrors& errors);

/// The face shifts [detector pixels] of a common outward shift c and per-face shifts d (empty or
/// 8 values): (sx_q c + d_xq, sy_q c + d_yq) for q = 1..4; empty when c = 0 and d is empty.
std::vector<double> face_shifts_px(double common_px, const std::vector<double>& per_face_px);

/// Gains and width factors of the IF model error (see the top of this file) for n_act actuators:
/// empty vectors for an rms of 0 (so no error is bit-identical to none).
struct M4IfErrors {
  Eigen::VectorXd gain, width_factor;
};
M4IfErrors draw_m4_if_errors(int n_actuators, double gain_rms, double shape_rms, std::uint64_t seed);

/// The true sensor, as the closed loop and `srtc measure-imat` simulate it: the PWFS of
/// true_wfs_options(nominal, errors) on the simulated pupil map, with the valid subapertures
/// `valid` (empty: the sensor's own, or the nominal sensor's when the true one differs); when the
/// true sensor differs (wfs_differs()), the nominal sensor's reference signals on the same pupil
/// and valid set (the RTC subtracts the reference it measured before the error appeared).
/// DimensionMismatch for a valid mask that is not n_sub x n_sub; ConfigError as true_wfs_options.
std::unique_ptr<wfs::PyramidWfs> make_true_pwfs(const geometry::Map& pupil_map, const wfs::PyramidOptions& nominal,
                                                const TrueSystemErrors& errors, const wfs::BoolMap& valid);

/// The true M4's influence functions on the pupil grid: c2p(grid, angle_deg, misregistration,
/// width factors s_a) x diag(g_a) with the IF model error of `errors` (none when its vectors are
/// empty). DimensionMismatch when a non-empty error vector does not have one value per actuator.
Eigen::SparseMatrix<double> true_c2p(const dm::M4& m4, const geometry::SquareGrid& grid, double angle_deg,
                                     const geometry::Misregistration& misregistration, const TrueSystemErrors& errors);

/// The simulated pupil's options: pupil with the true missing segments and flowers added.
/// ConfigError naming validation.true_missing_segments[k] / true_missing_flowers[k] for an index
/// that is not a segment of the ring.
geometry::PupilOptions true_pupil_options(const geometry::PupilOptions& pupil, const std::vector<int>& missing_segments,
                                          const std::vector<int>& missing_flowers);

}  // namespace srtc::sim
