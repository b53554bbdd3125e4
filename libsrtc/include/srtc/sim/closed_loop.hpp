#pragma once
// The closed-loop validation simulator (DESIGN.md section 3 item 8; derivation and frame timing
// in libsrtc/doc/simulation.md).
//
// Per frame k (all OPDs in metres on the PWFS pupil grid, which is also the science grid):
//   phi_k   = atmosphere OPD (frozen flow, advanced by one frame period) + static aberration
//             + initial petal pistons (static, from frame 0: inputs.initial_petal_piston_m)
//             + vibration and wind-shake tilt theta_x(k) x + theta_y(k) y (vibrations.hpp)
//             + low-wind-effect OPD (lwe.hpp: a FITS cube and / or the per-petal AR(1) planes)
//   x_k     = m2c y_{k-1}                         M4 surface [m], y the controller's mirror command
//             (formed from the CCS's applied shapes, which are m2c a: the delay line is linear,
//             so no n_act x n_modes product is needed here)
//   r_k     = phi_k - c2p_true(theta_sim, misreg_sim) x_k       WFS-path residual
//   s_k     = PWFS(r_k) with photon and read noise              signals (n_signals)
//   e_k     = s2m s_k                             modal error (float32 gemv)
//   c_k     = PI(e_k); a_k = CCS(c_k); accept(a_k)              control module
//   y_k     = delay line (1.1 frames: (1 - f) a_{k-n} + f a_{k-n-1})
//   q_k     = r_k + ncpa                           science-path residual, fed to the observers
// c2p_true uses the TRUE influence functions (a dm::M4Options that may differ from the one the CM
// was calibrated with: IF model error), the SIMULATION's pupil angle and mis-registration (which
// may differ from those the CM was made for). The PWFS sees the simulation's pupil.
//
// Per frame the loop also computes the statistics of q_k and the piston-removed rms of phi_k
// once (metrics/residual_statistics.hpp: piston, piston-removed variance and rms, tip-tilt
// plane), handed to the observers in FrameView: the validation's time series, its metrics
// accumulator and its warm-up check all read these instead of recomputing them.
//
// Model / data split (Pinocchio style): the constructor (prepare) builds every operator and work
// buffer; step() then allocates nothing (tests/sim/closed_loop_test.cpp,
// StepDoesNotAllocateAfterSetUp: PWFS, noise, atmosphere, CM, controller, CCS, modal projection,
// statistics). Observers are the caller's: the validation's own (time series, metrics, actuator
// statistics) allocate nothing per frame either (validation_test.cpp), except FFTW's thread pool
// when the PSF or PWFS FFTs run on several threads (FFTW may start a worker when its pool is busy).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "srtc/atmos/atmosphere.hpp"
#include "srtc/control/ccs.hpp"
#include "srtc/control/controller.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/misregistration.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/metrics/residual_statistics.hpp"
#include "srtc/sim/true_system.hpp"
#include "srtc/sim/lwe.hpp"
#include "srtc/sim/vibrations.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::sim {

/// Pass/fail thresholds of a validation (section `validation.thresholds`). A threshold of 0
/// disables its check.
struct ThresholdOptions {
  /// Minimum Strehl at the science wavelength (peak of the long exposure; the seed's METIS
  /// requirement is 0.6 at 3.7 um).
  double min_strehl = 0.6;
  /// Maximum rms over time of the piston of any pupil fragment (petal) [nm].
  double max_petal_piston_nm = 50.0;
  /// Maximum mean residual wavefront rms [nm] (0 = not checked).
  double max_wavefront_rms_nm = 0.0;
  /// Maximum tip-tilt jitter from the wavefront [mas] (0 = not checked).
  double max_tt_jitter_mas = 0.0;
  /// Maximum fraction of frames the CCS dropped (0.05 = 5 %; negative = not checked).
  double max_dropped_fraction = 0.05;
  /// Maximum ratio of the residual rms to the turbulence rms in any warm-up frame after the
  /// first kWarmupGraceFrames (a loop that diverges during the warm-up makes the residual larger
  /// than the turbulence it should correct, and fails even if the metrics after the warm-up
  /// would not see it; 0 = not checked).
  double max_warmup_residual_ratio = 1.0;

