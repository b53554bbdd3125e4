// Streaming AOSAT metrics; definitions in libsrtc/doc/metrics.md.
#include "srtc/metrics/metrics_accumulator.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <array>
#include <exception>
#include <limits>
#include <mutex>
#include <string>
#include <thread>
#include <utility>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/fragments.hpp"
#include "srtc/linalg/fft.hpp"
#include "srtc/metrics/zernike.hpp"
#include "welford.hpp"

namespace srtc::metrics {
namespace {
constexpr double kNmPerM = 1e9;

using detail::Welford;

/// sqrt(mean |t - <t>|^2) and the nearest-rank quantile q of |t - <t>|.
std::pair<double, double> jitter(const std::vector<double>& x, const std::vector<double>& y, double q) {
  if (x.empty()) return {0.0, 0.0};
  const double n = static_cast<double>(x.size());
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < x.size(); ++i) mx += x[i], my += y[i];
  mx /= n, my /= n;
  std::vector<double> d(x.size());
  double s2 = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    d[i] = std::hypot(x[i] - mx, y[i] - my);
    s2 += d[i] * d[i];
  }
  std::sort(d.begin(), d.end());
  const auto k = static_cast<std::size_t>(std::max(1.0, std::ceil(q * n))) - 1;
  return {std::sqrt(s2 / n), d[std::min(k, d.size() - 1)]};
}

// Weighted least-squares plane q ~ c + tx (x - cx) + ty (y - cy) over a pixel set.
struct PlaneFit {
  std::vector<Eigen::Index> pix;
  std::vector<double> w, x, y;  // weights and coordinates about the centroid [m]
  Eigen::Matrix3d inverse = Eigen::Matrix3d::Zero();
  double cx = 0, cy = 0;
  void prepare() {
    Eigen::Matrix3d n = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < pix.size(); ++i) {
      const Eigen::Vector3d a(1.0, x[i], y[i]);
      n += w[i] * a * a.transpose();
    }
    // A fragment one pixel wide cannot define a plane along that axis: the pseudo-inverse
    // gives the minimum-norm slope (0) there.
    inverse = n.completeOrthogonalDecomposition().pseudoInverse();
  }
  Eigen::Vector3d fit(const double* q) const {
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < pix.size(); ++i) {
      const double v = w[i] * q[pix[i]];
      b[0] += v, b[1] += v * x[i], b[2] += v * y[i];
    }
    return inverse * b;
  }
};
/// One thread that runs AosatAccumulator::add on copies of the frames, in order, while the caller
/// goes on with its own work (MetricsOptions::aosat_concurrent). A ring of kDepth frames
/// decouples the two threads, so that neither waits on the other's scheduling every frame (on a
/// loaded machine a lock-step hand-off cost a wake-up per frame): push() blocks only when the
/// ring is full; drain() waits until every pushed frame is added and rethrows what add() threw.
class AosatWorker {
 public:
  static constexpr int kDepth = 8;
  explicit AosatWorker(AosatAccumulator& acc) : acc_(acc), thread_([this] { loop(); }) {}
  ~AosatWorker() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  AosatWorker(const AosatWorker&) = delete;
  AosatWorker& operator=(const AosatWorker&) = delete;
  void push(const geometry::Map& frame) {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [this] { return count_ < kDepth; });
    if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
    geometry::Map& slot = ring_[static_cast<std::size_t>((head_ + count_) % kDepth)];
    lock.unlock();  // the worker never reads a slot beyond head_ + count_
    slot = frame;
    lock.lock();
    ++count_;
    lock.unlock();
    cv_.notify_all();
  }
  void drain() {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [this] { return count_ == 0; });
    if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
  }

 private:
  void loop() {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      cv_.wait(lock, [this] { return stop_ || count_ > 0; });
      if (stop_) return;
      const geometry::Map& f = ring_[static_cast<std::size_t>(head_)];
      lock.unlock();
      std::exception_ptr e;
      try {
        acc_.add(f);
      } catch (...) {
        e = std::current_exception();
      }
      lock.lock();
      head_ = (head_ + 1) % kDepth;
      --count_;
      if (e && !error_) error_ = e;
      cv_.notify_all();
    }
  }
  AosatAccumulator& acc_;
  std::array<geometry::Map, kDepth> ring_;
  std::mutex mutex_;
  std::condition_variable cv_;
  int head_ = 0, count_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread thread_;  // last: starts once the members above exist
};
}  // namespace

