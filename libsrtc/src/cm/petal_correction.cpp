// Per-angle petal-piston sensing (srtc/cm/petal_correction.hpp).
#include "srtc/cm/petal_correction.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/shape.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::cm {

PetalModel::PetalModel(const geometry::PupilOptions& pupil0, const wfs::PyramidOptions& wfs, wfs::BoolMap valid,
                       double push_m, PetalModes modes)
    : pupil0_(pupil0), wfs_(wfs), valid_(std::move(valid)), push_m_(push_m), modes_(modes) {
  if (modes_ == PetalModes::kNone) throw InvalidArgument("PetalModel: petal modes 'none' (no correction) has no model");
  if (!(push_m_ > 0)) throw InvalidArgument(expected_got("PetalModel push_m", "> 0", std::to_string(push_m_)));
  wfs_.noise.enabled = false;
  const geometry::SquareGrid grid = geometry::WfsGrid(wfs_.grid).pupil_grid();
  n_petals_ = geometry::ElPupil(pupil0_).petal_labels(grid).maxCoeff();
  if (n_petals_ < 1) throw InvalidArgument("PetalModel: the pupil has no petals on the PWFS grid");
}

PetalSensing PetalModel::sense(double rotation_deg) const {
  const geometry::SquareGrid grid = geometry::WfsGrid(wfs_.grid).pupil_grid();
  const geometry::ElPupil pupil = geometry::ElPupil(pupil0_).rotated(rotation_deg);
  const Eigen::ArrayXXi labels = pupil.petal_labels(grid);
  wfs::PyramidWfs pwfs(pupil.sample(grid), wfs_);
  pwfs.set_valid_subapertures(valid_);
  const int per = modes_ == PetalModes::kPistonTipTilt ? 3 : 1;
  PetalSensing out;
  out.im.resize(pwfs.n_signals(), n_unknowns());
  out.maps = Eigen::MatrixXd::Zero(grid.size(), n_unknowns());
  for (int k = 0; k < n_petals_; ++k) {
    // Piston, then (optionally) tip and tilt centred and scaled to unit rms on the petal.
    double n = 0, sx = 0, sy = 0;
    for (int ix = 0; ix < grid.n; ++ix)
      for (int iy = 0; iy < grid.n; ++iy)
        if (labels(iy, ix) == k + 1) n += 1, sx += grid.x_m(ix), sy += grid.y_m(iy);
    const double cx = n > 0 ? sx / n : 0, cy = n > 0 ? sy / n : 0;
    double vx = 0, vy = 0;
    for (int ix = 0; ix < grid.n; ++ix)
      for (int iy = 0; iy < grid.n; ++iy)
        if (labels(iy, ix) == k + 1) vx += std::pow(grid.x_m(ix) - cx, 2), vy += std::pow(grid.y_m(iy) - cy, 2);
    const double rx = n > 0 && vx > 0 ? std::sqrt(vx / n) : 1, ry = n > 0 && vy > 0 ? std::sqrt(vy / n) : 1;
    for (int m = 0; m < per; ++m) {
      geometry::Map map = geometry::Map::Zero(grid.n, grid.n);
      for (int ix = 0; ix < grid.n; ++ix)
        for (int iy = 0; iy < grid.n; ++iy)
          if (labels(iy, ix) == k + 1)
            map(iy, ix) = m == 0 ? 1.0 : (m == 1 ? (grid.x_m(ix) - cx) / rx : (grid.y_m(iy) - cy) / ry);
      const int col = per * k + m;
      out.maps.col(col) = Eigen::Map<const Eigen::VectorXd>(map.data(), map.size());
      const geometry::Map plus = push_m_ * map, minus = -push_m_ * map;
      out.im.col(col) =
          (pwfs.signals(pwfs.detector_image(plus)) - pwfs.signals(pwfs.detector_image(minus))) / (2.0 * push_m_);
    }
  }
  return out;
}

Eigen::MatrixXd petal_estimator(const Eigen::MatrixXf& v2s, const Eigen::MatrixXf& s2v_t, const Eigen::MatrixXd& p,
                                const PetalPrior& prior) {
  const Eigen::Index ns = v2s.rows(), nv = v2s.cols();
  check_shape("petal_estimator s2v^T", s2v_t.rows(), s2v_t.cols(), ns, nv, " (as v2s)");
  if (p.rows() != ns || prior.noise_variance.size() != ns)
    throw DimensionMismatch(expected_got("petal_estimator P rows and noise variance", std::to_string(ns) + " signals",
                                         std::to_string(p.rows()) + " and " + std::to_string(prior.noise_variance.size())));
  if (!(prior.noise_variance.array() > 0).all())
    throw InvalidArgument("petal_estimator: the noise variance must be > 0 for every signal");
  if (!(prior.petal_variance_m2 > 0) || !(prior.alpha >= 0))
    throw InvalidArgument(expected_got("petal_estimator prior", "petal variance > 0 and alpha >= 0",
                                       std::to_string(prior.petal_variance_m2) + " and " + std::to_string(prior.alpha)));
  // P^T C^-1 (n_petals x n_signals).
  const Eigen::MatrixXd ptci = (p.array().colwise() / prior.noise_variance.array()).matrix().transpose();
  const Eigen::MatrixXf ptci_f = ptci.cast<float>();
  const Eigen::MatrixXf ptciv = linalg::multiply(ptci_f, v2s);              // P^T C^-1 V, n_petals x n_vdm
  const Eigen::MatrixXf t = linalg::multiply(ptciv, s2v_t, false, true);    // P^T C^-1 V s2v, n_petals x n_signals
  const Eigen::MatrixXd s2vp = linalg::multiply(s2v_t, p.cast<float>(), true, false).cast<double>();  // s2v P
  Eigen::MatrixXd s = ptci * p - ptciv.cast<double>() * s2vp;
  s.diagonal().array() += prior.alpha / prior.petal_variance_m2;
  s = 0.5 * (s + s.transpose()).eval();
  const Eigen::LLT<Eigen::MatrixXd> llt(s);
  if (llt.info() != Eigen::Success)
    throw NumericalError("petal correction: S = P^T C^-1 (I - V s2v) P + alpha/sigma_p^2 I is not positive definite");
  return llt.solve(ptci - t.cast<double>());
}

void apply_petal_correction(const Eigen::MatrixXd& p2m, const Eigen::MatrixXd& p, const Eigen::MatrixXd& s2p,
                            Eigen::MatrixXf& s2m) {
  if (p2m.rows() != s2m.rows() || p.rows() != s2m.cols() || s2p.cols() != s2m.cols() || p2m.cols() != p.cols() ||
      s2p.rows() != p.cols())
    throw DimensionMismatch(expected_got("apply_petal_correction", "p2m n_modes x n_petals, P n_signals x n_petals, "
                                         "s2p n_petals x n_signals for s2m " + shape_text(s2m.rows(), s2m.cols()),
                                         shape_text(p2m.rows(), p2m.cols()) + ", " + shape_text(p.rows(), p.cols()) + ", " +
                                             shape_text(s2p.rows(), s2p.cols())));
  const Eigen::MatrixXf u = (p2m - linalg::multiply(s2m, p.cast<float>()).cast<double>()).cast<float>();  // n_modes x n_petals
  const Eigen::MatrixXf sf = s2p.cast<float>();
  linalg::gemm(1.0f, u, false, sf, false, 1.0f, s2m);
}

}  // namespace srtc::cm
