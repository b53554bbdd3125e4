#pragma once
// Robustness scenarios of a validation (issue 15; libsrtc/doc/simulation.md, "What can differ from
// the calibration"): what the `validation` keys of SimOptions become as loop inputs. The CLI
// calls apply_scenarios; the pieces are public so that each can be tested on its own.
//
//   Initial petal error:  piston_p [m] per petal label p = 1..n (list + pattern, see SimOptions):
//                         "single": piston_{initial_petal} += A;  "vortex": piston_k += k / n A.
//   Vibrations:           SimOptions' parallel lists -> VibrationLine (mas -> rad).
//   Zernike NCPA:         OPD = sum_j c_j Z_j(r / R, theta), R = nominal diameter / 2, Noll from
//                         j = 1 (metrics/zernike.hpp), 0 outside the disk.
//   Water-vapour NCPA:    s = an open-loop von Karman screen (atmos::fft_phase_screen_pair, L0,
//                         3 subharmonic levels, its own seed); c = argmin sum_pupil w (s - sum_j
//                         c_j Z_j)^2 over j = 2 .. N + 1 (weighted least squares, w the simulated
//                         pupil's transmission; normal equations); OPD = g sum_j c_j Z_j on the
//                         pupil (0 outside), g such that the piston-removed w-weighted rms over
//                         the pupil is the requested rms.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "srtc/geometry/grid.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/vibrations.hpp"

namespace srtc::sim {

/// The per-petal pistons [m] the options ask for (list + pattern), n_petals long (or empty when
/// none is asked). Throws ConfigError naming validation.initial_petal / initial_petal_piston_nm
/// when they do not fit the pupil's n_petals.
std::vector<double> initial_petal_pistons_m(const SimOptions& options, int n_petals);

/// The vibration lines of the options (amplitudes in rad). Throws ConfigError naming
/// validation.vibration_frequency_hz[i] for a line at or above frame_rate_hz / 2 (if > 0).
std::vector<VibrationLine> vibration_lines(const SimOptions& options, double frame_rate_hz = 0.0);

/// OPD [m] of Zernike coefficients [nm rms, Noll from j = 1] over the disk of diameter_m.
geometry::Map zernike_opd_m(const std::vector<double>& coefficients_nm, const geometry::SquareGrid& grid,
                            double diameter_m);

struct WaterVapourNcpa {
  geometry::Map opd_m;              ///< The NCPA on the grid [m] (0 outside the pupil).
  Eigen::VectorXd coefficients_m;   ///< Its Zernike coefficients [m rms], index i = Noll j = i + 2.
  double fit_residual_rms_m = 0.0;  ///< rms of screen - fit over the pupil, scaled like the map [m].
};

/// The water-vapour NCPA (see the top of this file). rms_m > 0, n_zernike >= 1; InvalidArgument
/// when the pupil is empty or not on the grid.
WaterVapourNcpa water_vapour_ncpa(const geometry::SquareGrid& grid, const geometry::Map& pupil, double diameter_m,
                                  double rms_m, int n_zernike, double L0_m, std::uint64_t seed);

/// The true system's errors (true_system.hpp) into `in`: in.true_errors (mis-modulation, face
/// shifts, M4 gains and widths for in.m2c's actuators, or the M4 layout's when m2c is empty) and
/// the true missing segments in in.pupil (the simulated pupil; the valid subapertures and the CM
/// stay the caller's). ConfigError naming the validation key for a bad value.
void apply_true_system(const SimOptions& options, LoopInputs& in);

/// The low-wind effect's and the wind shake's keys into in.lwe and in.windshake (lwe.hpp,
/// vibrations.hpp): every parameter but the data (in.lwe.cube_m and in.windshake.psd, which the
/// pipeline reads from validation.lwe_fits and validation.windshake_psd); the wind-shake series
/// length is max(validation.n_frames, kWindShakeMinSamples). Called by apply_scenarios.
void apply_lwe_and_windshake(const SimOptions& options, LoopInputs& in);

/// Fills the scenario inputs of `in` from the options (apply_true_system first): initial_petal_piston_m, vibrations and
/// vibration_seed, and adds the Zernike and water-vapour NCPA to in.ncpa_opd_m (which may already
/// hold a FITS map). Uses in.pupil, in.rotation_deg, in.wfs (grid, frame rate) and in.atmosphere
/// (L0), so call it once those are set; then apply_lwe_and_windshake. ConfigError naming the key for a bad scenario option.
void apply_scenarios(const SimOptions& options, LoopInputs& in);

}  // namespace srtc::sim