void MetricsOptions::validate(Problems& p, const std::string& path) const {
  check_greater(p, join_path(path, "wavelength_m"), wavelength_m, 0.0);
  if (!(psf_size == 0 || (psf_size >= 2 && psf_size % 2 == 0)))
    p.add(join_path(path, "psf_size"), value_text(psf_size), "must be 0 or even >= 2");
  check_range(p, join_path(path, "n_zernike"), n_zernike, 0, kMaxZernike);
  check_range(p, join_path(path, "fft_threads"), fft_threads, 0, geometry::kMaxThreads);
  if (psf_size > kMaxPsfSize) p.add(join_path(path, "psf_size"), value_text(psf_size), "must be <= " + value_text(kMaxPsfSize));
  check_min(p, join_path(path, "zernike_radius_m"), zernike_radius_m, 0.0);
  check_greater(p, join_path(path, "tvc_sigma"), tvc_sigma, 0.0);
  check_greater(p, join_path(path, "loop_hz"), loop_hz, 0.0);
  if (!(tt_quantile > 0.0 && tt_quantile <= 1.0)) p.add(join_path(path, "tt_quantile"), value_text(tt_quantile), "must be in (0, 1]");
  if (!(fragment_threshold > 0.0 && fragment_threshold <= 1.0))
    p.add(join_path(path, "fragment_threshold"), value_text(fragment_threshold), "must be in (0, 1]");
}

struct MetricsAccumulator::Impl {
  MetricsOptions o;
  geometry::SquareGrid grid;
  geometry::Map w;
  double sw = 0.0;
  std::vector<Eigen::Index> pupil;  // pixels with w > 0
  Eigen::ArrayXd wp;                // their weights
  PlaneFit global;
  std::vector<PlaneFit> frags;
  Eigen::ArrayXXi labels;
  // Per frame scratch.
  geometry::Map q;
  Eigen::VectorXd qp, zc;
  // Zernike projector (n_zernike x n_pupil).
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> zproj;  // rows contiguous: one dot product per mode
  // Accumulators.
  long n = 0;
  double sum_sr = 0, sum_rms = 0;
  std::vector<double> ttw_x, ttw_y, ttp_x, ttp_y;
  std::vector<Welford> fp, ftx, fty;
  Eigen::VectorXd z_mean, z_m2;
  Eigen::ArrayXXd res_sum, res_sq_sum;
  Eigen::VectorXd mod_mean, mod_m2, mod_sq;
  long n_mod = 0;
  // PSF.
  int N = 0, off = 0;
  std::unique_ptr<linalg::PaddedFft2<float>> fft;  // the pupil's columns, then every row
  std::vector<std::complex<float>> e0;
  std::vector<double> col_in;  // |E|^2 / peak0 of one column
  std::vector<double> freq;    // signed frequency of each row / column index (u < N/2 ? u : u - N)
  double peak0 = 1.0;
  Eigen::ArrayXd i_mean, i_m2, c_mean, c_m2;
  Eigen::ArrayXi ring;  // per PSF pixel (unshifted layout), -1 beyond the last ring
  int n_rings = 0;
  std::unique_ptr<AosatAccumulator> aosat;  // MetricsOptions::aosat
  std::unique_ptr<AosatWorker> worker;      // MetricsOptions::aosat_concurrent (after aosat: destroyed first)

  void fill_field(const double* qv, double amp_sign) {
    fft->zero();
    std::complex<float>* field = fft->data();
    const double k = 2.0 * units::kPi / o.wavelength_m;
    for (Eigen::Index i = 0; i < static_cast<Eigen::Index>(pupil.size()); ++i) {
      const Eigen::Index p = pupil[i];
      const Eigen::Index iy = p % grid.n, ix = p / grid.n;
      const double ph = k * qv[p] * amp_sign;
      field[(iy + off) + Eigen::Index(N) * (ix + off)] =
          std::complex<float>(static_cast<float>(wp[i] * std::cos(ph)), static_cast<float>(wp[i] * std::sin(ph)));
    }
  }
};

