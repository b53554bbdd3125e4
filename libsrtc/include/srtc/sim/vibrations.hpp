#pragma once
// Tip-tilt vibrations (telescope wind shake, resonances) of the validation loop (issue 15;
// libsrtc/doc/simulation.md, "What can differ from the calibration").
//
// Each line l gives an angle theta_l(t) [rad] of the wavefront tilt, i.e. of the image motion on
// sky, on one or both axes; the loop adds the plane OPD(x, y) = theta_x x + theta_y y [m] (x, y
// the pupil-grid coordinates [m], centred) to the open-loop phase of every frame, so the plane-fit
// tip of the validation time series (and the metrics' wavefront tip-tilt) reads theta_x exactly.
// The amplitude a_l is the rms of theta_l on each axis it drives:
//   damping zeta = 0:  theta(t) = sqrt(2) a sin(2 pi f t + phi_0), phi_0 ~ U[0, 2 pi) per axis
//                      (rms a over whole periods);
//   0 < zeta < 1:      theta'' + 2 zeta w theta' + w^2 theta = white noise (w = 2 pi f), a damped
//                      resonance driven by white noise. Sampled at dt, it is modelled by the AR(2)
//                      process with the oscillator's two poles exp((-zeta +- i sqrt(1 - zeta^2)) w dt)
//                      (the exactly sampled process is an ARMA(2,1) with the same poles: the same
//                      resonance frequency and damping; the rms is a by construction):
//                        theta_k = a1 theta_{k-1} + a2 theta_{k-2} + e_k,
//                        a1 = 2 exp(-zeta w dt) cos(w sqrt(1 - zeta^2) dt), a2 = -exp(-2 zeta w dt),
//                      with var(e) chosen so that the stationary variance is a^2:
//                        var(theta) = (1 - a2) var(e) / ((1 + a2) ((1 - a2)^2 - a1^2)),
//                      started in its stationary state (theta_0 ~ N(0, a^2), theta_1 | theta_0 with
//                      the lag-1 correlation rho_1 = a1 / (1 - a2)).
// The axes of a "both" line are independent (the 2-D jitter of such a line is sqrt(2) a).
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"

namespace srtc::sim {

enum class VibrationAxis { kX, kY, kBoth };

/// "x", "y" or "both" -> the axis; false when the text is none of them.
bool parse_vibration_axis(const std::string& text, VibrationAxis& axis);

struct VibrationLine {
  double frequency_hz = 0.0;   ///< Line (or resonance) frequency [Hz], below the Nyquist frequency of the loop.
  double amplitude_rad = 0.0;  ///< rms of the tilt angle on each axis it drives [rad].
  VibrationAxis axis = VibrationAxis::kBoth;
  double damping = 0.0;        ///< 0: pure sine; 0 < zeta < 1: damped resonance driven by white noise.
};

/// Adds one Problem per broken rule of a line (frequency > 0 and below frame_rate_hz / 2 when
/// frame_rate_hz > 0, amplitude >= 0, damping in [0, 1), all finite) under `path`.
void validate_vibration_line(Problems& problems, const std::string& path, const VibrationLine& line,
                             double frame_rate_hz);

/// The sum of the lines, frame by frame. next() is allocation-free.
class Vibrations {
 public:
  Vibrations() = default;
  /// Throws ConfigError (the lines' rules, named "vibrations[i]") for a bad line.
  Vibrations(std::vector<VibrationLine> lines, double frame_period_s, std::uint64_t seed);
  bool empty() const noexcept { return lines_.empty(); }
  const std::vector<VibrationLine>& lines() const noexcept { return lines_; }
  /// Tilt angles of the next frame (frame 0 first) [rad].
  void next(double& theta_x_rad, double& theta_y_rad);

