#include "srtc/sim/vibrations.hpp"

#include <algorithm>
#include <cmath>

#include "srtc/core/units.hpp"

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

}  // namespace srtc::sim