MetricsAccumulator::MetricsAccumulator(const MetricsOptions& options, const geometry::SquareGrid& grid,
                                       const geometry::Map& transmission)
    : impl_(std::make_unique<Impl>()) {
  Problems problems;
  options.validate(problems, "metrics");
  problems.throw_if_any("metrics options");
  auto& m = *impl_;
  m.o = options;
  m.grid = grid;
  if (transmission.rows() != grid.n || transmission.cols() != grid.n)
    throw DimensionMismatch(expected_got("MetricsAccumulator transmission", std::to_string(grid.n) + "x" + std::to_string(grid.n),
                                         std::to_string(transmission.rows()) + "x" + std::to_string(transmission.cols())));
  m.w = transmission.max(0.0);
  m.sw = m.w.sum();
  if (!(m.sw > 0.0)) throw InvalidArgument("MetricsAccumulator: the pupil transmission is zero everywhere");
  double rmax = 0.0;
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const double t = m.w(iy, ix);
      if (!(t > 0.0)) continue;
      const Eigen::Index p = grid.index(ix, iy);
      m.pupil.push_back(p);
      m.global.pix.push_back(p);
      m.global.w.push_back(t);
      m.global.x.push_back(grid.x_m(ix));
      m.global.y.push_back(grid.y_m(iy));
      rmax = std::max(rmax, std::hypot(grid.x_m(ix), grid.y_m(iy)));
    }
  // A least-squares fit of n_zernike polynomials needs at least as many pupil samples (and then
  // n_zernike x pixels values of the basis: the bound is also one on memory and time).
  if (static_cast<std::size_t>(options.n_zernike) > m.pupil.size())
    throw InvalidArgument(expected_got("metrics n_zernike", "at most the " + std::to_string(m.pupil.size()) +
                                           " transmitting pupil pixels (a fit of J polynomials needs J samples)",
                                       std::to_string(options.n_zernike)));
  m.wp = Eigen::Map<const Eigen::ArrayXd>(m.global.w.data(), static_cast<Eigen::Index>(m.global.w.size()));
  m.global.prepare();
  // Fragments: plane fits about each fragment's (weighted) centroid.
  int nl = 0;
  m.labels = geometry::label_fragments(m.w, options.fragment_threshold, &nl);
  m.frags.resize(static_cast<std::size_t>(nl));
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const int l = m.labels(iy, ix);
      if (l == 0) continue;
      auto& f = m.frags[static_cast<std::size_t>(l - 1)];
      f.pix.push_back(grid.index(ix, iy));
      f.w.push_back(m.w(iy, ix));
      f.x.push_back(grid.x_m(ix));
      f.y.push_back(grid.y_m(iy));
    }
  for (auto& f : m.frags) {
    double s = 0;
    for (std::size_t i = 0; i < f.pix.size(); ++i) s += f.w[i], f.cx += f.w[i] * f.x[i], f.cy += f.w[i] * f.y[i];
    f.cx /= s, f.cy /= s;
    for (std::size_t i = 0; i < f.pix.size(); ++i) f.x[i] -= f.cx, f.y[i] -= f.cy;
    f.prepare();
  }
  m.fp.resize(m.frags.size());
  m.ftx.resize(m.frags.size());
  m.fty.resize(m.frags.size());
  // Zernike least squares on the pupil: a = (Z^T W Z)^-1 Z^T W q.
  if (options.n_zernike > 0) {
    const double radius = options.zernike_radius_m > 0.0 ? options.zernike_radius_m : rmax + 0.5 * grid.pixel_m;
    const Eigen::Index np = static_cast<Eigen::Index>(m.pupil.size());
    Eigen::MatrixXd z(np, options.n_zernike);
    for (Eigen::Index i = 0; i < np; ++i) {
      const double x = m.global.x[i] / radius, y = m.global.y[i] / radius;
      for (int j = 1; j <= options.n_zernike; ++j) z(i, j - 1) = zernike(j, std::hypot(x, y), std::atan2(y, x));
    }
    const Eigen::MatrixXd zw = z.transpose() * m.wp.matrix().asDiagonal();
    const Eigen::MatrixXd normal = zw * z;
    Eigen::LDLT<Eigen::MatrixXd> ldlt(normal);
    if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e3 * std::numeric_limits<double>::epsilon()))
      throw NumericalError("MetricsAccumulator: the " + std::to_string(options.n_zernike) +
                           " Zernike polynomials are not independent on this pupil; hint: lower metrics.n_zernike");
    m.zproj = ldlt.solve(zw);
    m.z_mean = Eigen::VectorXd::Zero(options.n_zernike);
    m.z_m2 = Eigen::VectorXd::Zero(options.n_zernike);
    m.qp.resize(np);
    m.zc.resize(options.n_zernike);
  }
  m.q.resize(grid.n, grid.n);
  m.res_sum = Eigen::ArrayXXd::Zero(grid.n, grid.n);
  m.res_sq_sum = Eigen::ArrayXXd::Zero(grid.n, grid.n);
  // PSF.
  if (options.psf_size > 0) {
    if (options.psf_size < grid.n)
      throw InvalidArgument(expected_got("metrics.psf_size", ">= the pupil grid (" + std::to_string(grid.n) + ")",
                                         std::to_string(options.psf_size)));
    m.N = options.psf_size;
    m.off = (m.N - grid.n) / 2;
    int col_lo = grid.n, col_hi = -1;  // pupil columns (ix) of the padded array
    for (const Eigen::Index p : m.pupil) {
      const int ix = static_cast<int>(p / grid.n);
      col_lo = std::min(col_lo, ix + m.off), col_hi = std::max(col_hi, ix + m.off);
    }
    // Unbuffered plans: FFTW's buffered solvers malloc inside every execution (add() is
    // allocation-free: AddDoesNotAllocateAfterReserve).
    m.fft = std::make_unique<linalg::PaddedFft2<float>>(m.N, col_lo, col_hi - col_lo + 1, linalg::FftPlanning::kMeasure,
                                                         options.fft_threads, linalg::FftAllocation::kNone);
    const geometry::Map flat = geometry::Map::Zero(grid.n, grid.n);
    m.fill_field(flat.data(), 1.0);
    m.fft->execute();
    m.e0.assign(m.fft->data(), m.fft->data() + std::size_t(m.N) * m.N);
    m.col_in.resize(static_cast<std::size_t>(m.N));
    for (int u = 0; u < m.N; ++u) m.freq.push_back(u < m.N / 2 ? u : u - m.N);
    m.peak0 = std::norm(std::complex<double>(m.e0[0]));  // zero frequency: (sum w)^2
    const Eigen::Index nn = Eigen::Index(m.N) * m.N;
    m.i_mean = m.i_m2 = m.c_mean = m.c_m2 = Eigen::ArrayXd::Zero(nn);
    m.n_rings = m.N / 2;
    m.ring.resize(nn);
    for (int ix = 0; ix < m.N; ++ix)
      for (int iy = 0; iy < m.N; ++iy) {
        const int fx = ix < m.N / 2 ? ix : ix - m.N, fy = iy < m.N / 2 ? iy : iy - m.N;
        const long r = std::lround(std::hypot(fx, fy));
        m.ring[iy + Eigen::Index(m.N) * ix] = r < m.n_rings ? static_cast<int>(r) : -1;
      }
  }
  // AOSAT's Gaussian fit needs an even sdim >= 32 (its 32 x 32 crop): otherwise no aosat block.
  const int sdim = options.psf_size > 0 ? options.psf_size : grid.n;
  if (options.aosat && sdim >= 32 && sdim % 2 == 0) {
    AosatOptions ao;
    ao.wavelength_m = options.wavelength_m;
    ao.psf_size = options.psf_size;
    ao.zterms = options.n_zernike;
    ao.loop_hz = options.loop_hz;
    m.aosat = std::make_unique<AosatAccumulator>(ao, grid, transmission);
    if (options.aosat_concurrent) m.worker = std::make_unique<AosatWorker>(*m.aosat);
  }
}

