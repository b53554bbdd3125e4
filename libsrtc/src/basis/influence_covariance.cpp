#include "srtc/basis/influence_covariance.hpp"

#include <cmath>
#include <unordered_map>
#include <vector>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/fft.hpp"

namespace srtc::basis {
namespace {

double opd_per_phase2() {
  const double s = units::kR0ReferenceWavelength_m / (2.0 * units::kPi);
  return s * s;
}

void check(const Eigen::SparseMatrix<double>& c2p, const geometry::SquareGrid& grid, const geometry::Map& pupil,
           double r0_m, double L0_m) {
  if (pupil.rows() != grid.n || pupil.cols() != grid.n)
    throw DimensionMismatch(expected_got("pupil map", std::to_string(grid.n) + " x " + std::to_string(grid.n),
                                         std::to_string(pupil.rows()) + " x " + std::to_string(pupil.cols())));
  if (c2p.rows() != grid.size())
    throw DimensionMismatch(expected_got("c2p rows", std::to_string(grid.size()) + " (grid pixels)",
                                         std::to_string(c2p.rows())));
  if (!(r0_m > 0.0) || !(L0_m > 0.0))
    throw InvalidArgument(expected_got("r0_m, L0_m", "> 0", value_text(r0_m) + ", " + value_text(L0_m)));
  if (!(pupil.sum() > 0.0)) throw InvalidArgument(expected_got("pupil", "non-zero transmission", "all zero"));
}

// HHt = M - b a^T - a b^T + (w^T C w) a a^T, with M = (WH)^T C (WH), b = (WH)^T C w.
void remove_piston(Eigen::MatrixXd& hht, const Eigen::VectorXd& a, const Eigen::VectorXd& b, double wcw) {
  hht.noalias() -= b * a.transpose();
  hht.noalias() -= a * b.transpose();
  hht.noalias() += wcw * (a * a.transpose());
}

}  // namespace

InfluenceCovariance influence_covariance(const Eigen::SparseMatrix<double>& c2p, const geometry::SquareGrid& grid,
                                         const geometry::Map& pupil, double r0_m, double L0_m) {
  check(c2p, grid, pupil, r0_m, L0_m);
  Timer timer;
  const int n = grid.n;
  // Linear (not circular) convolution of n x n maps needs at least 2n - 1 points per side.
  const int nf = 2 * n;
  const double to_opd = opd_per_phase2();
  const Eigen::Map<const Eigen::VectorXd> w(pupil.data(), pupil.size());
  const double sum_w = w.sum();

  // Kernel spectrum: k(d) = C_phi(|d| pixel) at wrapped offsets, FFT -> real (k is even).
  Eigen::ArrayXXcd kernel(nf, nf);
  for (int ix = 0; ix < nf; ++ix) {
    const int dx = ix < nf / 2 ? ix : ix - nf;
    for (int iy = 0; iy < nf; ++iy) {
      const int dy = iy < nf / 2 ? iy : iy - nf;
      const double r = grid.pixel_m * std::sqrt(double(dx) * dx + double(dy) * dy);
      kernel(iy, ix) = to_opd * atmos::von_karman_covariance(r, r0_m, L0_m);
    }
  }
  linalg::Fft2d forward(nf, linalg::FftDirection::kForward);
  linalg::Fft2d backward(nf, linalg::FftDirection::kBackward);
  forward.execute(kernel);
  // Unnormalised transforms: forward then backward multiplies by nf^2; fold 1/nf^2 into the kernel.
  const Eigen::ArrayXXd kspec = kernel.real() / (double(nf) * nf);
  kernel.resize(0, 0);

  Eigen::ArrayXXcd buf(nf, nf);
  // Convolves up to two real n x n maps (given as pixel vectors) with the kernel.
  auto convolve = [&](const Eigen::VectorXd& u, const Eigen::VectorXd* v, Eigen::VectorXd& cu, Eigen::VectorXd* cv) {
    buf.setZero();
    for (int ix = 0; ix < n; ++ix)
      for (int iy = 0; iy < n; ++iy) {
        const Eigen::Index p = grid.index(ix, iy);
        buf(iy, ix) = std::complex<double>(u(p), v ? (*v)(p) : 0.0);
      }
    forward.execute(buf);
    buf *= kspec;
    backward.execute(buf);
    for (int ix = 0; ix < n; ++ix)
      for (int iy = 0; iy < n; ++iy) {
        const Eigen::Index p = grid.index(ix, iy);
        cu(p) = buf(iy, ix).real();
        if (cv) (*cv)(p) = buf(iy, ix).imag();
      }
  };

  const Eigen::SparseMatrix<double> wh = w.asDiagonal() * c2p;  // W H
  const Eigen::Index n_act = c2p.cols(), npix = grid.size();
  // Visible columns (some overlap with the pupil); the others contribute nothing.
  std::vector<Eigen::Index> visible;
  for (Eigen::Index j = 0; j < n_act; ++j)
    if (wh.col(j).norm() > 0.0) visible.push_back(j);

  InfluenceCovariance out;
  out.hht_m2 = Eigen::MatrixXd::Zero(n_act, n_act);
  Eigen::VectorXd u(npix), v(npix), cu(npix), cv(npix);
  for (std::size_t k = 0; k < visible.size(); k += 2) {
    const Eigen::Index j0 = visible[k];
    const bool pair = k + 1 < visible.size();
    u = wh.col(j0);
    if (pair) v = wh.col(visible[k + 1]);
    convolve(u, pair ? &v : nullptr, cu, pair ? &cv : nullptr);
    out.hht_m2.col(j0).noalias() = wh.transpose() * cu;
    if (pair) out.hht_m2.col(visible[k + 1]).noalias() = wh.transpose() * cv;
  }
  // Symmetrise (the FFT leaves rounding-level asymmetry).
  out.hht_m2 = 0.5 * (out.hht_m2 + out.hht_m2.transpose()).eval();

  // Piston: z = C w, b = (WH)^T z, a = H^T w / sum(w).
  Eigen::VectorXd z(npix);
  convolve(Eigen::VectorXd(w), nullptr, z, nullptr);
  const Eigen::VectorXd b = wh.transpose() * z;
  const Eigen::VectorXd a = (c2p.transpose() * w) / sum_w;
  const double wcw = w.dot(z);
  remove_piston(out.hht_m2, a, b, wcw);
  const double c0 = to_opd * atmos::von_karman_covariance(0.0, r0_m, L0_m);
  out.pupil_variance_m2 = c0 - wcw / (sum_w * sum_w);
  out.time_s = timer.elapsed_s();
  return out;
}

InfluenceCovariance influence_covariance_direct(const Eigen::SparseMatrix<double>& c2p,
                                                const geometry::SquareGrid& grid, const geometry::Map& pupil,
                                                double r0_m, double L0_m) {
  check(c2p, grid, pupil, r0_m, L0_m);
  Timer timer;
  const double to_opd = opd_per_phase2();
  const Eigen::Map<const Eigen::VectorXd> w(pupil.data(), pupil.size());
  std::vector<Eigen::Index> pix;
  std::vector<Eigen::Vector2d> xy;
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy)
      if (pupil(iy, ix) > 0.0) {
        pix.push_back(grid.index(ix, iy));
        xy.emplace_back(grid.x_m(ix), grid.y_m(iy));
      }
  const Eigen::Index np = Eigen::Index(pix.size());
  Eigen::MatrixXd c(np, np);
  for (Eigen::Index j = 0; j < np; ++j)
    for (Eigen::Index i = j; i < np; ++i) c(i, j) = c(j, i) = to_opd * atmos::von_karman_covariance((xy[i] - xy[j]).norm(), r0_m, L0_m);
  // G = W H - w a^T restricted to the pupil pixels.
  const Eigen::MatrixXd h = Eigen::MatrixXd(c2p);
  const Eigen::VectorXd a = (h.transpose() * w) / w.sum();
  Eigen::MatrixXd g(np, c2p.cols());
  Eigen::VectorXd wp(np);
  for (Eigen::Index i = 0; i < np; ++i) {
    wp(i) = w(pix[i]);
    g.row(i) = w(pix[i]) * h.row(pix[i]) - w(pix[i]) * a.transpose();
  }
  InfluenceCovariance out;
  out.hht_m2 = g.transpose() * (c * g);
  const double sum_w = wp.sum();
  out.pupil_variance_m2 = c(0, 0) - wp.dot(c * wp) / (sum_w * sum_w);
  out.time_s = timer.elapsed_s();
  return out;
}

}  // namespace srtc::basis
