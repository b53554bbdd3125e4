// AOSAT parity block; definitions in libsrtc/doc/metrics.md ("AOSAT parity block").
#include "srtc/metrics/aosat_metrics.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <numeric>
#include <string>
#include <unsupported/Eigen/NonLinearOptimization>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/fragments.hpp"
#include "srtc/linalg/fft.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/metrics/zernike.hpp"
#include "welford.hpp"

namespace srtc::metrics {
namespace {
constexpr double kPi = units::kPi;
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr int kCrop = 32;     // psf_analyzer: 32 x 32 crop at the centre
constexpr int kWindow = 50;   // tvc_analyzer: pandas rolling(window=50)
constexpr int kNSep = 50;     // tvc_analyzer make_report: arange(50) aspp
constexpr int kMaxLags = 500; // tvc_analyzer: nlags = min(500, N - 1)
/// Squared radius [PSF px^2] of the disc of per-pixel variances: kNSep^2 > (kNSep - 1)^2 + 1,
/// the first radius beyond the last separation.
constexpr long kDiscR2 = static_cast<long>(kNSep) * kNSep;
/// scipy.stats.norm.ppf(1 - 0.05 / 2): statsmodels acf(alpha=0.05) confidence half-width factor.
constexpr double kZ975 = 1.959963984540054;

using detail::Welford;

/// AOSAT's statistics of a per-frame magnitude v_t: sqrt(mean v^2) and sort(v)[int(0.9 N)].
std::pair<double, double> jit_q90(std::vector<double> v) {
  if (v.empty()) return {0.0, 0.0};
  double s = 0;
  for (double x : v) s += x * x;
  const double n = static_cast<double>(v.size());
  std::sort(v.begin(), v.end());
  const auto k = static_cast<std::size_t>(0.9 * n);  // Python int(len * 0.9)
  return {std::sqrt(s / n), v[std::min(k, v.size() - 1)]};
}

/// astropy Gaussian2D(amplitude, x_mean, y_mean, x_stddev, y_stddev, theta) on the crop grid
/// x = row, y = column (numpy.indices([32, 32])); residuals model - data in row-major order.
struct GaussFunctor {
  using Scalar = double;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;
  const double* data = nullptr;  // kCrop * kCrop, row-major
  int inputs() const { return 6; }
  int values() const { return kCrop * kCrop; }