MetricsAccumulator::~MetricsAccumulator() = default;
MetricsAccumulator::MetricsAccumulator(MetricsAccumulator&&) noexcept = default;
MetricsAccumulator& MetricsAccumulator::operator=(MetricsAccumulator&&) noexcept = default;

void MetricsAccumulator::reserve(long n_frames) {
  for (auto* v : {&impl_->ttw_x, &impl_->ttw_y, &impl_->ttp_x, &impl_->ttp_y}) v->reserve(static_cast<std::size_t>(n_frames));
}
long MetricsAccumulator::n_frames() const { return impl_->n; }
const Eigen::ArrayXXi& MetricsAccumulator::fragment_labels() const { return impl_->labels; }

void MetricsAccumulator::add(const geometry::Map& residual_m) { add_frame(residual_m, nullptr); }

void MetricsAccumulator::add(const geometry::Map& residual_m, const ResidualStatistics& statistics) {
  add_frame(residual_m, &statistics);
}

void MetricsAccumulator::add_frame(const geometry::Map& residual_m, const ResidualStatistics* st) {
  auto& m = *impl_;
  if (residual_m.rows() != m.grid.n || residual_m.cols() != m.grid.n)
    throw DimensionMismatch(expected_got("MetricsAccumulator::add residual", std::to_string(m.grid.n) + "x" + std::to_string(m.grid.n),
                                         std::to_string(residual_m.rows()) + "x" + std::to_string(residual_m.cols())));
  ++m.n;
  // The AOSAT block on the worker (a copy of the frame, queued) or here.
  if (m.worker) m.worker->push(residual_m);
  else if (m.aosat) m.aosat->add(residual_m);
  // Global piston removed (transmission-weighted); sigma over the pupil.
  double piston = 0.0;
  if (st) {
    piston = st->piston_m;
  } else {
    const double* r = residual_m.data();
    double s = 0.0;
    for (std::size_t i = 0; i < m.pupil.size(); ++i) s += m.wp[static_cast<Eigen::Index>(i)] * r[m.pupil[i]];
    piston = s / m.sw;
  }
  m.q = (residual_m - piston) * (m.w > 0.0).cast<double>();
  const double* q = m.q.data();
  double sigma_m = 0.0;
  if (st) {
    sigma_m = st->rms_m;
  } else {
    double v = 0.0;
    for (std::size_t i = 0; i < m.pupil.size(); ++i) v += m.wp[static_cast<Eigen::Index>(i)] * q[m.pupil[i]] * q[m.pupil[i]];
    sigma_m = std::sqrt(v / m.sw);
  }
  const double sigma_rad = 2.0 * units::kPi * sigma_m / m.o.wavelength_m;
  const double sr = std::exp(-sigma_rad * sigma_rad);
  m.sum_sr += sr;
  m.sum_rms += sigma_m;
  m.res_sum += m.q;
  m.res_sq_sum += m.q.square();
  // Tip-tilt of the wavefront: slope of the fitted plane [rad].
  if (st) {
    m.ttw_x.push_back(st->tip_rad);
    m.ttw_y.push_back(st->tilt_rad);
  } else {
    const Eigen::Vector3d g = m.global.fit(q);
    m.ttw_x.push_back(g[1]);
    m.ttw_y.push_back(g[2]);
  }
  for (std::size_t f = 0; f < m.frags.size(); ++f) {
    const Eigen::Vector3d c = m.frags[f].fit(q);
    m.fp[f].add(c[0]);
    m.ftx[f].add(c[1]);
    m.fty[f].add(c[2]);
  }
  if (m.o.n_zernike > 0) {
    for (std::size_t i = 0; i < m.pupil.size(); ++i) m.qp[static_cast<Eigen::Index>(i)] = q[m.pupil[i]];
    m.zc.noalias() = m.zproj * m.qp;
    for (Eigen::Index j = 0; j < m.zc.size(); ++j) {
      const double d = m.zc[j] - m.z_mean[j];
      m.z_mean[j] += d / m.n;
      m.z_m2[j] += d * (m.zc[j] - m.z_mean[j]);
    }
  }
  if (m.N > 0) {
    m.fill_field(q, 1.0);
    m.fft->execute();
    const std::complex<float>* field = m.fft->data();
    const double a0 = std::sqrt(sr);
    const double nf = static_cast<double>(m.n);
    double si = 0, sx = 0, sy = 0;
    const Eigen::Index N = m.N;
    double* __restrict__ in_c = m.col_in.data();
    const double* __restrict__ freq = m.freq.data();
    const double peak0 = m.peak0;
    for (Eigen::Index ix = 0; ix < N; ++ix) {
      // Per column: the Welford updates (element-wise, vectorised), then the sums in the order
      // of the pixel loop.
      const float* __restrict__ e = reinterpret_cast<const float*>(field + N * ix);  // re, im interleaved
      const float* __restrict__ e0 = reinterpret_cast<const float*>(m.e0.data() + N * ix);
      double* __restrict__ im = m.i_mean.data() + N * ix;
      double* __restrict__ i2 = m.i_m2.data() + N * ix;
      double* __restrict__ cm = m.c_mean.data() + N * ix;
      double* __restrict__ c2 = m.c_m2.data() + N * ix;
      for (Eigen::Index iy = 0; iy < N; ++iy) {
        const double er = e[2 * iy], ei = e[2 * iy + 1];
        const double dr = er - a0 * static_cast<double>(e0[2 * iy]), di = ei - a0 * static_cast<double>(e0[2 * iy + 1]);
        const double in = (er * er + ei * ei) / peak0;
        const double ic = (dr * dr + di * di) / peak0;
        in_c[iy] = in;
        const double d = in - im[iy];
        const double mi = im[iy] + d / nf;
        im[iy] = mi;
        i2[iy] += d * (in - mi);
        const double dc = ic - cm[iy];
        const double mc = cm[iy] + dc / nf;
        cm[iy] = mc;
        c2[iy] += dc * (ic - mc);
      }
      const double fx = freq[ix];
      double a = si, b = sx, c = sy;
      for (Eigen::Index iy = 0; iy < N; ++iy) {
        const double in = in_c[iy];
        a += in;
        b += in * fx;
        c += in * freq[iy];
      }
      si = a, sx = b, sy = c;
    }
    // Centroid [PSF pixels] -> angle: one pixel is lambda / (N pixel_m) rad.
    const double px = m.o.wavelength_m / (m.N * m.grid.pixel_m);
    m.ttp_x.push_back(sx / si * px);
    m.ttp_y.push_back(sy / si * px);
  }
}