  template <class V>
  void visit_fields(V& v) {
    v.field("min_strehl", min_strehl, "Minimum long-exposure Strehl at the science wavelength (0 = no check).");
    v.field("max_petal_piston_nm", max_petal_piston_nm, "Maximum rms over time of a petal's piston against the pupil mean, static part included [nm] (0 = no check).");
    v.field("max_wavefront_rms_nm", max_wavefront_rms_nm, "Maximum mean residual wavefront rms [nm] (0 = no check).");
    v.field("max_tt_jitter_mas", max_tt_jitter_mas, "Maximum tip-tilt jitter from the wavefront [mas] (0 = no check).");
    v.field("max_dropped_fraction", max_dropped_fraction, "Maximum fraction of CCS-dropped frames (< 0 = no check).");
    v.field("max_warmup_residual_ratio", max_warmup_residual_ratio,
            "Maximum residual / turbulence rms in any warm-up frame after the first 10 (divergence; 0 = no check).");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// The closed-loop validation (section `validation:`).
/// Bounds of the validation run's counts (SimOptions::validate).
inline constexpr int kMaxFrames = 10000000;    ///< 10^7 frames: ~3 hours of a 1 kHz loop.
inline constexpr int kMaxNcpaZernike = 10000;  ///< Zernike coefficients of validation.ncpa_zernike_nm.
inline constexpr int kMaxWaterVapourZernike = 2000;  ///< validation.ncpa_water_vapour_n_zernike.
inline constexpr int kMaxVibrationLines = 100;       ///< Lines of validation.vibration_frequency_hz.
inline constexpr int kMaxPetals = 64;                ///< Petal index bound of validation.initial_petal*.

struct SimOptions {
  /// Frames simulated (at wfs.frame_rate_hz).
  int n_frames = 2000;
  /// First frames left out of the metrics (loop convergence). The seed measured 6000 frames after
  /// a closure period; 200 frames (0.2 s at 1 kHz) is several times the closed-loop time constant
  /// at gain 0.45.
  int warmup_frames = 200;
  /// Science wavelength [m] (L band, 3.7 um); replaces metrics.wavelength_m in a validation.
  double science_wavelength_m = 3.7e-6;
  /// Pupil angle of the simulated telescope, added to pupil.rotation_deg [deg, counter-clockwise].
  /// M4 co-rotates with the pupil. The CM's own angle may differ: that is the test.
  double rotation_deg = 0.0;
  /// true: the M4 mis-registration of the simulation is the configuration's m4_misregistration
  /// (the one the CM was made for); false: validation.m4_misregistration below.
  bool use_config_misregistration = true;
  geometry::Misregistration m4_misregistration;
  /// True influence-function coupling of M4 (IF model error); 0 = the model's m4.coupling.
  double true_m4_coupling = 0.0;
  /// The true system's other errors (true_system.hpp; simulation.md, "The true system"), all off
  /// by default. Mis-modulation: the true PWFS modulates at r + this [lambda/D] (the CM: r).
  double modulation_error_lambda_over_d = 0.0;
  /// Pupil offset by the pyramid prism angles [WFS detector pixels = subapertures]: every pupil
  /// image moves outwards by this along x and y (image q by (sx_q c, sy_q c)), plus the per-face
  /// shifts x1, y1, ..., x4, y4 of pupil_face_shifts_px (empty = none).
  double pupil_face_shift_px = 0.0;
  std::vector<double> pupil_face_shifts_px = {};
  /// IF model error: rms of a random per-actuator gain error (fraction) and of the log of a
  /// per-actuator width factor of the influence functions, seeded by true_m4_error_seed.
  double true_m4_gain_error_rms = 0.0;
  double true_m4_shape_error_rms = 0.0;
  int true_m4_error_seed = 97531;
  /// Segments missing in the TRUE pupil only (pupil_model.md numbering; a flower = the segment
  /// and its up to 6 neighbours); the calibration, CM and valid subapertures keep the configuration's.
  std::vector<int> true_missing_segments = {};
  std::vector<int> true_missing_flowers = {};
  /// Frames with the loop open (mirror flat, no command) before it closes; 0 = the loop is
  /// closed from frame 0 starting from a flat mirror.
  int open_loop_frames = 0;
  /// Frames that use the initial CM (a more regularised one, `--initial-cm`), as the seed does
  /// for loop closure (its reconstructor alpha 5 for 1200 frames). Ignored without one.
  int initial_cm_frames = 0;
  /// Static NCPA between WFS and science path: Zernike coefficients in nm rms, Noll order from
  /// j = 1 (piston), seen by the science path only.
  std::vector<double> ncpa_zernike_nm = {};
  /// Static NCPA OPD map (FITS, nm, on the PWFS pupil grid), read by the CLI (empty = none).
  std::string ncpa_fits = "";
  /// Water-vapour seeing NCPA (the METIS study: 130 nm expected from optics, WV 300-400 nm): the
  /// first ncpa_water_vapour_n_zernike Noll Zernikes (j = 2 .. N + 1) fitted to an open-loop von
  /// Karman screen (atmosphere.L0_m, seed ncpa_water_vapour_seed), scaled to this piston-removed
  /// rms over the simulated pupil [nm]; science path only, added to the other NCPA (0 = off).
  double ncpa_water_vapour_rms_nm = 0.0;
  int ncpa_water_vapour_n_zernike = 100;
  int ncpa_water_vapour_seed = 1357;
  /// Initial petal error (the study's LWE approximation): a static piston per petal [nm of OPD]
  /// in the common path from frame 0, label order of the sheet's petals (petals.fits: 1..n, index
  /// 0 = petal 1); shorter lists leave the other petals at 0; empty = none. The pattern adds:
  /// "single" gives petal initial_petal the amplitude, "vortex" gives petal k (1..n) k/n x the
  /// amplitude (pistons increasing around the pupil); "none" adds nothing.
  std::vector<double> initial_petal_piston_nm = {};
  std::string initial_petal_pattern = "none";
  double initial_petal_amplitude_nm = 0.0;
  int initial_petal = 1;
  /// Tip-tilt vibration lines (vibrations.hpp), one entry per line in each list: frequency [Hz],
  /// amplitude = rms of the tilt angle (image motion on sky) on each axis it drives [mas], axis
  /// "x", "y" or "both" (empty list = both for every line), damping ratio (0 = pure sine, else a
  /// white-noise-driven resonance; empty list = 0 for every line). Common path, every frame.
  std::vector<double> vibration_frequency_hz = {};
  std::vector<double> vibration_amplitude_mas = {};
  std::vector<std::string> vibration_axis = {};
  std::vector<double> vibration_damping = {};
  /// Seed of the vibration phases and noise (run k of n_seeds: vibration_seed + k).
  int vibration_seed = 2468;
  /// Low-wind effect (lwe.hpp), common path, two sources summed and scaled by lwe_mu:
  /// (a) lwe_fits, a FITS cube of OPD frames [m] (n_z x n_y x n_x; resampled bilinearly to the
  /// pupil grid when its size differs), frame floor(t lwe_fits_rate_hz) mod n_z at time t of the
  /// loop (relative to the configuration file's folder; empty = none);
  /// (b) the parametric model: per petal, piston, tip and tilt planes each an AR(1) process of
  /// time constant lwe_time_constant_s, piston rms lwe_rms_nm [nm OPD] (0 = off), tip and tilt
  /// rms lwe_tiptilt_fraction x lwe_rms_nm (each term's rms over the petal), seed lwe_seed (run
  /// k of n_seeds: + k). lwe_ramp_s: a linear ramp from 0 at the loop closure
  /// (open_loop_frames) to full over that time (the study's 0.2 s; 0 = full from frame 0).
  std::string lwe_fits = "";
  double lwe_fits_rate_hz = 0.0;
  double lwe_mu = 1.0;
  double lwe_rms_nm = 0.0;
  double lwe_tiptilt_fraction = 1.0;
  double lwe_time_constant_s = 1.0;
  double lwe_ramp_s = 0.0;
  int lwe_seed = 3579;
  /// Wind shake from a PSD (vibrations.hpp): a CSV file of the one-sided PSD of the tilt angle
  /// (image motion on sky) per axis, columns frequency_hz, psd_x [mas^2/Hz] and optionally psd_y
  /// (else the same PSD on y), synthesised by random phases (seed windshake_seed, run k: + k),
  /// common path; windshake_rms_mas > 0 rescales both axes to this 2-D rms sqrt(rms_x^2 + rms_y^2)
  /// [mas] (0 = as the PSD gives). Empty = none. Relative to the configuration file's folder.
  std::string windshake_psd = "";
  double windshake_rms_mas = 0.0;
  int windshake_seed = 9753;
  /// Project the residual on the modes every frame (residual modal variance vs mode index).
  bool modal_residuals = true;
  /// Random seed of the WFS noise of the loop (the atmosphere has its own seed).
  int noise_seed = 4321;
  /// Atmosphere and noise seeds a validation runs: run k (0..n_seeds-1) uses atmosphere.seed + k
  /// and noise_seed + k, each from a fresh loop; the CM passes only if every run passes, and the
  /// sheet is that of the worst run (lowest Strehl) with every run's figures and their spread.
  int n_seeds = 1;
  ThresholdOptions thresholds;

  template <class V>
  void visit_fields(V& v) {
    v.field("n_frames", n_frames, "Frames simulated.");
    v.field("warmup_frames", warmup_frames, "First frames excluded from the metrics.");
    v.field("science_wavelength_m", science_wavelength_m, "Science wavelength [m].");
    v.field("rotation_deg", rotation_deg, "Simulated pupil angle added to pupil.rotation_deg [deg].");
    v.field("use_config_misregistration", use_config_misregistration,
            "Simulate M4 with the configuration's m4_misregistration (false: validation.m4_misregistration).");
    v.section("m4_misregistration", m4_misregistration, "True M4 mis-registration of the simulation.");
    v.field("true_m4_coupling", true_m4_coupling, "True M4 influence-function coupling (0 = the model's).");
    v.field("modulation_error_lambda_over_d", modulation_error_lambda_over_d,
            "Mis-modulation: the true PWFS modulates at the nominal radius + this [lambda/D] (0 = none).");
    v.field("pupil_face_shift_px", pupil_face_shift_px,
            "Pupil offset by the prism angles: every true pupil image moves outwards by this in x and y [detector px].");
    v.field("pupil_face_shifts_px", pupil_face_shifts_px,
            "Per-face true pupil-image shifts x1,y1,...,x4,y4 [detector px], added to pupil_face_shift_px (empty = none).");
    v.field("true_m4_gain_error_rms", true_m4_gain_error_rms,
            "IF model error: rms of a random per-actuator gain error of the true M4 (fraction; 0 = none).");
    v.field("true_m4_shape_error_rms", true_m4_shape_error_rms,
            "IF model error: rms of the log of a random per-actuator IF width factor of the true M4 (0 = none).");
    v.field("true_m4_error_seed", true_m4_error_seed, "Seed of the true M4's gain and shape errors.");
    v.field("true_missing_segments", true_missing_segments,
            "Segments missing in the simulated pupil only (the CM keeps the configuration's pupil).");
    v.field("true_missing_flowers", true_missing_flowers,
            "Flowers (segment + 6 neighbours) missing in the simulated pupil only.");
    v.field("open_loop_frames", open_loop_frames, "Frames with the loop open before closing (0 = closed on a flat mirror).");
    v.field("initial_cm_frames", initial_cm_frames, "Frames using the initial (more regularised) CM.");
    v.field("ncpa_zernike_nm", ncpa_zernike_nm, "Static NCPA, Zernike coefficients [nm rms], Noll order from j = 1.");
    v.field("ncpa_fits", ncpa_fits, "Static NCPA OPD map (FITS, nm, PWFS pupil grid; empty = none).");
    v.field("ncpa_water_vapour_rms_nm", ncpa_water_vapour_rms_nm,
            "Water-vapour NCPA: Zernike fit of a phase screen scaled to this rms over the pupil [nm] (0 = off).");
    v.field("ncpa_water_vapour_n_zernike", ncpa_water_vapour_n_zernike,
            "Zernikes of the water-vapour NCPA fit (Noll j = 2 .. N + 1).");
    v.field("ncpa_water_vapour_seed", ncpa_water_vapour_seed, "Seed of the water-vapour NCPA's phase screen.");
    v.field("initial_petal_piston_nm", initial_petal_piston_nm,
            "Initial petal error: static piston per petal from frame 0 [nm OPD], petal 1 first (empty = none).");
    v.field("initial_petal_pattern", initial_petal_pattern,
            "Initial petal pattern added: none, single (petal initial_petal) or vortex (petal k: k/n x amplitude).");
    v.field("initial_petal_amplitude_nm", initial_petal_amplitude_nm, "Amplitude of initial_petal_pattern [nm OPD].");
    v.field("initial_petal", initial_petal, "Petal (1..n, petals.fits labels) of the single pattern.");
    v.field("vibration_frequency_hz", vibration_frequency_hz, "Tip-tilt vibration lines: frequency of each [Hz].");
    v.field("vibration_amplitude_mas", vibration_amplitude_mas,
            "Vibration lines: rms tilt (image motion on sky) on each driven axis [mas].");
    v.field("vibration_axis", vibration_axis, "Vibration lines: axis x, y or both (empty = both).");
    v.field("vibration_damping", vibration_damping,
            "Vibration lines: damping ratio in [0, 1) (0 = pure sine; empty = 0).");
    v.field("vibration_seed", vibration_seed, "Seed of the vibration phases and noise.");
    v.field("lwe_fits", lwe_fits, "Low-wind effect: FITS cube of OPD frames [m] played at lwe_fits_rate_hz (empty = none).");
    v.field("lwe_fits_rate_hz", lwe_fits_rate_hz, "Cadence of the lwe_fits cube [frames/s].");
    v.field("lwe_mu", lwe_mu, "Scale of the whole LWE OPD (cube and parametric model; 0 = none).");
    v.field("lwe_rms_nm", lwe_rms_nm, "LWE parametric model: rms of each petal piston [nm OPD] (0 = off).");
    v.field("lwe_tiptilt_fraction", lwe_tiptilt_fraction,
            "LWE parametric model: rms of each petal tip / tilt term over lwe_rms_nm.");
    v.field("lwe_time_constant_s", lwe_time_constant_s, "LWE parametric model: AR(1) time constant [s].");
    v.field("lwe_ramp_s", lwe_ramp_s, "LWE ramp-in from the loop closure [s] (0 = full from frame 0).");
    v.field("lwe_seed", lwe_seed, "Seed of the LWE parametric model.");
    v.field("windshake_psd", windshake_psd,
            "Wind shake: CSV of frequency_hz, psd_x[, psd_y] of the tilt angle [mas^2/Hz] (empty = none).");
    v.field("windshake_rms_mas", windshake_rms_mas, "Wind shake rescaled to this 2-D rms [mas] (0 = as the PSD).");
    v.field("windshake_seed", windshake_seed, "Seed of the wind-shake phases.");
    v.field("modal_residuals", modal_residuals, "Project the residual on the modes every frame.");
    v.field("noise_seed", noise_seed, "Seed of the loop's WFS noise.");
    v.field("n_seeds", n_seeds,
            "Atmosphere/noise seeds to validate with (run k: atmosphere.seed + k, noise_seed + k); all must pass.");
    v.section("thresholds", thresholds, "Pass/fail thresholds.");
  }
  void validate(Problems& problems, const std::string& path) const;
  /// The rules of the scenario keys (water-vapour NCPA, initial petal error, vibrations).
  void validate_scenarios(Problems& problems, const std::string& path) const;
  /// The rules of the true-system keys (mis-modulation, pupil offset, IF errors, missing
  /// segments; true_system.cpp). What needs the pupil or the sensor: sim::apply_true_system.
  void validate_true_system(Problems& problems, const std::string& path) const;
};

/// Everything the loop needs (assembled by the CLI from the configuration, the CM file and the
/// calibration directory, or by a test).
struct LoopInputs {
  geometry::PupilOptions pupil;                   ///< TRUE telescope pupil (its rotation_deg is the base angle; missing segments of the true system included).
  wfs::PyramidOptions wfs;                        ///< PWFS of the simulation (noise included).
  dm::M4Options m4;                               ///< TRUE M4 model (coupling override already applied).
  geometry::Misregistration m4_misregistration;   ///< TRUE mis-registration.
  double rotation_deg = 0.0;                      ///< Extra pupil angle of the simulation [deg].
  atmos::AtmosphereOptions atmosphere;
  bool turbulence = true;                         ///< false: no atmosphere (static aberration only).
  control::ControllerOptions controller;
  control::CcsOptions ccs;
  /// Modal CM, n_modes x n_signals (float32, signal units -> modal coefficients).
  Eigen::MatrixXf s2m;
  /// Optional initial CM of the same size, used for the first initial_cm_frames (empty = none).
  Eigen::MatrixXf s2m_initial;
  int initial_cm_frames = 0;
  int open_loop_frames = 0;
  /// Modal basis, n_act x n_modes [m of surface per unit modal coefficient].
  Eigen::MatrixXf m2c;
  /// Valid subapertures of the calibration (n_sub x n_sub); empty = those of the simulated pupil.
  wfs::BoolMap valid_subapertures;
  /// Static aberration in the common path (WFS and science) [m], n_pupil x n_pupil; empty = none.
  geometry::Map static_opd_m;
  /// NCPA: static OPD in the science path only [m], n_pupil x n_pupil; empty = none.
  geometry::Map ncpa_opd_m;
  /// Stiffness for the CCS [N/m]; empty = the true M4 model's.
  Eigen::SparseMatrix<double> stiffness_n_per_m;
  /// Project residuals on the modes (least squares on the true B = c2p_true m2c).
  bool modal_residuals = true;
  int noise_seed = 4321;
  /// Static piston per petal label (index 0 = petal 1) [m of OPD] in the common path from frame
  /// 0 (initial petal error); empty = none; at most the pupil's petals.
  std::vector<double> initial_petal_piston_m;
  /// Tip-tilt vibration lines added to the open-loop phase (vibrations.hpp); empty = none.
  std::vector<VibrationLine> vibrations;
  int vibration_seed = 2468;
  /// The true PWFS's and M4's errors (true_system.hpp); `wfs` and `m4` stay the calibration's
  /// (the PWFS keeps the nominal sensor's reference signals). Default: none.
  TrueSystemErrors true_errors;
  /// Low-wind effect in the common path (lwe.hpp); off unless lwe.enabled().
  LweInputs lwe;
  /// Wind-shake tilt from a PSD in the common path (vibrations.hpp); empty PSD = none.
  WindShakeInputs windshake;
};

/// Per-frame timings accumulated by step() [s] (profile of the frame).
struct FrameProfile {
  double atmosphere_s = 0, mirror_s = 0, wfs_s = 0, cm_s = 0, control_s = 0, ccs_s = 0, modal_s = 0,
         observers_s = 0;
  long frames = 0;
  double total_s() const { return atmosphere_s + mirror_s + wfs_s + cm_s + control_s + ccs_s + modal_s + observers_s; }
};

/// One frame as the observers see it (references valid during the call only).
struct FrameView {
  long frame = 0;                          ///< 0-based frame index.
  const geometry::Map& science_residual_m; ///< q_k on the pupil grid [m] (global piston not removed).
  const geometry::Map& wfs_residual_m;     ///< r_k [m].
  const geometry::Map& turbulence_m;       ///< phi_k [m] (open-loop phase incl. static aberration).
  const Eigen::VectorXf& modal_residual;   ///< Least-squares modal coefficients of r_k [m rms] (empty if off).
  const control::CcsFrame& ccs;            ///< What the CCS did.
  /// Statistics of q_k over the simulated pupil (piston, piston-removed variance and rms, tip-tilt).
  const metrics::ResidualStatistics& science_statistics;
  double turbulence_rms_m = 0.0;           ///< Piston-removed rms of phi_k over the pupil [m].
};
using FrameObserver = std::function<void(const FrameView&)>;

class ClosedLoop {
 public:
  /// prepare(): builds the pupils, the true c2p (float, sparse), the PWFS, the atmosphere, the
  /// controller and CCS, the modal projector and every work buffer. Throws DimensionMismatch when
  /// the CM does not fit the PWFS signals or m2c, InvalidArgument / ConfigError for bad options.
  explicit ClosedLoop(LoopInputs inputs);
  ~ClosedLoop();
  ClosedLoop(const ClosedLoop&) = delete;
  ClosedLoop& operator=(const ClosedLoop&) = delete;

  /// One frame (see the top of this file); calls every observer with the frame.
  void step();
  /// n frames.
  void run(int n_frames);
  void add_observer(FrameObserver observer) { observers_.push_back(std::move(observer)); }

  // ---- Model
  const LoopInputs& inputs() const { return in_; }
  const geometry::SquareGrid& grid() const { return grid_; }
  /// Transmission of the simulated (rotated) pupil on the grid.
  const geometry::Map& pupil() const { return pupil_map_; }
  /// Petal labels of the simulated pupil on the grid (0 outside).
  const Eigen::ArrayXXi& petal_labels() const { return petals_; }
  const Eigen::SparseMatrix<float>& c2p_true() const { return c2p_; }
  int n_modes() const { return static_cast<int>(in_.s2m.rows()); }
  int n_signals() const { return static_cast<int>(in_.s2m.cols()); }
  int n_actuators() const { return static_cast<int>(in_.m2c.rows()); }
  double frame_period_s() const { return 1.0 / in_.wfs.frame_rate_hz; }
  wfs::PyramidWfs& wfs() { return *wfs_; }

  // ---- State
  long frame() const { return frame_; }
  const control::ModalController& controller() const { return controller_; }
  const control::Ccs& ccs() const { return ccs_; }
  /// Restarts the CCS counters (e.g. after the warm-up).
  void reset_ccs_counters() noexcept { ccs_.reset_counters(); }
  /// M4 surface of the last frame [m] (n_act).
  const Eigen::VectorXf& mirror_positions() const { return x_; }
  /// Piston-removed rms over the pupil (transmission-weighted) of the last science residual and
  /// of the last open-loop phase [m].
  double last_residual_rms_m() const { return stats_.rms_m; }
  double last_turbulence_rms_m() const { return last_turb_rms_; }
  /// Statistics of the last science residual (FrameView::science_statistics).
  const metrics::ResidualStatistics& last_residual_statistics() const { return stats_; }
  /// The statistics' fixed part on the simulated pupil (weights = pupil()).
  const metrics::ResidualStatisticsModel& statistics_model() const { return stats_model_; }
  const FrameProfile& profile() const { return profile_; }
  /// The static initial-petal OPD on the grid [m] (empty when none).
  const geometry::Map& initial_petal_opd_m() const { return petal_opd_; }
  /// Low-wind effect generator (empty when off).
  const LowWindEffect& lwe() const { return lwe_; }
  /// Vibration tilt angles of the last frame [rad] (the lines and the wind shake; 0 without).
  double vibration_x_rad() const { return vib_x_; }
  double vibration_y_rad() const { return vib_y_; }

  /// Piston-removed rms of an OPD map over a transmission map (weights) [same unit as opd].
  static double weighted_rms(const geometry::Map& opd, const geometry::Map& weight);

 private:
  LoopInputs in_;
  geometry::SquareGrid grid_;
  geometry::Map pupil_map_;
  Eigen::ArrayXXi petals_;
  Eigen::SparseMatrix<float> c2p_;          // N_pix x n_act (true IFs)
  std::unique_ptr<wfs::PyramidWfs> wfs_;
  Eigen::ArrayXXd image_;                   // PWFS detector image [photons] (work buffer)
  Eigen::VectorXd signals_d_;               // PWFS signals in double (work buffer)
  metrics::ResidualStatisticsModel stats_model_;
  metrics::ResidualStatistics stats_;
  std::unique_ptr<atmos::Atmosphere> atmosphere_;
  control::ModalController controller_;
  control::Ccs ccs_;
  // Modal projection: a = Q c2p^T W r (Q = G^-1 m2c^T, G = B^T W B).
  Eigen::MatrixXf q_;
  Eigen::VectorXf w_;                       // pupil weights w / sum(w), N_pix
  // Work buffers.
  geometry::Map turb_, wfs_res_, sci_res_;
  geometry::Map petal_opd_;                 // initial petal pistons [m] (empty = none)
  geometry::Map x_map_, y_map_;             // pupil-grid coordinates [m] (vibration tilt planes)
  Vibrations vibrations_;
  LowWindEffect lwe_;
  WindShakeSeries windshake_;
  double vib_x_ = 0, vib_y_ = 0;
  std::vector<Eigen::VectorXf> shape_line_;  // applied shapes m2c a_k ... a_{k-n-1} (ring)
  int shape_head_ = 0;
  Eigen::VectorXf x_, opd_m4_, signals_, error_, applied_, zero_modes_, u_, modal_, r_f_;
  control::CcsFrame ccs_frame_;
  std::mt19937_64 rng_;
  long frame_ = 0;
  double last_turb_rms_ = 0;
  FrameProfile profile_;
  std::vector<FrameObserver> observers_;
};

/// The pupil transmission of the simulated telescope on a grid: ElPupil(pupil).rotated(rotation_deg).
geometry::Map simulated_pupil(const geometry::PupilOptions& pupil, double rotation_deg,
                              const geometry::SquareGrid& grid);

}  // namespace srtc::sim
