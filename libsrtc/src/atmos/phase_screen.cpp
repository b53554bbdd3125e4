#include "srtc/atmos/phase_screen.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <complex>
#include <string>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/fft.hpp"

namespace srtc::atmos {
namespace {
// Relative diagonal jitter added when a covariance is numerically semi-definite (round-off on a
// matrix whose entries are ~C(0)): a few hundred ulps of C(0).
constexpr double kJitter = 1e-12;
// Subharmonic levels used for the first rows of a strip (Lane et al. 1992: 3 levels recover the
// von Karman low-order statistics to a few percent).
constexpr int kSubharmonicLevels = 3;

int next_pow2(int n) {
  int m = 1;
  while (m < n) m *= 2;
  return m;
}

// Lower Cholesky factor of a symmetric semi-definite matrix: LLT with jitter, else eigenvalues
// clipped at zero (B = V sqrt(max(lambda, 0)), B B^T = the clipped matrix).
Eigen::MatrixXd sqrt_factor(const Eigen::MatrixXd& s) {
  const double scale = s.diagonal().cwiseAbs().maxCoeff();
  Eigen::MatrixXd j = s;
  j.diagonal().array() += kJitter * scale;
  Eigen::LLT<Eigen::MatrixXd> llt(j);
  if (llt.info() == Eigen::Success) return llt.matrixL();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(s);
  return es.eigenvectors() * es.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
}
}  // namespace

ScreenExtension::ScreenExtension(int width_px, double pixel_m, double L0_m, int full_rows, int max_depth_px)
    : width_(width_px), pixel_m_(pixel_m), L0_m_(L0_m) {
  if (width_px < 2) throw InvalidArgument(expected_got("ScreenExtension width_px", ">= 2", std::to_string(width_px)));
  if (!(pixel_m > 0.0) || !(L0_m > 0.0))
    throw InvalidArgument(expected_got("ScreenExtension pixel_m and L0_m", "> 0",
                                       std::to_string(pixel_m) + ", " + std::to_string(L0_m)));
  if (full_rows < 1) throw InvalidArgument(expected_got("ScreenExtension full_rows", ">= 1", std::to_string(full_rows)));
  // Stencil: rows 1..full_rows entirely; rows full_rows * 2^k every 2^k columns (+ last column).
  for (int d = 1; d <= full_rows; ++d)
    for (int j = 0; j < width_px; ++j) stencil_.push_back({d, j});
  depth_ = full_rows;
  for (int stride = 2; full_rows * stride <= max_depth_px; stride *= 2) {
    const int d = full_rows * stride;
    for (int j = 0; j < width_px; j += stride) stencil_.push_back({d, j});
    if ((width_px - 1) % stride != 0) stencil_.push_back({d, width_px - 1});
    depth_ = d;
  }
  // Covariance table T(dr, dc) = C(pixel sqrt(dr^2 + dc^2)), r0 = 1 m.
  const int nr = depth_ + 1;
  Eigen::MatrixXd t(nr, width_px);
  for (int dc = 0; dc < width_px; ++dc)
    for (int dr = 0; dr < nr; ++dr) t(dr, dc) = von_karman_covariance(pixel_m * std::hypot(dr, dc), 1.0, L0_m);
  const Eigen::Index nz = static_cast<Eigen::Index>(stencil_.size());
  Eigen::MatrixXd czz(nz, nz), czx(nz, width_px), cxx(width_px, width_px);
  for (Eigen::Index b = 0; b < nz; ++b) {
    for (Eigen::Index a = 0; a < nz; ++a)
      czz(a, b) = t(std::abs(stencil_[a].row_offset - stencil_[b].row_offset), std::abs(stencil_[a].col - stencil_[b].col));
  }
  for (int j = 0; j < width_px; ++j) {
    for (Eigen::Index a = 0; a < nz; ++a) czx(a, j) = t(stencil_[a].row_offset, std::abs(stencil_[a].col - j));
    for (int i = 0; i < width_px; ++i) cxx(i, j) = t(0, std::abs(i - j));
  }
  czz.diagonal().array() += kJitter * t(0, 0);
  Eigen::LLT<Eigen::MatrixXd> llt(czz);
  if (llt.info() != Eigen::Success)
    throw NumericalError("ScreenExtension: the stencil covariance is not positive definite (width " +
                         std::to_string(width_px) + ", pixel " + std::to_string(pixel_m) +
                         " m); hint: reduce stencil_full_rows or the stencil depth");
  const Eigen::MatrixXd y = llt.matrixL().solve(czx);  // L^-1 C_zx
  a_ = llt.matrixU().solve(y).transpose();             // C_xz C_zz^-1
  b_ = sqrt_factor(cxx - y.transpose() * y);           // C_xx - C_xz C_zz^-1 C_zx
}

InfinitePhaseScreen::InfinitePhaseScreen(std::shared_ptr<const ScreenExtension> model, int n_rows, double r0_m,
                                         std::uint64_t seed)
    : model_(std::move(model)), n_rows_(n_rows), r0_m_(r0_m), scale_(std::pow(r0_m, -5.0 / 6.0)), rng_(seed) {
  if (!model_) throw InvalidArgument("InfinitePhaseScreen: null model");
  if (n_rows <= model_->depth())
    throw InvalidArgument(expected_got("InfinitePhaseScreen n_rows", "> stencil depth " + std::to_string(model_->depth()),
                                       std::to_string(n_rows)));
  if (!(r0_m > 0.0)) throw InvalidArgument(expected_got("InfinitePhaseScreen r0_m", "> 0", std::to_string(r0_m)));
  const int w = model_->width();
  // The FFT rows only seed the extension (all of them are replaced below): a period of at least
  // 1.5 times the strip width keeps the seed's correlations across the strip close to von Karman.
  const int m = next_pow2(std::max((3 * w + 1) / 2, n_rows));
  Eigen::ArrayXXd sa, sb;
  fft_phase_screen_pair(m, model_->pixel_m(), r0_m, model_->L0_m(), kSubharmonicLevels, rng_, sa, sb);
  buf_ = sa.block(0, 0, w, n_rows);
  z_.resize(static_cast<Eigen::Index>(model_->stencil().size()));
  g_.resize(w);
  x_.resize(w);
  // The FFT screen lacks the power beyond Nyquist (its D(1 px) is ~15 % low); replace every row
  // by extension rows, which have the point statistics of the continuous field, then re-index
  // so that the valid rows are again 0 .. n_rows-1.
  for (int i = 0; i < n_rows; ++i) add_row();
  k_min_ = 0;
}

void InfinitePhaseScreen::add_row() noexcept {
  const long k_new = k_min_ - 1;
  const auto& st = model_->stencil();
  for (std::size_t s = 0; s < st.size(); ++s) z_[static_cast<Eigen::Index>(s)] = buf_(st[s].col, slot(k_new + st[s].row_offset));
  for (Eigen::Index i = 0; i < g_.size(); ++i) g_[i] = scale_ * normal_(rng_);
  x_.noalias() = model_->a() * z_;
  x_.noalias() += model_->b() * g_;
  buf_.col(slot(k_new)) = x_.array();
  k_min_ = k_new;
}

void fft_phase_screen_pair(int n, double pixel_m, double r0_m, double L0_m, int subharmonic_levels,
                           std::mt19937_64& rng, Eigen::ArrayXXd& screen_a, Eigen::ArrayXXd& screen_b) {
  if (n < 2 || n % 2 != 0) throw InvalidArgument(expected_got("fft_phase_screen_pair n", "even >= 2", std::to_string(n)));
  std::normal_distribution<double> normal;
  const double df = 1.0 / (n * pixel_m);
  const double two_pi = 2.0 * units::kPi;
  // psi = sum_k c_k exp(2 pi i f_k . r), c_k = sqrt(Phi(f_k)) df (g1 + i g2): Re and Im are two
  // independent screens of covariance sum_k Phi(f_k) df^2 cos(2 pi f_k . dr).
  Eigen::ArrayXXcd psi(n, n);
  for (int kx = 0; kx < n; ++kx)
    for (int ky = 0; ky < n; ++ky) {
      const double fx = (kx < n / 2 ? kx : kx - n) * df, fy = (ky < n / 2 ? ky : ky - n) * df;
      const double amp = (kx == 0 && ky == 0) ? 0.0 : std::sqrt(von_karman_psd(std::hypot(fx, fy), r0_m, L0_m)) * df;
      const double g1 = normal(rng), g2 = normal(rng);
      psi(ky, kx) = std::complex<double>(amp * g1, amp * g2);
    }
  linalg::Fft2d(n, linalg::FftDirection::kBackward).execute(psi);
  // Subharmonics: level p covers the central FFT cell with a 3 x 3 grid of spacing df / 3^p.
  Eigen::ArrayXXcd sh = Eigen::ArrayXXcd::Zero(n, n);
  Eigen::ArrayXcd ex(n), ey(n);
  for (int p = 1; p <= subharmonic_levels; ++p) {
    const double dfp = df / std::pow(3.0, p);
    for (int i = -1; i <= 1; ++i)
      for (int j = -1; j <= 1; ++j) {
        if (i == 0 && j == 0) continue;
        const double fx = i * dfp, fy = j * dfp;
        const double amp = std::sqrt(von_karman_psd(std::hypot(fx, fy), r0_m, L0_m)) * dfp;
        const std::complex<double> c(amp * normal(rng), amp * normal(rng));
        for (int q = 0; q < n; ++q) {
          ex[q] = std::polar(1.0, two_pi * fx * q * pixel_m);
          ey[q] = std::polar(1.0, two_pi * fy * q * pixel_m);
        }
        for (int ix = 0; ix < n; ++ix) sh.col(ix) += c * ex[ix] * ey;
      }
  }
  sh -= sh.mean();
  psi += sh;
  screen_a = psi.real();
  screen_b = psi.imag();
}

}  // namespace srtc::atmos