void MetricsAccumulator::add_modal(const Eigen::Ref<const Eigen::VectorXd>& c) {
  auto& m = *impl_;
  if (m.n_mod == 0) {
    m.mod_mean = m.mod_m2 = m.mod_sq = Eigen::VectorXd::Zero(c.size());
  } else if (c.size() != m.mod_mean.size()) {
    throw DimensionMismatch(expected_got("add_modal coefficients", std::to_string(m.mod_mean.size()), std::to_string(c.size())));
  }
  ++m.n_mod;
  const Eigen::VectorXd d = c - m.mod_mean;
  m.mod_mean += d / static_cast<double>(m.n_mod);
  m.mod_m2.array() += d.array() * (c - m.mod_mean).array();
  m.mod_sq += (c.array().square().matrix() - m.mod_sq) / static_cast<double>(m.n_mod);
}

MetricsSummary MetricsAccumulator::summary() const {
  const auto& m = *impl_;
  MetricsSummary s;
  s.n_frames = m.n;
  s.wavelength_m = m.o.wavelength_m;
  if (m.n_mod > 0) {
    s.modal_mean = m.mod_mean;
    s.modal_variance = m.mod_m2 / static_cast<double>(m.n_mod);
    s.modal_mean_square = m.mod_sq;
  }
  if (m.worker) m.worker->drain();  // every frame pushed so far is in the AOSAT block
  if (m.aosat) s.has_aosat = true, s.aosat = m.aosat->summary();
  if (m.n == 0) return s;
  const double n = static_cast<double>(m.n);
  s.strehl_wavefront = m.sum_sr / n;
  s.wavefront_rms_nm = m.sum_rms / n * kNmPerM;
  s.mean_residual_nm = m.res_sum / n * kNmPerM;
  s.rms_residual_nm = (m.res_sq_sum / n).sqrt() * kNmPerM;
  {
    const auto [j, q] = jitter(m.ttw_x, m.ttw_y, m.o.tt_quantile);
    s.tt_jitter_wf_mas = j * units::kRadToMas;
    s.tt_q90_wf_mas = q * units::kRadToMas;
  }
  for (std::size_t f = 0; f < m.frags.size(); ++f) {
    FragmentStats fs;
    fs.piston_mean_nm = m.fp[f].mean * kNmPerM;
    fs.piston_rms_nm = m.fp[f].std() * kNmPerM;
    fs.tip_mean_mas = m.ftx[f].mean * units::kRadToMas;
    fs.tip_rms_mas = m.ftx[f].std() * units::kRadToMas;
    fs.tilt_mean_mas = m.fty[f].mean * units::kRadToMas;
    fs.tilt_rms_mas = m.fty[f].std() * units::kRadToMas;
    fs.n_pixels = static_cast<int>(m.frags[f].pix.size());
    fs.centroid_x_m = m.frags[f].cx;
    fs.centroid_y_m = m.frags[f].cy;
    s.fragments.push_back(fs);
  }
  for (Eigen::Index j = 0; j < m.z_mean.size(); ++j) {
    s.zernike_mean_nm.push_back(m.z_mean[j] * kNmPerM);
    s.zernike_rms_nm.push_back(std::sqrt(std::max(0.0, m.z_m2[j] / n)) * kNmPerM);
  }
  if (m.N > 0) {
    const int N = m.N;
    const auto [j, q] = jitter(m.ttp_x, m.ttp_y, m.o.tt_quantile);
    s.tt_jitter_psf_mas = j * units::kRadToMas;
    s.tt_q90_psf_mas = q * units::kRadToMas;
    const double peak = m.i_mean.maxCoeff();  // / perfect peak already
    s.strehl_peak = peak;
    s.psf_pixel_mas = m.o.wavelength_m / (N * m.grid.pixel_m) * units::kRadToMas;
    s.long_exposure_psf.resize(N, N);
    s.tvc_nocor_map.resize(N, N);
    s.tvc_icor_map.resize(N, N);
    const Eigen::ArrayXd tn = m.o.tvc_sigma * (m.i_m2 / n).max(0.0).sqrt() / peak;
    const Eigen::ArrayXd tc = m.o.tvc_sigma * (m.c_m2 / n).max(0.0).sqrt() / peak;
    const int R = m.n_rings;
    auto& t = s.tvc;
    t.nocor_mean.assign(R, 0.0), t.icor_mean.assign(R, 0.0), t.raw_contrast.assign(R, 0.0), t.raw_contrast_icor.assign(R, 0.0);
    t.nocor_min.assign(R, std::numeric_limits<double>::infinity()), t.icor_min = t.nocor_min;
    t.nocor_max.assign(R, -std::numeric_limits<double>::infinity()), t.icor_max = t.nocor_max;
    std::vector<long> count(R, 0);
    // Pixels visited in raster order of the centred image (a fixed order within each ring).
    for (int sy = 0; sy < N; ++sy)
      for (int sx = 0; sx < N; ++sx) {
        const int ix = (sx + N / 2) % N, iy = (sy + N / 2) % N;  // unshifted index of centred (sy, sx)
        const Eigen::Index p = iy + Eigen::Index(N) * ix;
        s.long_exposure_psf(sy, sx) = m.i_mean[p];
        s.tvc_nocor_map(sy, sx) = tn[p];
        s.tvc_icor_map(sy, sx) = tc[p];
        const int r = m.ring[p];
        if (r < 0) continue;
        ++count[r];
        t.nocor_mean[r] += tn[p], t.icor_mean[r] += tc[p];
        t.raw_contrast[r] += m.i_mean[p] / peak, t.raw_contrast_icor[r] += m.c_mean[p] / peak;
        t.nocor_min[r] = std::min(t.nocor_min[r], tn[p]), t.nocor_max[r] = std::max(t.nocor_max[r], tn[p]);
        t.icor_min[r] = std::min(t.icor_min[r], tc[p]), t.icor_max[r] = std::max(t.icor_max[r], tc[p]);
      }
    for (int r = 0; r < R; ++r) {
      const double c = static_cast<double>(count[r]);
      t.nocor_mean[r] /= c, t.icor_mean[r] /= c, t.raw_contrast[r] /= c, t.raw_contrast_icor[r] /= c;
      t.separation_arcsec.push_back(r * s.psf_pixel_mas * 1e-3);
    }
  }
  return s;
}

}  // namespace srtc::metrics
