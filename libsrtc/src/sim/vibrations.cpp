#include "srtc/sim/vibrations.hpp"

#include <algorithm>
#include <cmath>
#include <complex>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/fft.hpp"

namespace srtc::sim {

bool parse_vibration_axis(const std::string& text, VibrationAxis& axis) {
  if (text == "x") return axis = VibrationAxis::kX, true;
  if (text == "y") return axis = VibrationAxis::kY, true;
  if (text == "both") return axis = VibrationAxis::kBoth, true;
  return false;
}

void validate_vibration_line(Problems& problems, const std::string& path, const VibrationLine& line,
                             double frame_rate_hz) {
  if (!std::isfinite(line.frequency_hz) || !(line.frequency_hz > 0))
    problems.add(join_path(path, "frequency_hz"), value_text(line.frequency_hz), "must be a finite number > 0 [Hz]");
  else if (frame_rate_hz > 0 && !(line.frequency_hz < 0.5 * frame_rate_hz))
    problems.add(join_path(path, "frequency_hz"), value_text(line.frequency_hz),
                 "must be below the loop's Nyquist frequency wfs.frame_rate_hz / 2 = " + value_text(0.5 * frame_rate_hz) +
                     " Hz");
  if (!std::isfinite(line.amplitude_rad) || !(line.amplitude_rad >= 0))
    problems.add(join_path(path, "amplitude"), value_text(line.amplitude_rad), "must be a finite number >= 0");
  if (!std::isfinite(line.damping) || !(line.damping >= 0 && line.damping < 1))
    problems.add(join_path(path, "damping"), value_text(line.damping),
                 "must be in [0, 1) (0 = pure sine, else the damping ratio of the resonance)");
}

Vibrations::Vibrations(std::vector<VibrationLine> lines, double frame_period_s, std::uint64_t seed)
    : lines_(std::move(lines)), dt_(frame_period_s), rng_(seed) {
  Problems p;
  if (!(frame_period_s > 0)) p.add("frame_period_s", value_text(frame_period_s), "must be > 0");
  for (std::size_t i = 0; i < lines_.size(); ++i)
    validate_vibration_line(p, "vibrations[" + std::to_string(i) + "]", lines_[i],
                            frame_period_s > 0 ? 1.0 / frame_period_s : 0.0);
  p.throw_if_any("vibration lines");
  std::uniform_real_distribution<double> uniform(0.0, 2.0 * units::kPi);
  states_.resize(lines_.size());
  for (std::size_t i = 0; i < lines_.size(); ++i) {
    const VibrationLine& l = lines_[i];
    State& s = states_[i];
    s.x.on = l.axis != VibrationAxis::kY;
    s.y.on = l.axis != VibrationAxis::kX;
    if (l.damping == 0.0) {
      s.x.phase = uniform(rng_);
      s.y.phase = uniform(rng_);
      continue;
    }
    const double w = 2.0 * units::kPi * l.frequency_hz, z = l.damping;
    const double r = std::exp(-z * w * dt_);
    s.a1 = 2.0 * r * std::cos(w * std::sqrt(1.0 - z * z) * dt_);
    s.a2 = -r * r;
    const double v = l.amplitude_rad * l.amplitude_rad;
    const double gain = (1.0 - s.a2) / ((1.0 + s.a2) * ((1.0 - s.a2) * (1.0 - s.a2) - s.a1 * s.a1));
    s.sigma_e = std::sqrt(v / gain);
    // Stationary start: (theta_{-2}, theta_{-1}) from the joint stationary law.
    const double rho1 = s.a1 / (1.0 - s.a2);
    for (Axis* a : {&s.x, &s.y}) {
      a->prev2 = l.amplitude_rad * normal_(rng_);
      a->prev1 = rho1 * a->prev2 + l.amplitude_rad * std::sqrt(std::max(0.0, 1.0 - rho1 * rho1)) * normal_(rng_);
    }
  }
}

double Vibrations::axis_value(const VibrationLine& line, State& s, Axis& a) {
  if (line.damping == 0.0)
    return std::sqrt(2.0) * line.amplitude_rad *
           std::sin(2.0 * units::kPi * line.frequency_hz * static_cast<double>(k_) * dt_ + a.phase);
  const double v = s.a1 * a.prev1 + s.a2 * a.prev2 + s.sigma_e * normal_(rng_);
  a.prev2 = a.prev1;
  a.prev1 = v;
  return v;
}

void Vibrations::next(double& theta_x_rad, double& theta_y_rad) {
  theta_x_rad = 0.0;
  theta_y_rad = 0.0;
  for (std::size_t i = 0; i < lines_.size(); ++i) {
    State& s = states_[i];
    // Both axes of a damped line advance every frame (independent noise), whichever is used.
    const double x = axis_value(lines_[i], s, s.x), y = axis_value(lines_[i], s, s.y);
    if (s.x.on) theta_x_rad += x;
    if (s.y.on) theta_y_rad += y;
  }
  ++k_;
}

void validate_windshake_psd(Problems& problems, const std::string& path, const WindShakePsd& psd) {
  const std::size_t n = psd.frequency_hz.size();
  if (n < 2) problems.add(join_path(path, "frequency_hz"), std::to_string(n) + " points", "must hold at least 2 frequencies");
  for (std::size_t i = 0; i < n; ++i) {
    const double f = psd.frequency_hz[i];
    if (!std::isfinite(f) || !(f >= 0) || (i > 0 && !(f > psd.frequency_hz[i - 1]))) {
      problems.add(join_path(path, "frequency_hz") + "[" + std::to_string(i) + "]", value_text(f),
                   "must be finite, >= 0 and strictly increasing [Hz]");
      break;
    }
  }
  const auto check = [&](const char* key, const std::vector<double>& v) {
    if (v.size() != n)
      problems.add(join_path(path, key), std::to_string(v.size()) + " values",
                   "must have one value per frequency (" + std::to_string(n) + ")");
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i]) || !(v[i] >= 0)) {
        problems.add(join_path(path, key) + "[" + std::to_string(i) + "]", value_text(v[i]), "must be finite and >= 0");
        break;
      }
  };
  check("psd_x", psd.psd_x_rad2_per_hz);
  check("psd_y", psd.psd_y_rad2_per_hz);
}