  struct Coef {
    double a, b, c, ct, st, s2t, c2t;
  };
  static Coef coef(const Eigen::VectorXd& p) {
    const double ct = std::cos(p[5]), st = std::sin(p[5]), s2t = std::sin(2 * p[5]), c2t = std::cos(2 * p[5]);
    const double sx2 = p[3] * p[3], sy2 = p[4] * p[4];
    return {0.5 * (ct * ct / sx2 + st * st / sy2), 0.5 * (s2t / sx2 - s2t / sy2), 0.5 * (st * st / sx2 + ct * ct / sy2),
            ct, st, s2t, c2t};
  }
  int operator()(const Eigen::VectorXd& p, Eigen::VectorXd& f) const {
    const Coef k = coef(p);
    for (int i = 0; i < kCrop; ++i)
      for (int j = 0; j < kCrop; ++j) {
        const double dx = i - p[1], dy = j - p[2];
        f[i * kCrop + j] = p[0] * std::exp(-(k.a * dx * dx + k.b * dx * dy + k.c * dy * dy)) - data[i * kCrop + j];
      }
    return 0;
  }
  int df(const Eigen::VectorXd& p, Eigen::MatrixXd& J) const {
    const Coef k = coef(p);
    const double sx = p[3], sy = p[4], sx3 = sx * sx * sx, sy3 = sy * sy * sy;
    const double da_sx = -k.ct * k.ct / sx3, db_sx = -k.s2t / sx3, dc_sx = -k.st * k.st / sx3;
    const double da_sy = -k.st * k.st / sy3, db_sy = k.s2t / sy3, dc_sy = -k.ct * k.ct / sy3;
    const double da_t = 0.5 * k.s2t * (1.0 / (sy * sy) - 1.0 / (sx * sx));
    const double db_t = k.c2t * (1.0 / (sx * sx) - 1.0 / (sy * sy));
    const double dc_t = -da_t;
    for (int i = 0; i < kCrop; ++i)
      for (int j = 0; j < kCrop; ++j) {
        const double dx = i - p[1], dy = j - p[2];
        const double e = std::exp(-(k.a * dx * dx + k.b * dx * dy + k.c * dy * dy)), g = p[0] * e;
        const int r = i * kCrop + j;
        J(r, 0) = e;
        J(r, 1) = g * (2 * k.a * dx + k.b * dy);
        J(r, 2) = g * (k.b * dx + 2 * k.c * dy);
        J(r, 3) = -g * (da_sx * dx * dx + db_sx * dx * dy + dc_sx * dy * dy);
        J(r, 4) = -g * (da_sy * dx * dx + db_sy * dx * dy + dc_sy * dy * dy);
        J(r, 5) = -g * (da_t * dx * dx + db_t * dx * dy + dc_t * dy * dy);
      }
    return 0;
  }
};

/// statsmodels acf(x, fft=True, alpha=0.05, nlags): the first lag where acf < (upper CI - acf),
/// -1 when none (or a constant track).
int first_uncorrelated_lag(const std::vector<double>& x) {
  const int n = static_cast<int>(x.size());
  const int nlags = std::min(kMaxLags, n - 1);
  if (nlags < 1) return -1;
  const double m = std::accumulate(x.begin(), x.end(), 0.0) / n;
  std::vector<double> d(x.size());
  for (int t = 0; t < n; ++t) d[t] = x[t] - m;
  std::vector<double> acf(nlags + 1);
  for (int k = 0; k <= nlags; ++k) {
    double s = 0;
    for (int t = 0; t + k < n; ++t) s += d[t] * d[t + k];
    acf[k] = s / n;
  }
  const double c0 = acf[0];
  if (!(c0 > 0.0)) return -1;
  for (double& a : acf) a /= c0;
  // Bartlett: var[0] = 0, var[1] = 1/n, var[k] = (1 + 2 sum_{l=1}^{k-1} acf_l^2) / n.
  double cum = 0;
  for (int k = 1; k <= nlags; ++k) {
    if (k >= 2) cum += acf[k - 1] * acf[k - 1];
    const double var = (k == 1 ? 1.0 : 1.0 + 2.0 * cum) / n;
    const double half = kZ975 * std::sqrt(var);
    if (acf[k] < (acf[k] + half) - acf[k]) return k;
  }
  return -1;
}
}  // namespace

double numpy_interp(double x, const std::vector<double>& xp, const std::vector<double>& fp) {
  const std::size_t n = xp.size();
  if (n == 0) return kNan;
  if (x > xp[n - 1]) return fp[n - 1];
  if (x < xp[0]) return fp[0];
  // j: the last index with xp[j] <= x.
  const std::size_t j = static_cast<std::size_t>(std::upper_bound(xp.begin(), xp.end(), x) - xp.begin()) - 1;
  if (j == n - 1 || xp[j] == x) return fp[j];
  const double slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
  double r = slope * (x - xp[j]) + fp[j];
  if (std::isnan(r)) {
    r = slope * (x - xp[j + 1]) + fp[j + 1];
    if (std::isnan(r) && fp[j] == fp[j + 1]) r = fp[j];
  }
  return r;
}

void AosatOptions::validate(Problems& p, const std::string& path) const {
  check_greater(p, join_path(path, "wavelength_m"), wavelength_m, 0.0);
  if (!(psf_size == 0 || (psf_size >= kCrop && psf_size % 2 == 0)))
    p.add(join_path(path, "psf_size"), value_text(psf_size), "must be 0 or even >= 32 (the Gaussian-fit crop)");
  check_min(p, join_path(path, "zterms"), zterms, 0);
  check_greater(p, join_path(path, "loop_hz"), loop_hz, 0.0);
  check_min(p, join_path(path, "ntracks"), ntracks, 1);
}

struct AosatAccumulator::Impl {
  AosatOptions o;
  int n = 0, N = 0, off = 0, pupildiam = 0;
  double ppm = 0, aspp = 0;
  // Pupil pixels (transmission != 0), in row-major order of the array (numpy np.where order).
  std::vector<Eigen::Index> pix;  // srtc index iy + n ix
  std::vector<int> prow, pcol;    // row (iy) and column (ix) in the padded array
  Eigen::VectorXd amp;            // transmission
  Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor> plane;  // 3 x n_pix: lstsq of [x, y, 1] (x rows, y columns [m])
  // Piston-free tilt: least squares of phi = g . (x, y) + one piston per group (each fragment,
  // and the pupil pixels in no fragment): g = M^-1 sum_groups sum d phi, d = coordinates about
  // the group's mean; M = sum_groups sum d d^T.
  Eigen::Matrix2d pistfree_inv = Eigen::Matrix2d::Zero();
  std::vector<int> unlabelled;             // into pix
  std::vector<double> un_dx, un_dy;
  Eigen::VectorXd xs, ys;         // AOSAT x, y [m] of the pupil pixels
  // Fragments.
  struct Frag {
    std::vector<int> idx;  // into pix
    Eigen::Matrix3d pinv;  // of the normal matrix of [x - xc, y - yc, 1]
    std::vector<double> dx, dy;
  };
  std::vector<Frag> frags;
  std::vector<Welford> f_p, f_x, f_y;
  // ZRN.
  std::vector<int> zidx;   // into pix: the aperture pixels of the centred pupildiam crop
  Eigen::MatrixXd zbasis;  // zterms x n_ap, unit rms
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> zrows;  // zbasis, rows contiguous
  Eigen::VectorXd zphi, zc;  // phi on the aperture pixels; zrows * zphi
  std::vector<Welford> z_w;
  // Per frame.
  std::vector<double> ttilt, ttgrad, ttfree, ttpsf, ttcirc;
  double sum_sr = 0, sum_std_nm = 0;
  long frames = 0;
  std::vector<int> track_idx;
  std::vector<std::vector<double>> tracks;
  Eigen::VectorXd phi;
  // PSF.
  std::unique_ptr<linalg::PaddedFft2<double>> fft;  // the pupil's columns, then every row
  Eigen::ArrayXXcd field0;
  double peak0 = 0, amp_start = 0;
  // Welford mean of |E|^2 on every pixel (s_psf, the raw contrast); the temporal variance and
  // the coronagraphic terms only where the TVC curves read them: the disc u^2 + v^2 <=
  // kDiscR2 of the (signed) frequencies, which holds every pixel of the sorted-radius window
  // (separations up to kNSep - 1 pixels and the one pixel after them). Disc pixels in
  // column-major order; d_mean etc. indexed like disc.
  Eigen::ArrayXXd i_mean;
  std::vector<Eigen::Index> disc;
  std::vector<double> i_m2, c_mean, c_m2;
  std::vector<std::complex<double>> circ;  // exp(2 pi i u / N), u = unshifted frequency index
  std::vector<double> crop;
  std::vector<double> col_in;  // |E|^2 of one column (the reductions after the Welford pass)
  int fit_failures = 0;

