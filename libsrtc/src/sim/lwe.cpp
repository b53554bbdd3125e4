#include "srtc/sim/lwe.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/units.hpp"
#include "srtc/sim/scenarios.hpp"

namespace srtc::sim {
namespace {

/// One axis of resample_bilinear: the lower neighbour and the weight of the upper one for
/// destination pixel i of n, source size m >= 2.
void bilinear_axis(int i, int n, int m, int& lower, double& t) {
  const double s = (static_cast<double>(i) + 0.5) * static_cast<double>(m) / static_cast<double>(n) - 0.5;
  lower = std::clamp(static_cast<int>(std::floor(s)), 0, m - 2);
  t = s - static_cast<double>(lower);
}

}  // namespace

double ar1_coefficient(double frame_period_s, double time_constant_s) {
  return std::exp(-frame_period_s / time_constant_s);
}

GaussMarkov::GaussMarkov(int n, double sigma, double rho, std::uint64_t seed) : sigma_(sigma), rho_(rho), rng_(seed) {
  if (n < 0 || !std::isfinite(sigma) || !(sigma >= 0) || !std::isfinite(rho) || !(rho >= 0 && rho < 1))
    throw InvalidArgument("Gauss-Markov processes: n " + std::to_string(n) + ", sigma " + value_text(sigma) + ", rho " +
                          value_text(rho) + " (expected n >= 0, sigma >= 0, 0 <= rho < 1)");
  a_.resize(n);
  for (int i = 0; i < n; ++i) a_[i] = sigma_ * normal_(rng_);  // stationary start
}

void GaussMarkov::next() noexcept {
  const double innovation = std::sqrt(1.0 - rho_ * rho_) * sigma_;
  for (Eigen::Index i = 0; i < a_.size(); ++i) a_[i] = rho_ * a_[i] + innovation * normal_(rng_);
}

geometry::Map resample_bilinear(const Eigen::ArrayXXd& src, int n) {
  const int rows = static_cast<int>(src.rows()), cols = static_cast<int>(src.cols());
  if (rows < 1 || cols < 1 || n < 1)
    throw InvalidArgument(expected_got("bilinear resampling", "a non-empty source and n >= 1",
                                       std::to_string(rows) + " x " + std::to_string(cols) + " to " + std::to_string(n)));
  geometry::Map out(n, n);
  for (int ix = 0; ix < n; ++ix) {
    int x0 = 0;
    double tx = 0.0;
    if (cols == n) x0 = ix;
    else if (cols >= 2) bilinear_axis(ix, n, cols, x0, tx);
    const int x1 = std::min(x0 + 1, cols - 1);  // tx = 0 where x0 is the last column (a source of the grid's width)
    for (int iy = 0; iy < n; ++iy) {
      int y0 = 0;
      double ty = 0.0;
      if (rows == n) y0 = iy;
      else if (rows >= 2) bilinear_axis(iy, n, rows, y0, ty);
      const int y1 = std::min(y0 + 1, rows - 1);
      if (tx == 0.0 && ty == 0.0) {
        out(iy, ix) = src(y0, x0);  // copies exactly (a source of the grid's size)
        continue;
      }
      out(iy, ix) = (1.0 - ty) * ((1.0 - tx) * src(y0, x0) + tx * src(y0, x1)) +
                    ty * ((1.0 - tx) * src(y1, x0) + tx * src(y1, x1));
    }
  }
  return out;
}

long lwe_cube_frame(long k, double cube_rate_hz, double frame_rate_hz, long n_frames_in_cube) {
  if (n_frames_in_cube <= 0) return 0;
  const double i = std::floor(static_cast<double>(k) * cube_rate_hz / frame_rate_hz);
  const long n = n_frames_in_cube;
  return (static_cast<long>(i) % n + n) % n;
}

double lwe_ramp(long k, double frame_period_s, double ramp_s, long closure_frame) {
  if (!(ramp_s > 0)) return 1.0;
  return std::clamp(static_cast<double>(k - closure_frame) * frame_period_s / ramp_s, 0.0, 1.0);
}

LowWindEffect::LowWindEffect(const LweInputs& inputs, const geometry::SquareGrid& grid, const geometry::Map& pupil,
                             const Eigen::ArrayXXi& petals, double frame_period_s, long closure_frame)
    : in_(inputs), dt_(frame_period_s), closure_(closure_frame) {
  Problems p;
  if (!(frame_period_s > 0)) p.add("frame_period_s", value_text(frame_period_s), "must be > 0");
  if (!std::isfinite(in_.mu)) p.add("validation.lwe_mu", value_text(in_.mu), "must be finite");
  if (!in_.cube_m.empty() && !(in_.cube_rate_hz > 0 && std::isfinite(in_.cube_rate_hz)))
    p.add("validation.lwe_fits_rate_hz", value_text(in_.cube_rate_hz), "must be a finite rate > 0 [Hz] with a cube");
  for (std::size_t i = 0; i < in_.cube_m.size(); ++i)
    if (in_.cube_m[i].rows() != grid.n || in_.cube_m[i].cols() != grid.n) {
      p.add("validation.lwe_fits[" + std::to_string(i) + "]",
            std::to_string(in_.cube_m[i].rows()) + " x " + std::to_string(in_.cube_m[i].cols()),
            "must be on the pupil grid, " + std::to_string(grid.n) + " x " + std::to_string(grid.n) + " (resample_bilinear)");
      break;
    }
  if (in_.rms_m > 0 &&
      !(std::isfinite(in_.rms_m) && in_.tiptilt_fraction >= 0 && std::isfinite(in_.tiptilt_fraction) &&
        in_.time_constant_s > 0 && std::isfinite(in_.time_constant_s)))
    p.add("validation.lwe_rms_nm", value_text(in_.rms_m) + " m, tip-tilt fraction " + value_text(in_.tiptilt_fraction) +
                                        ", time constant " + value_text(in_.time_constant_s) + " s",
          "rms and fraction must be finite and >= 0, the time constant > 0");
  if (pupil.rows() != grid.n || pupil.cols() != grid.n || petals.rows() != grid.n || petals.cols() != grid.n)
    p.add("LWE pupil", std::to_string(pupil.rows()) + " x " + std::to_string(pupil.cols()), "must be on the pupil grid");
  p.throw_if_any("low-wind effect");
  enabled_ = in_.enabled();
  if (!enabled_) return;
  frame_rate_hz_ = 1.0 / dt_;
  if (!(in_.rms_m > 0)) return;

  // The petals' axes and their plane bases (see the top of the header).
  n_petals_ = petals.maxCoeff();
  const auto np = static_cast<std::size_t>(std::max(n_petals_, 0));
  std::vector<double> sw(np, 0.0), sx(np, 0.0), sy(np, 0.0);
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const int l = petals(iy, ix);
      if (l <= 0) continue;
      const double w = pupil(iy, ix);
      sw[l - 1] += w;
      sx[l - 1] += w * grid.x_m(ix);
      sy[l - 1] += w * grid.y_m(iy);
    }
  axis_rad_.assign(np, 0.0);
  for (std::size_t q = 0; q < np; ++q) axis_rad_[q] = sw[q] > 0 ? std::atan2(sy[q], sx[q]) : 0.0;
  std::vector<double> su(np, 0.0), sv(np, 0.0), suu(np, 0.0), svv(np, 0.0);
  const auto uv = [&](int q, int ix, int iy, double& u, double& v) {
    const double c = std::cos(axis_rad_[static_cast<std::size_t>(q)]), s = std::sin(axis_rad_[static_cast<std::size_t>(q)]);
    u = grid.x_m(ix) * c + grid.y_m(iy) * s;
    v = -grid.x_m(ix) * s + grid.y_m(iy) * c;
  };
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const int l = petals(iy, ix);
      if (l <= 0) continue;
      double u = 0, v = 0;
      uv(l - 1, ix, iy, u, v);
      const double w = pupil(iy, ix);
      su[l - 1] += w * u;
      sv[l - 1] += w * v;
      pix_.push_back(static_cast<Eigen::Index>(ix) * grid.n + iy);
      pix_petal_.push_back(l - 1);
    }
  for (std::size_t q = 0; q < np; ++q)
    if (sw[q] > 0) su[q] /= sw[q], sv[q] /= sw[q];
  bu_.resize(static_cast<Eigen::Index>(pix_.size()));
  bv_.resize(bu_.size());
  for (std::size_t k = 0; k < pix_.size(); ++k) {
    const int ix = static_cast<int>(pix_[k] / grid.n), iy = static_cast<int>(pix_[k] % grid.n);
    const int q = pix_petal_[k];
    double u = 0, v = 0;
    uv(q, ix, iy, u, v);
    bu_[static_cast<Eigen::Index>(k)] = u - su[static_cast<std::size_t>(q)];
    bv_[static_cast<Eigen::Index>(k)] = v - sv[static_cast<std::size_t>(q)];
    const double w = pupil(pix_[k]);
    suu[static_cast<std::size_t>(q)] += w * bu_[static_cast<Eigen::Index>(k)] * bu_[static_cast<Eigen::Index>(k)];
    svv[static_cast<std::size_t>(q)] += w * bv_[static_cast<Eigen::Index>(k)] * bv_[static_cast<Eigen::Index>(k)];
  }
  for (std::size_t k = 0; k < pix_.size(); ++k) {
    const auto q = static_cast<std::size_t>(pix_petal_[k]);
    const double nu = std::sqrt(suu[q] / sw[q]), nv = std::sqrt(svv[q] / sw[q]);
    bu_[static_cast<Eigen::Index>(k)] = nu > 0 ? bu_[static_cast<Eigen::Index>(k)] / nu : 0.0;
    bv_[static_cast<Eigen::Index>(k)] = nv > 0 ? bv_[static_cast<Eigen::Index>(k)] / nv : 0.0;
  }
  // Unit-rms processes, scaled per coefficient kind in add_next.
  processes_ = GaussMarkov(3 * n_petals_, 1.0, ar1_coefficient(dt_, in_.time_constant_s), in_.seed);
  last_ = Eigen::VectorXd::Zero(3 * n_petals_);
}

