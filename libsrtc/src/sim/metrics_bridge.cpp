// Streaming metrics of a validation run. Definitions (AOSAT's, libsrtc/doc/simulation.md):
//  - PSF: E = w exp(i 2 pi q / lambda) zero-padded to N x N (pupil centred), I = |FFT(E)|^2;
//    long exposure = mean of I; strehl_peak = max(long exposure) / max(perfect PSF), the perfect
//    PSF being |FFT(w)|^2 on the same grid (peak (sum w)^2 at zero frequency).
//  - strehl_wavefront = mean over frames of exp(-(2 pi sigma / lambda)^2); wavefront_rms_nm =
//    mean over frames of sigma (transmission-weighted, global piston removed).
//  - tt jitter from the wavefront: plane fit t = (t_x, t_y) per frame (angle, mas); jitter =
//    sqrt(mean |t - <t>|^2), q90 = 90 % quantile of |t - <t>|. From the PSF: the same statistics
//    of the short-exposure PSF centroid (lambda / (N pixel) per pixel).
//  - fragments: 4-connected components of the pupil (transmission >= 0.5), per frame a weighted
//    plane fit on the fragment with coordinates about its centroid; piston = value at the centroid
//    minus the global mean; mean and standard deviation over time.
#include "sim/metrics_bridge.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <vector>

#include "srtc/core/units.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/linalg/fft.hpp"

namespace srtc::sim {
namespace {
constexpr double kMasPerRad = 180.0 / units::kPi * 3600.0 * 1e3;
constexpr double kNmPerM = 1e9;
/// Quantile of the tip-tilt excursion reported with the rms (AOSAT: 90 %).
constexpr double kTtQuantile = 0.9;
/// Pupil pixels with at least this transmission belong to a fragment.
constexpr double kFragmentTransmission = 0.5;

struct Plane {
  Eigen::Matrix3d inverse;
  double cx = 0, cy = 0;
};

struct Stats {
  double sum = 0, sum2 = 0;
  long n = 0;
  void add(double v) {
    sum += v;
    sum2 += v * v;
    ++n;
  }
  double mean() const { return n ? sum / n : 0.0; }
  double std() const { return n ? std::sqrt(std::max(0.0, sum2 / n - mean() * mean())) : 0.0; }
};

std::pair<double, double> jitter(const std::vector<double>& x, const std::vector<double>& y) {
  if (x.empty()) return {0.0, 0.0};
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < x.size(); ++i) mx += x[i], my += y[i];
  mx /= x.size(), my /= y.size();
  std::vector<double> d(x.size());
  double s2 = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    d[i] = std::hypot(x[i] - mx, y[i] - my);
    s2 += d[i] * d[i];
  }
  std::sort(d.begin(), d.end());
  const std::size_t k = std::min(d.size() - 1, static_cast<std::size_t>(std::ceil(kTtQuantile * d.size())) - 1);
  return {std::sqrt(s2 / d.size()), d[k]};
}

}  // namespace

struct MetricsBridge::Impl {
  geometry::SquareGrid grid;
  geometry::Map w;
  double sw = 0, wavelength_m = 0;
  int n_psf = 0, offset = 0;
  std::unique_ptr<linalg::Fft2f> fft;
  std::complex<float>* field = nullptr;
  Eigen::ArrayXXd long_exposure, xs, ys;
  Eigen::ArrayXXi labels;
  int n_fragments = 0;
  std::vector<Plane> planes;
  std::vector<Eigen::Vector3d> rhs;
  std::vector<Stats> piston, tip, tilt;
  std::vector<int> fragment_pixels;
  Plane global;
  std::vector<double> tt_x, tt_y, psf_x, psf_y;
  double strehl_sum = 0, rms_sum = 0;
  long frames = 0;

  ~Impl() { linalg::Fft2f::release(field); }

  Plane plane_for(const Eigen::ArrayXXd& weight) const {
    Plane p;
    const double s = weight.sum();
    p.cx = (weight * xs).sum() / s;
    p.cy = (weight * ys).sum() / s;
    const Eigen::ArrayXXd dx = xs - p.cx, dy = ys - p.cy;
    Eigen::Matrix3d m;
    m << s, (weight * dx).sum(), (weight * dy).sum(), (weight * dx).sum(), (weight * dx * dx).sum(),
        (weight * dx * dy).sum(), (weight * dy).sum(), (weight * dx * dy).sum(), (weight * dy * dy).sum();
    p.inverse = m.inverse();
    return p;
  }
};

MetricsBridge::MetricsBridge(const ClosedLoop& loop, const SimOptions& options) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.grid = loop.grid();
  m.w = loop.pupil();
  m.sw = m.w.sum();
  m.wavelength_m = options.science_wavelength_m;
  const int n = m.grid.n;
  m.n_psf = options.psf_size > 0 ? options.psf_size : 2 * n + (2 * n) % 2;
  m.n_psf = std::max(m.n_psf, n + n % 2);
  m.offset = (m.n_psf - n) / 2;
  m.fft = std::make_unique<linalg::Fft2f>(m.n_psf, 1, linalg::FftDirection::kForward, linalg::FftPlanning::kEstimate, 1);
  m.field = linalg::Fft2f::allocate(static_cast<std::size_t>(m.n_psf) * m.n_psf);
  m.long_exposure = Eigen::ArrayXXd::Zero(m.n_psf, m.n_psf);
  m.xs.resize(n, n);
  m.ys.resize(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) m.xs(iy, ix) = m.grid.x_m(ix), m.ys(iy, ix) = m.grid.y_m(iy);
  m.global = m.plane_for(m.w);
  m.labels = geometry::label_fragments(m.w >= kFragmentTransmission, m.n_fragments);
  for (int f = 1; f <= m.n_fragments; ++f) {
    const Eigen::ArrayXXd wf = m.w * (m.labels == f).cast<double>();
    m.planes.push_back(m.plane_for(wf));
    m.fragment_pixels.push_back(static_cast<int>((m.labels == f).count()));
  }
  m.rhs.assign(m.n_fragments, Eigen::Vector3d::Zero());
  m.piston.assign(m.n_fragments, {});
  m.tip.assign(m.n_fragments, {});
  m.tilt.assign(m.n_fragments, {});
  const int measured = options.n_frames - options.warmup_frames;
  for (auto* v : {&m.tt_x, &m.tt_y, &m.psf_x, &m.psf_y}) v->reserve(measured);
}

