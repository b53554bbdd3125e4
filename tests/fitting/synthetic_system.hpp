#pragma once
// A small, self-contained AO geometry for the fitting and CM tests (independent of the geometry,
// dm and wfs implementations, so the fitting algebra is tested on its own):
//  - pupil: annulus (outer radius r_out, inner r_in) with 6 spiders at 30 + k 60 deg, sampled with
//    sub-pixel coverage (6-fold symmetric, like the ELT pupil);
//  - "M4": actuators on a hexagonal lattice (6-fold symmetric), Gaussian influence functions with
//    the coupling of dm::M4Options at one pitch, OPD = 2 x surface;
//  - VDM: square Fried grid, bilinear influence functions, kept where they overlap the envelope;
//  - a KL-like basis: eigenvectors of an isotropic exponential covariance of the actuators.
#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <cmath>
#include <numbers>
#include <vector>

#include "srtc/geometry/grid.hpp"
#include "srtc/geometry/misregistration.hpp"

namespace srtc::testing_fit {

struct SyntheticSystem {
  geometry::SquareGrid grid{56, 0.1};
  double r_out_m = 2.5;
  double r_in_m = 0.6;
  double spider_width_m = 0.1;
  double pitch_m = 0.5;          ///< M4 lattice pitch.
  double coupling = 0.2;         ///< IF value at one pitch.
  double support_pitches = 2.5;  ///< IF truncation radius.
  double vdm_pitch_m = 0.4;
  Eigen::MatrixX2d act;          ///< M4 actuator positions (M4 frame).
  Eigen::MatrixX2d vdm;          ///< Kept VDM actuator positions (PWFS frame).

  explicit SyntheticSystem(double pixel_m = 0.1, int n = 56, double r_out = 2.5, double r_in = 0.6,
                           double vdm_pitch = 0.4, double spider_width = 0.1) {
    grid = {n, pixel_m};
    r_out_m = r_out;
    r_in_m = r_in;
    vdm_pitch_m = vdm_pitch;
    spider_width_m = spider_width;
    std::vector<Eigen::Vector2d> pts;
    const int k = static_cast<int>(std::ceil(r_out_m / pitch_m)) + 2;
    for (int i = -k; i <= k; ++i)
      for (int j = -k; j <= k; ++j) {
        const Eigen::Vector2d p = pitch_m * (i * Eigen::Vector2d(1, 0) + j * Eigen::Vector2d(0.5, std::sqrt(3.0) / 2));
        if (p.norm() < r_out_m + 0.3 * pitch_m && p.norm() > r_in_m - 0.3 * pitch_m) pts.push_back(p);
      }
    act.resize(pts.size(), 2);
    for (size_t i = 0; i < pts.size(); ++i) act.row(i) = pts[i].transpose();
    // VDM actuators: square grid of vdm_pitch_m centred on the origin, kept when they overlap the annulus.
    pts.clear();
    const int m = static_cast<int>(std::ceil((r_out_m + vdm_pitch_m) / vdm_pitch_m));
    for (int ix = -m; ix <= m; ++ix)
      for (int iy = -m; iy <= m; ++iy) {
        const Eigen::Vector2d p(ix * vdm_pitch_m, iy * vdm_pitch_m);
        if (p.norm() < r_out_m + 0.7 * vdm_pitch_m && p.norm() > r_in_m - 0.7 * vdm_pitch_m) pts.push_back(p);
      }
    vdm.resize(pts.size(), 2);
    for (size_t i = 0; i < pts.size(); ++i) vdm.row(i) = pts[i].transpose();
  }
  int n_act() const { return static_cast<int>(act.rows()); }
  int n_vdm() const { return static_cast<int>(vdm.rows()); }
  Eigen::Index n_pix() const { return grid.size(); }

  static Eigen::Vector2d rotate(const Eigen::Vector2d& p, double deg) {
    const double t = deg * std::numbers::pi / 180;
    return {std::cos(t) * p.x() - std::sin(t) * p.y(), std::sin(t) * p.x() + std::cos(t) * p.y()};
  }
  static Eigen::Vector2d misregister(const Eigen::Vector2d& p, const geometry::Misregistration& m) {
    const Eigen::Vector2d q(m.magnification_x * p.x(), m.magnification_y * p.y());
    return rotate(q, m.rotation_deg) + Eigen::Vector2d(m.shift_x_m, m.shift_y_m);
  }