void LowWindEffect::parametric_map(const Eigen::VectorXd& piston, const Eigen::VectorXd& tip, const Eigen::VectorXd& tilt,
                                   geometry::Map& out) const {
  for (std::size_t k = 0; k < pix_.size(); ++k) {
    const Eigen::Index q = pix_petal_[k];
    out(pix_[k]) = plane_at(k, piston[q], tip[q], tilt[q]);
  }
}

Eigen::VectorXd LowWindEffect::piston_m() const { return last_.size() ? last_.head(n_petals_) : Eigen::VectorXd(); }
Eigen::VectorXd LowWindEffect::tip_m() const { return last_.size() ? last_.segment(n_petals_, n_petals_) : Eigen::VectorXd(); }
Eigen::VectorXd LowWindEffect::tilt_m() const { return last_.size() ? last_.tail(n_petals_) : Eigen::VectorXd(); }

void LowWindEffect::add_next(geometry::Map& opd) noexcept {
  if (!enabled_) return;
  const double g = in_.mu * lwe_ramp(k_, dt_, in_.ramp_s, closure_);
  if (!in_.cube_m.empty()) {
    const long i = lwe_cube_frame(k_, in_.cube_rate_hz, frame_rate_hz_, static_cast<long>(in_.cube_m.size()));
    opd += g * in_.cube_m[static_cast<std::size_t>(i)];
  }
  if (in_.rms_m > 0) {
    if (k_ > 0) processes_.next();
    const Eigen::VectorXd& a = processes_.value();
    const double s_tt = in_.tiptilt_fraction * in_.rms_m;
    for (int q = 0; q < n_petals_; ++q) {
      last_[q] = in_.rms_m * a[q];
      last_[n_petals_ + q] = s_tt * a[n_petals_ + q];
      last_[2 * n_petals_ + q] = s_tt * a[2 * n_petals_ + q];
    }
    for (std::size_t k = 0; k < pix_.size(); ++k) {
      const int q = pix_petal_[k];
      opd(pix_[k]) += g * plane_at(k, last_[q], last_[n_petals_ + q], last_[2 * n_petals_ + q]);
    }
  }
  ++k_;
}

void apply_lwe_and_windshake(const SimOptions& o, LoopInputs& in) {
  constexpr double kMPerNm = 1e-9;
  in.lwe.cube_rate_hz = o.lwe_fits_rate_hz;
  in.lwe.mu = o.lwe_mu;
  in.lwe.rms_m = o.lwe_rms_nm * kMPerNm;
  in.lwe.tiptilt_fraction = o.lwe_tiptilt_fraction;
  in.lwe.time_constant_s = o.lwe_time_constant_s;
  in.lwe.ramp_s = o.lwe_ramp_s;
  in.lwe.seed = static_cast<std::uint64_t>(o.lwe_seed);
  in.windshake.rms_rad = o.windshake_rms_mas / units::kRadToMas;
  in.windshake.n_samples = std::max(o.n_frames, kWindShakeMinSamples);
  in.windshake.seed = static_cast<std::uint64_t>(o.windshake_seed);
}

}  // namespace srtc::sim