MetricsBridge::~MetricsBridge() = default;

void MetricsBridge::add(const geometry::Map& q) {
  Impl& m = *impl_;
  const int n = m.grid.n;
  const double mean = (m.w * q).sum() / m.sw;
  const double var = std::max(0.0, (m.w * (q - mean).square()).sum() / m.sw);
  const double k = 2.0 * units::kPi / m.wavelength_m;
  m.strehl_sum += std::exp(-k * k * var);
  m.rms_sum += std::sqrt(var);

  // Global plane (tip-tilt from the wavefront).
  {
    const Eigen::ArrayXXd dx = m.xs - m.global.cx, dy = m.ys - m.global.cy;
    const Eigen::Vector3d b((m.w * q).sum(), (m.w * dx * q).sum(), (m.w * dy * q).sum());
    const Eigen::Vector3d c = m.global.inverse * b;
    m.tt_x.push_back(c[1] * kMasPerRad);
    m.tt_y.push_back(c[2] * kMasPerRad);
  }
  // Fragments.
  for (auto& r : m.rhs) r.setZero();
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      const int f = m.labels(iy, ix);
      if (f == 0) continue;
      const Plane& p = m.planes[f - 1];
      const double wq = m.w(iy, ix) * q(iy, ix);
      m.rhs[f - 1] += Eigen::Vector3d(wq, wq * (m.xs(iy, ix) - p.cx), wq * (m.ys(iy, ix) - p.cy));
    }
  for (int f = 0; f < m.n_fragments; ++f) {
    const Eigen::Vector3d c = m.planes[f].inverse * m.rhs[f];
    m.piston[f].add((c[0] - mean) * kNmPerM);
    m.tip[f].add(c[1] * kMasPerRad);
    m.tilt[f].add(c[2] * kMasPerRad);
  }
  // Short-exposure PSF, centroid, long exposure.
  const int N = m.n_psf;
  std::fill(m.field, m.field + static_cast<std::size_t>(N) * N, std::complex<float>(0, 0));
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy)
      if (m.w(iy, ix) > 0)
        m.field[(m.offset + iy) + static_cast<std::size_t>(N) * (m.offset + ix)] =
            std::complex<float>(std::polar(m.w(iy, ix), k * (q(iy, ix) - mean)));
  m.fft->execute(m.field);
  double sx = 0, sy = 0, s = 0;
  for (int ix = 0; ix < N; ++ix)
    for (int iy = 0; iy < N; ++iy) {
      const double v = std::norm(m.field[iy + static_cast<std::size_t>(N) * ix]);
      const int cx = (ix + N / 2) % N, cy = (iy + N / 2) % N;  // fftshift: zero frequency at N/2
      m.long_exposure(cy, cx) += v;
      sx += v * (cx - N / 2), sy += v * (cy - N / 2), s += v;
    }
  const double pixel_mas = m.wavelength_m / (N * m.grid.pixel_m) * kMasPerRad;
  m.psf_x.push_back(sx / s * pixel_mas);
  m.psf_y.push_back(sy / s * pixel_mas);
  ++m.frames;
}

void MetricsBridge::finish(ValidationResult& r) {
  Impl& m = *impl_;
  if (m.frames == 0) return;
  const double perfect_peak = m.sw * m.sw;
  r.long_exposure_psf = m.long_exposure / (m.frames * perfect_peak);
  r.strehl_peak = r.long_exposure_psf.maxCoeff();
  r.psf_pixel_mas = m.wavelength_m / (m.n_psf * m.grid.pixel_m) * kMasPerRad;
  r.strehl_wavefront = m.strehl_sum / m.frames;
  r.wavefront_rms_nm = m.rms_sum / m.frames * kNmPerM;
  std::tie(r.tt_jitter_wf_mas, r.tt_q90_wf_mas) = jitter(m.tt_x, m.tt_y);
  std::tie(r.tt_jitter_psf_mas, r.tt_q90_psf_mas) = jitter(m.psf_x, m.psf_y);
  r.fragments.clear();
  for (int f = 0; f < m.n_fragments; ++f) {
    FragmentSummary s;
    s.piston_mean_nm = m.piston[f].mean();
    s.piston_rms_nm = m.piston[f].std();
    s.tip_mean_mas = m.tip[f].mean();
    s.tip_rms_mas = m.tip[f].std();
    s.tilt_mean_mas = m.tilt[f].mean();
    s.tilt_rms_mas = m.tilt[f].std();
    s.n_pixels = m.fragment_pixels[f];
    r.fragments.push_back(s);
  }
}

}  // namespace srtc::sim