  double to_mas() const { return o.wavelength_m / (2 * kPi) * units::kRadToMas; }
};

AosatAccumulator::AosatAccumulator(const AosatOptions& options, const geometry::SquareGrid& grid,
                                   const geometry::Map& transmission)
    : impl_(std::make_unique<Impl>()) {
  Problems problems;
  options.validate(problems, "aosat");
  problems.throw_if_any("AOSAT metrics options");
  auto& m = *impl_;
  m.o = options;
  m.n = grid.n;
  if (transmission.rows() != grid.n || transmission.cols() != grid.n)
    throw DimensionMismatch(expected_got("AosatAccumulator transmission", std::to_string(grid.n) + "x" + std::to_string(grid.n),
                                         std::to_string(transmission.rows()) + "x" + std::to_string(transmission.cols())));
  m.N = options.psf_size > 0 ? options.psf_size : grid.n;
  if (m.N < grid.n || m.N % 2 != 0 || m.N < kCrop)
    throw InvalidArgument(expected_got("aosat psf_size (sdim)", "even, >= 32 and >= the pupil grid (" + std::to_string(grid.n) + ")",
                                       std::to_string(m.N)));
  m.off = (m.N - grid.n) / 2;  // int((E - n) / 2) on the low side
  m.ppm = 1.0 / grid.pixel_m;
  const double half = m.N / 2.0;
  int rmin = m.N, rmax = -1, cmin = m.N, cmax = -1;
  std::vector<double> a;
  for (int iy = 0; iy < grid.n; ++iy)
    for (int ix = 0; ix < grid.n; ++ix) {
      const double t = transmission(iy, ix);
      if (!std::isfinite(t) || t == 0.0) continue;
      m.pix.push_back(grid.index(ix, iy));
      m.prow.push_back(iy + m.off);
      m.pcol.push_back(ix + m.off);
      a.push_back(t);
      rmin = std::min(rmin, iy + m.off), rmax = std::max(rmax, iy + m.off);
      cmin = std::min(cmin, ix + m.off), cmax = std::max(cmax, ix + m.off);
    }
  const Eigen::Index np = static_cast<Eigen::Index>(m.pix.size());
  if (np < 3) throw InvalidArgument("AosatAccumulator: the pupil has " + std::to_string(np) + " non-zero pixels; at least 3 are needed");
  m.amp = Eigen::Map<const Eigen::VectorXd>(a.data(), np);
  m.pupildiam = std::max(rmax - rmin + 1, cmax - cmin + 1);
  m.aspp = m.ppm * units::kRadToArcsec / m.N * options.wavelength_m;
  m.xs.resize(np), m.ys.resize(np);
  for (Eigen::Index i = 0; i < np; ++i) {
    m.xs[i] = (m.prow[i] - half) / m.ppm;
    m.ys[i] = (m.pcol[i] - half) / m.ppm;
  }
  {
    Eigen::MatrixXd A(np, 3);
    A.col(0) = m.xs, A.col(1) = m.ys, A.col(2).setOnes();
    // (A^T A)^+ A^T: the pseudo-inverse of the tall A itself would form its n_pix^2 Q.
    const Eigen::Matrix3d ata = A.transpose() * A;
    m.plane = ata.completeOrthogonalDecomposition().pseudoInverse() * A.transpose();
  }
  // Fragments: scipy.ndimage.label(tel_mirror > 1e-6), 4-connected, raster order.
  int nl = 0;
  const geometry::Map tclean = transmission.unaryExpr([](double v) { return std::isfinite(v) ? v : 0.0; });
  const Eigen::ArrayXXi labels = geometry::label_fragments(tclean, std::nextafter(1e-6, 1.0), &nl);
  m.frags.resize(static_cast<std::size_t>(nl));
  for (Eigen::Index i = 0; i < np; ++i) {
    const int l = labels(m.prow[i] - m.off, m.pcol[i] - m.off);
    if (l > 0) m.frags[static_cast<std::size_t>(l - 1)].idx.push_back(static_cast<int>(i));
  }
  Eigen::Matrix2d mfree = Eigen::Matrix2d::Zero();
  for (int f = 0; f < nl; ++f) {
    auto& fr = m.frags[static_cast<std::size_t>(f)];
    double xc = 0, yc = 0;
    for (int i : fr.idx) xc += m.xs[i], yc += m.ys[i];
    xc /= static_cast<double>(fr.idx.size()), yc /= static_cast<double>(fr.idx.size());
    Eigen::Matrix3d nm = Eigen::Matrix3d::Zero();
    for (int i : fr.idx) {
      fr.dx.push_back(m.xs[i] - xc), fr.dy.push_back(m.ys[i] - yc);
      const Eigen::Vector3d r(fr.dx.back(), fr.dy.back(), 1.0);
      nm += r * r.transpose();
    }
    fr.pinv = nm.completeOrthogonalDecomposition().pseudoInverse();
    mfree += nm.topLeftCorner<2, 2>();
  }
  {
    double xc = 0, yc = 0;
    for (Eigen::Index i = 0; i < np; ++i)
      if (labels(m.prow[i] - m.off, m.pcol[i] - m.off) == 0) m.unlabelled.push_back(static_cast<int>(i)), xc += m.xs[i], yc += m.ys[i];
    if (!m.unlabelled.empty()) {
      xc /= static_cast<double>(m.unlabelled.size()), yc /= static_cast<double>(m.unlabelled.size());
      for (int i : m.unlabelled) {
        m.un_dx.push_back(m.xs[i] - xc), m.un_dy.push_back(m.ys[i] - yc);
        const Eigen::Vector2d d(m.un_dx.back(), m.un_dy.back());
        mfree += d * d.transpose();
      }
    }
  }
  m.pistfree_inv = mfree.completeOrthogonalDecomposition().pseudoInverse();
  m.f_p.resize(m.frags.size()), m.f_x.resize(m.frags.size()), m.f_y.resize(m.frags.size());
  // ZRN: Gram-Schmidt of Noll Zernikes over the aperture pixels of the central pupildiam crop.
  if (options.zterms > 0) {
    const int lo = static_cast<int>(half - m.pupildiam / 2.0), hi = static_cast<int>(half + m.pupildiam / 2.0);
    const double c = (hi - lo - 1) / 2.0;
    double rho_max = 0;
    for (Eigen::Index i = 0; i < np; ++i)
      if (m.prow[i] >= lo && m.prow[i] < hi && m.pcol[i] >= lo && m.pcol[i] < hi) {
        m.zidx.push_back(static_cast<int>(i));
        rho_max = std::max(rho_max, std::hypot(m.pcol[i] - lo - c, m.prow[i] - lo - c));
      }
    const Eigen::Index na = static_cast<Eigen::Index>(m.zidx.size());
    const double R = rho_max + 0.5;
    m.zbasis.resize(options.zterms, na);
    for (int k = 0; k < options.zterms; ++k) {
      for (Eigen::Index q = 0; q < na; ++q) {
        const int i = m.zidx[static_cast<std::size_t>(q)];
        const double x = (m.pcol[i] - lo - c) / R, y = (m.prow[i] - lo - c) / R;
        m.zbasis(k, q) = zernike(k + 1, std::hypot(x, y), std::atan2(y, x));
      }
      for (int l = 0; l < k; ++l) m.zbasis.row(k) -= (m.zbasis.row(l).dot(m.zbasis.row(k)) / na) * m.zbasis.row(l);
      const double rms = std::sqrt(m.zbasis.row(k).squaredNorm() / na);
      if (!(rms > 1e-9))
        throw NumericalError("AosatAccumulator: Noll Z" + std::to_string(k + 1) + " is dependent on the previous ones over the " +
                             std::to_string(na) + " aperture pixels; hint: fewer zterms");
      m.zbasis.row(k) /= rms;
    }
    m.z_w.resize(static_cast<std::size_t>(options.zterms));
    m.zrows = m.zbasis;
    m.zphi.resize(na), m.zc.resize(options.zterms);
  }
  // Correlation-time tracks: pixels int((t + 1/2) / ntracks * n_pupil) of the pupil's row-major
  // pixel list (AOSAT: int(random * n_pupil) with numpy's unseeded random).
  for (int t = 0; t < options.ntracks; ++t)
    m.track_idx.push_back(static_cast<int>((t + 0.5) / options.ntracks * static_cast<double>(np)));
  m.tracks.resize(m.track_idx.size());
  // PSF.
  // FFTW_MEASURE (SRTC_FFT_PLANNING=estimate: FFTW_ESTIMATE, bit-reproducible runs).
  m.fft = std::make_unique<linalg::PaddedFft2<double>>(m.N, cmin, cmax - cmin + 1, linalg::FftPlanning::kMeasure, 1);
  {
    std::complex<double>* F = m.fft->data();
    for (Eigen::Index i = 0; i < np; ++i) F[m.prow[i] + static_cast<Eigen::Index>(m.N) * m.pcol[i]] = m.amp[i];
    m.fft->execute();
    m.field0 = Eigen::Map<const Eigen::ArrayXXcd>(F, m.N, m.N);
  }
  m.peak0 = m.field0.abs2().maxCoeff();
  m.col_in.resize(static_cast<std::size_t>(m.N));
  m.i_mean = Eigen::ArrayXXd::Zero(m.N, m.N);
  for (int c = 0; c < m.N; ++c)
    for (int r = 0; r < m.N; ++r) {
      const long u = r < m.N / 2 ? r : r - m.N, v = c < m.N / 2 ? c : c - m.N;
      if (u * u + v * v <= kDiscR2) m.disc.push_back(r + static_cast<Eigen::Index>(m.N) * c);
    }
  m.i_m2.assign(m.disc.size(), 0.0), m.c_mean.assign(m.disc.size(), 0.0), m.c_m2.assign(m.disc.size(), 0.0);
  m.circ.resize(static_cast<std::size_t>(m.N));
  for (int u = 0; u < m.N; ++u) m.circ[u] = std::polar(1.0, 2.0 * kPi * u / m.N);
  m.crop.resize(kCrop * kCrop);
  m.phi.resize(np);
}

AosatAccumulator::~AosatAccumulator() = default;
AosatAccumulator::AosatAccumulator(AosatAccumulator&&) noexcept = default;
AosatAccumulator& AosatAccumulator::operator=(AosatAccumulator&&) noexcept = default;
long AosatAccumulator::n_frames() const { return impl_->frames; }

void AosatAccumulator::add(const geometry::Map& residual_m) {
  auto& m = *impl_;
  if (residual_m.rows() != m.n || residual_m.cols() != m.n)
    throw DimensionMismatch(expected_got("AosatAccumulator::add residual", std::to_string(m.n) + "x" + std::to_string(m.n),
                                         std::to_string(residual_m.rows()) + "x" + std::to_string(residual_m.cols())));
  const Eigen::Index np = static_cast<Eigen::Index>(m.pix.size());
  const double k = 2.0 * kPi / m.o.wavelength_m;
  const double* r = residual_m.data();
  for (Eigen::Index i = 0; i < np; ++i) {
    const double v = r[m.pix[i]];
    m.phi[i] = std::isfinite(v) ? k * v : 0.0;  // NaN -> 0
  }
  m.phi.array() -= m.phi.mean();  // rm_glob_pist
  ++m.frames;
  // PHS and s_wf: numpy std over the pupil pixels.
  const double sd = std::sqrt((m.phi.array() - m.phi.mean()).square().mean());
  m.sum_sr += std::exp(-sd * sd);
  m.sum_std_nm += sd / k / units::kNanometre;
  // TT from the wavefront: plane fit, peak-to-valley / pupil diameter.
  const Eigen::Vector3d C = m.plane * m.phi;
  {
    double pmax = -std::numeric_limits<double>::infinity(), pmin = std::numeric_limits<double>::infinity();
    for (Eigen::Index i = 0; i < np; ++i) {
      const double p = (C[0] * m.xs[i] + C[1] * m.ys[i] + C[2]) / 2.0 / kPi * m.o.wavelength_m;
      pmax = std::max(pmax, p), pmin = std::min(pmin, p);
    }
    m.ttilt.push_back((pmax - pmin) / (m.pupildiam / m.ppm) * units::kRadToMas);
    m.ttgrad.push_back(std::hypot(C[0], C[1]) * m.to_mas());
  }
  // FRG, and the piston-free plane.
  Eigen::Vector2d bfree = Eigen::Vector2d::Zero();
  for (std::size_t f = 0; f < m.frags.size(); ++f) {
    const auto& fr = m.frags[f];
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (std::size_t q = 0; q < fr.idx.size(); ++q) {
      const double v = m.phi[fr.idx[q]];
      b[0] += fr.dx[q] * v, b[1] += fr.dy[q] * v, b[2] += v;
    }
    const Eigen::Vector3d c = fr.pinv * b;
    m.f_x[f].add(c[0]), m.f_y[f].add(c[1]), m.f_p[f].add(c[2]);
    bfree += b.head<2>();
  }
  for (std::size_t q = 0; q < m.unlabelled.size(); ++q) {
    const double v = m.phi[m.unlabelled[q]];
    bfree[0] += m.un_dx[q] * v, bfree[1] += m.un_dy[q] * v;
  }
  const Eigen::Vector2d gfree = m.pistfree_inv * bfree;
  m.ttfree.push_back(std::hypot(gfree[0], gfree[1]) * m.to_mas());
  // ZRN [nm].
  if (!m.z_w.empty()) {
    // One dot product per mode over contiguous rows (a strided row walk of zbasis was 40 % of add()).
    for (std::size_t q = 0; q < m.zidx.size(); ++q) m.zphi[static_cast<Eigen::Index>(q)] = m.phi[m.zidx[q]];
    m.zc.noalias() = m.zrows * m.zphi;
    for (std::size_t j = 0; j < m.z_w.size(); ++j)
      m.z_w[j].add(m.zc[static_cast<Eigen::Index>(j)] / static_cast<double>(m.zidx.size()) / k / units::kNanometre);
  }
  for (std::size_t t = 0; t < m.track_idx.size(); ++t) m.tracks[t].push_back(m.phi[m.track_idx[t]]);
  // PSF (unshifted frequency layout; the centre of AOSAT's fftshifted image is frequency 0).
  m.fft->zero();
  std::complex<double>* F = m.fft->data();
  const Eigen::Index N = m.N;
  for (Eigen::Index i = 0; i < np; ++i) F[m.prow[i] + N * m.pcol[i]] = m.amp[i] * std::polar(1.0, m.phi[i]);
  m.fft->execute();
  const double nf = static_cast<double>(m.frames);
  std::complex<double> sr = 0, sc = 0;
  double imax = 0;
  // The disc's variances and coronagraphic terms first (they need the mean before this frame),
  // then the mean of every pixel, column by column: the Welford update (element-wise,
  // vectorised), then the reductions in the order of the pixel loop (rows within the column).
  {
    double* im = m.i_mean.data();
    const std::complex<double>* e0 = m.field0.data();
    for (std::size_t q = 0; q < m.disc.size(); ++q) {
      const Eigen::Index p = m.disc[q];
      const double in = std::norm(F[p]), ic = std::norm(F[p] - e0[p]);
      double d = in - im[p];
      m.i_m2[q] += d * (in - (im[p] + d / nf));  // the mean after this frame, as below
      d = ic - m.c_mean[q];
      m.c_mean[q] += d / nf;
      m.c_m2[q] += d * (ic - m.c_mean[q]);
    }
  }
  double* __restrict__ in_c = m.col_in.data();
  const double* __restrict__ circ = reinterpret_cast<const double*>(m.circ.data());  // re, im interleaved
  double srr = 0, sri = 0, scr = 0, sci = 0;
  for (Eigen::Index c = 0; c < N; ++c) {
    const double* __restrict__ e = reinterpret_cast<const double*>(F + N * c);
    double* __restrict__ im = m.i_mean.data() + N * c;
    for (Eigen::Index rr = 0; rr < N; ++rr) {
      const double in = e[2 * rr] * e[2 * rr] + e[2 * rr + 1] * e[2 * rr + 1];
      in_c[rr] = in;
      im[rr] += (in - im[rr]) / nf;
    }
    const double wr = circ[2 * c], wi = circ[2 * c + 1];
    double mx = imax;
    for (Eigen::Index rr = 0; rr < N; ++rr) {
      const double in = in_c[rr];
      mx = std::max(mx, in);
      srr += in * circ[2 * rr], sri += in * circ[2 * rr + 1];
      scr += in * wr, sci += in * wi;
    }
    imax = mx;
  }
  sr = {srr, sri}, sc = {scr, sci};
  {
    const double ur = std::arg(sr) * m.N / (2 * kPi), uc = std::arg(sc) * m.N / (2 * kPi);
    m.ttcirc.push_back(std::hypot(ur, uc) * m.aspp * 1000.0);
  }
  // Gaussian fit on the 32 x 32 crop at the centre: crop(i, j) = shifted(N/2 - 16 + i, ...),
  // i.e. frequency (i - 16) mod N.
  if (m.frames == 1) m.amp_start = imax;
  for (int i = 0; i < kCrop; ++i)
    for (int j = 0; j < kCrop; ++j)
      m.crop[i * kCrop + j] = std::norm(F[(i - kCrop / 2 + N) % N + N * ((j - kCrop / 2 + N) % N)]);
  GaussFunctor fun;
  fun.data = m.crop.data();
  Eigen::VectorXd p(6);
  p << m.amp_start, kCrop / 2, kCrop / 2, 3.0, 3.0, 0.0;
  Eigen::LevenbergMarquardt<GaussFunctor> lm(fun);
  // astropy LevMarLSQFitter -> scipy.optimize.leastsq (MINPACK lmder): maxfev = maxiter = 100,
  // xtol = acc = 1e-7, ftol = 1.49012e-8, gtol = 0, factor = 100.
  lm.parameters.maxfev = 100;
  lm.parameters.xtol = 1e-7;
  lm.parameters.ftol = 1.49012e-8;
  lm.parameters.gtol = 0.0;
  lm.parameters.factor = 100.0;
  const auto info = lm.minimize(p);
  if (info < 1 || info > 4) ++m.fit_failures;
  const double ttx = (p[1] - kCrop / 2) * m.aspp, tty = (p[2] - kCrop / 2) * m.aspp;
  m.ttpsf.push_back(std::sqrt(ttx * ttx + tty * tty) * 1000.0);
}

AosatSummary AosatAccumulator::summary() const {
  const auto& m = *impl_;
  AosatSummary s;
  s.n_frames = m.frames;
  s.sdim = m.N;
  s.pupildiam_px = m.pupildiam;
  s.aspp_arcsec = m.aspp;
  if (m.frames == 0) return s;
  const double nf = static_cast<double>(m.frames);
  s.s_wf = m.sum_sr / nf;
  s.std_wf_nm = m.sum_std_nm / nf;
  std::tie(s.ttjit_wf_mas, s.ttq90_wf_mas) = jit_q90(m.ttilt);
  std::tie(s.ttjit_psf_mas, s.ttq90_psf_mas) = jit_q90(m.ttpsf);
  std::tie(s.unbiased.ttjit_wf_grad_mas, s.unbiased.ttq90_wf_grad_mas) = jit_q90(m.ttgrad);
  std::tie(s.unbiased.ttjit_wf_pistfree_mas, s.unbiased.ttq90_wf_pistfree_mas) = jit_q90(m.ttfree);
  std::tie(s.unbiased.ttjit_psf_circ_mas, s.unbiased.ttq90_psf_circ_mas) = jit_q90(m.ttcirc);
  s.gauss_fit_failures = m.fit_failures;
  const double nm = m.o.wavelength_m / (2 * kPi) / units::kNanometre, mas = m.to_mas();
  for (std::size_t f = 0; f < m.frags.size(); ++f) {
    AosatFragment a;
    a.pist_mean_nm = m.f_p[f].mean * nm, a.pist_std_nm = m.f_p[f].std() * nm;
    a.ttx_mean_mas = m.f_x[f].mean * mas, a.ttx_std_mas = m.f_x[f].std() * mas;
    a.tty_mean_mas = m.f_y[f].mean * mas, a.tty_std_mas = m.f_y[f].std() * mas;
    a.n_pixels = static_cast<int>(m.frags[f].idx.size());
    s.frg.push_back(a);
  }
  for (const auto& w : m.z_w) s.modes_mean_nm.push_back(w.mean), s.modes_std_nm.push_back(w.std());
  // s_psf: max of the long exposure over the max of the perfect PSF.
  s.s_psf = m.i_mean.maxCoeff() / m.peak0;
  // TVC: pixels of the fftshifted image in row-major order, stably sorted by radius from sdim/2.
  const int N = m.N;
  const double norm = m.i_mean.maxCoeff();  // max_no_cor: the mean non-coronagraphic PSF
  std::vector<int> order(static_cast<std::size_t>(N) * N);
  std::iota(order.begin(), order.end(), 0);
  auto r2 = [N](int q) {
    const long a = q / N - N / 2, b = q % N - N / 2;
    return a * a + b * b;
  };
  std::stable_sort(order.begin(), order.end(), [&](int p, int q) { return r2(p) < r2(q); });
  std::vector<double> rvec(order.size());
  for (std::size_t i = 0; i < order.size(); ++i) rvec[i] = std::sqrt(static_cast<double>(r2(order[i]))) * m.aspp;
  // Disc index of each (unshifted, column-major) pixel; -1 outside the disc.
  std::vector<int> in_disc(static_cast<std::size_t>(N) * N, -1);
  for (std::size_t q = 0; q < m.disc.size(); ++q) in_disc[static_cast<std::size_t>(m.disc[q])] = static_cast<int>(q);
  // M2, mean: the disc's arrays; mean empty: the all-pixel mean i_mean.
  auto value = [&](const std::vector<double>& M2, const std::vector<double>* mean, bool tvc, int q) {
    const int row = q / N, col = q % N;
    const int fr = (row + N / 2) % N, fc = (col + N / 2) % N;  // unshifted index of shifted (row, col)
    const std::size_t p = static_cast<std::size_t>(fr) + static_cast<std::size_t>(N) * fc;
    if (!tvc && !mean) return m.i_mean(fr, fc) / norm;
    const int d = in_disc[p];
    if (d < 0) throw NumericalError("AosatAccumulator::summary: TVC pixel outside the variance disc (internal)");
    return tvc ? 5.0 * std::sqrt(M2[static_cast<std::size_t>(d)] / nf) / norm : (*mean)[static_cast<std::size_t>(d)] / norm;
  };
  // Trailing rolling window over the sorted pixels, evaluated where numpy.interp needs it.
  auto curves = [&](const std::vector<double>& M2, const std::vector<double>* mean, AosatTvc& t) {
    for (int k = 0; k < kNSep; ++k) t.sepvec_arcsec.push_back(k * m.aspp);
    const double xmax = t.sepvec_arcsec.back();
    const std::size_t last = std::min(order.size(), static_cast<std::size_t>(std::upper_bound(rvec.begin(), rvec.end(), xmax) - rvec.begin()) + 1);
    const std::vector<double> xp(rvec.begin(), rvec.begin() + static_cast<long>(last));
    for (int kind = 0; kind < 2; ++kind) {
      std::vector<double> mean_v(last, kNan), min_v(last, kNan), max_v(last, kNan);
      for (std::size_t i = kWindow - 1; i < last; ++i) {
        double su = 0, mn = std::numeric_limits<double>::infinity(), mx = -mn;
        for (std::size_t w = i + 1 - kWindow; w <= i; ++w) {
          const double v = value(M2, mean, kind == 0, order[w]);
          su += v, mn = std::min(mn, v), mx = std::max(mx, v);
        }
        mean_v[i] = su / kWindow, min_v[i] = mn, max_v[i] = mx;
      }
      auto& om = kind == 0 ? t.tvc_ctrstmean : t.raw_ctrstmean;
      auto& on = kind == 0 ? t.tvc_ctrstmin : t.raw_ctrstmin;
      auto& ox = kind == 0 ? t.tvc_ctrstmax : t.raw_ctrstmax;
      for (double x : t.sepvec_arcsec) {
        om.push_back(numpy_interp(x, xp, mean_v));
        on.push_back(numpy_interp(x, xp, min_v));
        ox.push_back(numpy_interp(x, xp, max_v));
      }
    }
  };
  curves(m.i_m2, nullptr, s.tvc_nocor);
  curves(m.c_m2, &m.c_mean, s.tvc_icor);
  int corrlen = 0;
  for (const auto& tr : m.tracks) corrlen = std::max(corrlen, first_uncorrelated_lag(tr));
  s.tvc_nocor.estim_corr_time_ms = s.tvc_icor.estim_corr_time_ms = 1000.0 * corrlen / m.o.loop_hz;
  return s;
}

}  // namespace srtc::metrics
