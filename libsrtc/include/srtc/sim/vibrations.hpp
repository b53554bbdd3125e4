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

}  // namespace srtc::sim