 private:
  struct Axis {
    bool on = false;
    double phase = 0.0;           // sine: phi_0
    double prev1 = 0.0, prev2 = 0.0;  // AR(2): theta_{k-1}, theta_{k-2}
  };
  struct State {
    Axis x, y;
    double a1 = 0.0, a2 = 0.0, sigma_e = 0.0;  // AR(2) coefficients, innovation rms [rad]
  };
  double axis_value(const VibrationLine& line, State& s, Axis& a);
  std::vector<VibrationLine> lines_;
  std::vector<State> states_;
  double dt_ = 0.0;
  long k_ = 0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_;
};

// ---- Wind shake from a PSD (validation.windshake_psd).
//
// Given the one-sided PSD S_a(f) [rad^2/Hz] of the tilt angle on axis a (x, y), the series of
// n samples at dt is synthesised by the random-phase FFT method: with df = 1 / (n dt) and the
// bins f_j = j df, j = 1 .. ceil(n / 2) - 1 (the mean and, for even n, the Nyquist bin left out),
//   theta_a(k) = sum_j A_j cos(2 pi j k / n + phi_j),  A_j = sqrt(2 S_a(f_j) df),  phi_j ~ U[0, 2 pi)
// (one inverse FFT of the spectrum (A_j / 2) exp(i phi_j) and its Hermitian mirror), so its
// variance over the n samples (its period) is exactly sum_j S_a(f_j) df, the PSD's integral by
// the rectangle rule, whatever the phases, and its periodogram 2 |FFT(theta)_j / n|^2 / df is
// S_a(f_j). S_a between the given frequencies is linear, 0 outside them. Optionally both axes
// are then scaled by one factor g so that the 2-D rms sqrt(var_x + var_y) is rms_rad (the
// metrics' tt_jitter_wf reads it). The loop plays the series from frame 0 and wraps around
// (periodic, so without a jump); the axes' phases are independent.

/// Shortest wind-shake series (2^16 frames, 65.5 s at 1 kHz: bins of 0.015 Hz), so that the slow
/// part of a wind-shake PSD is resolved even in a short run (which then sees a drift).
inline constexpr int kWindShakeMinSamples = 65536;

/// A tilt PSD per axis [rad^2/Hz] on increasing frequencies [Hz].
struct WindShakePsd {
  std::vector<double> frequency_hz;
  std::vector<double> psd_x_rad2_per_hz;
  std::vector<double> psd_y_rad2_per_hz;
  bool empty() const noexcept { return frequency_hz.empty(); }
};

/// What the loop needs to synthesise a wind shake (LoopInputs::windshake).
struct WindShakeInputs {
  WindShakePsd psd;                 ///< Empty = no wind shake.
  double rms_rad = 0.0;             ///< 2-D rms to rescale to [rad]; 0 = as the PSD gives.
  int n_samples = 0;                ///< Series length (at least the frames run; longer resolves lower frequencies).
  std::uint64_t seed = 9753;        ///< Seed of the phases (run k of n_seeds: + k).
};

/// Adds one Problem per broken rule under `path` (frequencies finite, >= 0 and strictly
/// increasing, at least 2; PSDs of the same length, finite and >= 0).
void validate_windshake_psd(Problems& problems, const std::string& path, const WindShakePsd& psd);

/// S(f) by linear interpolation between the given points, 0 outside [f_0, f_last].
double psd_at(const std::vector<double>& frequency_hz, const std::vector<double>& psd, double f_hz);

/// One axis of the random-phase synthesis above (n >= 2, dt > 0).
std::vector<double> synthesize_from_psd(const std::vector<double>& frequency_hz, const std::vector<double>& psd,
                                        int n_samples, double frame_period_s, std::mt19937_64& rng);

struct WindShakeSeries {
  std::vector<double> x_rad, y_rad;
};

/// Both axes (x first from the one generator seeded `seed`), then the rescaling to rms_rad when
/// it is > 0. ConfigError naming validation.windshake_psd for a bad PSD or one with no power
/// in the resolved bins when a rescaling is asked.
WindShakeSeries synthesize_windshake(const WindShakeInputs& inputs, double frame_period_s);

}  // namespace srtc::sim