  /// Pupil transmission at rotation deg, N_pix (sub-pixel coverage, 4 x 4 samples per pixel).
  Eigen::VectorXd pupil(double rotation_deg, bool spiders = true) const {
    constexpr int kSub = 4;
    Eigen::VectorXd w(n_pix());
    for (int ix = 0; ix < grid.n; ++ix)
      for (int iy = 0; iy < grid.n; ++iy) {
        int inside = 0;
        for (int sx = 0; sx < kSub; ++sx)
          for (int sy = 0; sy < kSub; ++sy) {
            const Eigen::Vector2d p(grid.x_m(ix) + ((sx + 0.5) / kSub - 0.5) * grid.pixel_m,
                                    grid.y_m(iy) + ((sy + 0.5) / kSub - 0.5) * grid.pixel_m);
            const double r = p.norm();
            bool in = r <= r_out_m && r >= r_in_m;
            if (in && spiders)
              for (int a = 0; a < 6; ++a) {
                const Eigen::Vector2d d = rotate({1, 0}, 30 + 60 * a + rotation_deg);
                const double along = p.dot(d), across = std::abs(-p.x() * d.y() + p.y() * d.x());
                if (along > 0 && across < spider_width_m / 2) in = false;
              }
            inside += in;
          }
        w[grid.index(ix, iy)] = double(inside) / (kSub * kSub);
      }
    return w;
  }

  /// c2p: N_pix x n_act, OPD (2 x surface) per metre of command, for rotation and mis-registration.
  Eigen::SparseMatrix<double> c2p(double rotation_deg, const geometry::Misregistration& m = {}) const {
    const double sigma2 = pitch_m * pitch_m / (2 * std::log(1 / coupling));
    const double rmax = support_pitches * pitch_m;
    std::vector<Eigen::Triplet<double>> t;
    for (int a = 0; a < n_act(); ++a) {
      const Eigen::Vector2d p = misregister(rotate(act.row(a).transpose(), rotation_deg), m);
      for (int ix = 0; ix < grid.n; ++ix) {
        const double dx = grid.x_m(ix) - p.x();
        if (std::abs(dx) > rmax) continue;
        for (int iy = 0; iy < grid.n; ++iy) {
          const double dy = grid.y_m(iy) - p.y();
          const double r2 = dx * dx + dy * dy;
          if (r2 <= rmax * rmax) t.emplace_back(grid.index(ix, iy), a, 2 * std::exp(-r2 / (2 * sigma2)));
        }
      }
    }
    Eigen::SparseMatrix<double> s(n_pix(), n_act());
    s.setFromTriplets(t.begin(), t.end());
    return s;
  }

  /// Bilinear VDM influence at offset d from the actuator.
  double vdm_if(const Eigen::Vector2d& d) const {
    const double ax = 1 - std::abs(d.x()) / vdm_pitch_m, ay = 1 - std::abs(d.y()) / vdm_pitch_m;
    return (ax > 0 && ay > 0) ? ax * ay : 0.0;
  }
  Eigen::SparseMatrix<double> v2p() const {
    std::vector<Eigen::Triplet<double>> t;
    for (int j = 0; j < n_vdm(); ++j)
      for (int ix = 0; ix < grid.n; ++ix)
        for (int iy = 0; iy < grid.n; ++iy) {
          const double v = vdm_if(Eigen::Vector2d(grid.x_m(ix), grid.y_m(iy)) - vdm.row(j).transpose());
          if (v > 0) t.emplace_back(grid.index(ix, iy), j, v);
        }
    Eigen::SparseMatrix<double> s(n_pix(), n_vdm());
    s.setFromTriplets(t.begin(), t.end());
    return s;
  }

  /// KL-like basis: eigenvectors of C(a, b) = exp(-|p_a - p_b| / l) (isotropic, so the span and the
  /// variances are invariant under the 60-degree lattice permutation). Full set, decreasing variance.
  void kl_basis(Eigen::MatrixXd& m2c, Eigen::VectorXd& lambda, double l_m = 2.0) const {
    Eigen::MatrixXd c(n_act(), n_act());
    for (int a = 0; a < n_act(); ++a)
      for (int b = 0; b < n_act(); ++b) c(a, b) = std::exp(-(act.row(a) - act.row(b)).norm() / l_m);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(c);
    m2c = es.eigenvectors().rowwise().reverse();
    lambda = es.eigenvalues().reverse();
  }

  /// Permutation of a rotation by 60 deg: actuator a moves to the position of actuator perm[a].
  std::vector<int> perm60() const {
    std::vector<int> perm(n_act(), -1);
    for (int a = 0; a < n_act(); ++a) {
      const Eigen::Vector2d q = rotate(act.row(a).transpose(), 60);
      for (int b = 0; b < n_act(); ++b)
        if ((act.row(b).transpose() - q).norm() < 1e-9) perm[a] = b;
    }
    return perm;
  }

  /// OPD of M4 command c at point q (rotation 0, registered).
  double opd_at(const Eigen::VectorXd& c, const Eigen::Vector2d& q) const {
    const double sigma2 = pitch_m * pitch_m / (2 * std::log(1 / coupling));
    const double rmax = support_pitches * pitch_m;
    double v = 0;
    for (int a = 0; a < n_act(); ++a) {
      const double r2 = (q - act.row(a).transpose()).squaredNorm();
      if (r2 <= rmax * rmax) v += c[a] * 2 * std::exp(-r2 / (2 * sigma2));
    }
    return v;
  }
};

}  // namespace srtc::testing_fit