double psd_at(const std::vector<double>& f, const std::vector<double>& psd, double f_hz) {
  if (f.empty() || f_hz < f.front() || f_hz > f.back()) return 0.0;
  const auto hi = std::lower_bound(f.begin(), f.end(), f_hz);
  const std::size_t j = static_cast<std::size_t>(hi - f.begin());
  if (f[j] == f_hz) return psd[j];
  const double t = (f_hz - f[j - 1]) / (f[j] - f[j - 1]);
  return (1.0 - t) * psd[j - 1] + t * psd[j];
}

std::vector<double> synthesize_from_psd(const std::vector<double>& frequency_hz, const std::vector<double>& psd,
                                        int n_samples, double frame_period_s, std::mt19937_64& rng) {
  if (n_samples < 2 || !(frame_period_s > 0))
    throw InvalidArgument("PSD synthesis: " + std::to_string(n_samples) + " samples at " + value_text(frame_period_s) +
                          " s (expected >= 2 samples and a period > 0)");
  const std::size_t n = static_cast<std::size_t>(n_samples);
  const double df = 1.0 / (static_cast<double>(n) * frame_period_s);
  std::uniform_real_distribution<double> uniform(0.0, 2.0 * units::kPi);
  std::vector<std::complex<double>> spectrum(n, {0.0, 0.0});
  for (std::size_t j = 1; 2 * j < n; ++j) {  // j < n / 2: no mean, no Nyquist bin
    const double a = std::sqrt(2.0 * psd_at(frequency_hz, psd, static_cast<double>(j) * df) * df);
    const std::complex<double> c = std::polar(0.5 * a, uniform(rng));
    spectrum[j] = c;
    spectrum[n - j] = std::conj(c);
  }
  linalg::fft1d(spectrum, linalg::FftDirection::kBackward);  // sum_j c_j exp(+2 pi i j k / n)
  std::vector<double> out(n);
  for (std::size_t k = 0; k < n; ++k) out[k] = spectrum[k].real();
  return out;
}

WindShakeSeries synthesize_windshake(const WindShakeInputs& in, double frame_period_s) {
  Problems p;
  validate_windshake_psd(p, "validation.windshake_psd", in.psd);
  if (!std::isfinite(in.rms_rad) || !(in.rms_rad >= 0))
    p.add("validation.windshake_rms_mas", value_text(in.rms_rad * units::kRadToMas), "must be finite and >= 0");
  p.throw_if_any("wind shake");
  std::mt19937_64 rng(in.seed);
  WindShakeSeries s;
  s.x_rad = synthesize_from_psd(in.psd.frequency_hz, in.psd.psd_x_rad2_per_hz, in.n_samples, frame_period_s, rng);
  s.y_rad = synthesize_from_psd(in.psd.frequency_hz, in.psd.psd_y_rad2_per_hz, in.n_samples, frame_period_s, rng);
  if (in.rms_rad > 0) {
    double v = 0.0;
    for (std::size_t k = 0; k < s.x_rad.size(); ++k) v += s.x_rad[k] * s.x_rad[k] + s.y_rad[k] * s.y_rad[k];
    v /= static_cast<double>(s.x_rad.size());
    if (!(v > 0))
      throw ConfigError(expected_got("validation.windshake_psd", "power in the bins the run resolves",
                                     "none (a PSD of 0, or only below 1 / (n dt) or above the Nyquist frequency)",
                                     "validation.windshake_rms_mas cannot rescale a series of 0"));
    const double g = in.rms_rad / std::sqrt(v);
    for (double& x : s.x_rad) x *= g;
    for (double& y : s.y_rad) y *= g;
  }
  return s;
}

}  // namespace srtc::sim
