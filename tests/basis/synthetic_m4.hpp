#pragma once
// A small synthetic M4 for the basis tests (no dependency on the dm/geometry implementations):
// an annular pupil with 6 spiders at 30 + k 60 deg cut into 6 petals, actuators on a square
// lattice with Gaussian influence functions (coupling 0.2 at one pitch, OPD = 2 x surface), and a
// thin-plate stiffness per petal, K = k_plate (Dxx^T Dxx + Dyy^T Dyy + 2 Dxy^T Dxy) (second
// differences within a petal; null space = piston, tip, tilt of each petal, as a free plate).
#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <cmath>
#include <map>
#include <vector>

#include "srtc/basis/kl_basis.hpp"
#include "srtc/core/error.hpp"

namespace srtc::testing_basis {

struct SyntheticM4 {
  basis::KlInputs inputs;
  Eigen::MatrixX2d positions;
  std::vector<int> petal;
  double pitch_m = 0.5;
};

inline int sector_of(double x, double y) {  // petal 1..6 centred on 0, 60, ... deg
  double a = std::atan2(y, x) * 180.0 / M_PI + 30.0;
  if (a < 0) a += 360.0;
  return int(a / 60.0) % 6 + 1;
}

inline SyntheticM4 make_synthetic_m4(int n_pix = 40, double pixel_m = 0.125, double r_out = 2.3, double r_in = 0.6,
                                     double spider_m = 0.15) {
  SyntheticM4 s;
  auto& in = s.inputs;
  in.grid = {n_pix, pixel_m};
  in.pupil = geometry::Map::Zero(n_pix, n_pix);
  in.petal_labels = Eigen::ArrayXXi::Zero(n_pix, n_pix);
  const int ss = 4;  // supersampling for fractional transmission
  for (int ix = 0; ix < n_pix; ++ix)
    for (int iy = 0; iy < n_pix; ++iy) {
      double acc = 0;
      for (int a = 0; a < ss; ++a)
        for (int b = 0; b < ss; ++b) {
          const double x = in.grid.x_m(ix) + ((a + 0.5) / ss - 0.5) * pixel_m;
          const double y = in.grid.y_m(iy) + ((b + 0.5) / ss - 0.5) * pixel_m;
          const double r = std::hypot(x, y);
          bool on = r < r_out && r > r_in;
          for (int k = 0; k < 6 && on; ++k) {
            const double t = (30.0 + 60.0 * k) * M_PI / 180.0;
            const double along = x * std::cos(t) + y * std::sin(t), across = -x * std::sin(t) + y * std::cos(t);
            if (along > 0 && std::abs(across) < spider_m / 2) on = false;
          }
          acc += on;
        }
      in.pupil(iy, ix) = acc / (ss * ss);
      if (in.pupil(iy, ix) >= 0.5) in.petal_labels(iy, ix) = sector_of(in.grid.x_m(ix), in.grid.y_m(iy));
    }
  // Actuators: square lattice, radius < r_out + pitch / 2.
  std::vector<Eigen::Vector2d> pos;
  std::map<std::pair<int, int>, int> node;
  const int m = int(std::ceil((r_out + s.pitch_m) / s.pitch_m));
  for (int i = -m; i <= m; ++i)
    for (int j = -m; j <= m; ++j) {
      const Eigen::Vector2d p((i + 0.5) * s.pitch_m, (j + 0.5) * s.pitch_m);
      if (p.norm() < r_out + 0.5 * s.pitch_m && p.norm() > r_in - 0.5 * s.pitch_m) {
        node[{i, j}] = int(pos.size());
        pos.push_back(p);
        s.petal.push_back(sector_of(p.x(), p.y()));
      }
    }
  const int na = int(pos.size());
  s.positions.resize(na, 2);
  for (int a = 0; a < na; ++a) s.positions.row(a) = pos[a].transpose();
  const double coupling = 0.2, support = 2.5 * s.pitch_m;
  std::vector<Eigen::Triplet<double>> t;
  for (int a = 0; a < na; ++a)
    for (int ix = 0; ix < n_pix; ++ix)
      for (int iy = 0; iy < n_pix; ++iy) {
        const double r = std::hypot(in.grid.x_m(ix) - pos[a].x(), in.grid.y_m(iy) - pos[a].y());
        if (r < support) t.emplace_back(in.grid.index(ix, iy), a, 2.0 * std::pow(coupling, (r / s.pitch_m) * (r / s.pitch_m)));
      }
  in.c2p.resize(in.grid.size(), na);
  in.c2p.setFromTriplets(t.begin(), t.end());
  // Thin-plate stiffness: D / p_shell^2 with D = E t^3 / (12 (1 - nu^2)) for the 1.95 mm Zerodur shell.
  const double d_plate = 90.3e9 * std::pow(1.95e-3, 3) / (12 * (1 - 0.243 * 0.243));
  const double k_plate = d_plate / (0.0315 * 0.0315);
  std::vector<Eigen::Triplet<double>> d;
  int row = 0;
  auto same = [&](int a, int b) { return s.petal[a] == s.petal[b]; };
  auto get = [&](int i, int j) { auto it = node.find({i, j}); return it == node.end() ? -1 : it->second; };
  for (const auto& [key, c] : node) {
    const auto [i, j] = key;
    const int xm = get(i - 1, j), xp = get(i + 1, j), ym = get(i, j - 1), yp = get(i, j + 1), xy = get(i + 1, j + 1);
    if (xm >= 0 && xp >= 0 && same(c, xm) && same(c, xp)) {
      d.emplace_back(row, xm, 1.0); d.emplace_back(row, c, -2.0); d.emplace_back(row, xp, 1.0); ++row;
    }
    if (ym >= 0 && yp >= 0 && same(c, ym) && same(c, yp)) {
      d.emplace_back(row, ym, 1.0); d.emplace_back(row, c, -2.0); d.emplace_back(row, yp, 1.0); ++row;
    }
    if (xp >= 0 && yp >= 0 && xy >= 0 && same(c, xp) && same(c, yp) && same(c, xy)) {
      const double r2 = std::sqrt(2.0);
      d.emplace_back(row, c, r2); d.emplace_back(row, xp, -r2); d.emplace_back(row, yp, -r2); d.emplace_back(row, xy, r2); ++row;
    }
  }
  Eigen::SparseMatrix<double> dm(row, na);
  dm.setFromTriplets(d.begin(), d.end());
  in.stiffness_n_per_m = k_plate * Eigen::SparseMatrix<double>(dm.transpose() * dm);
  return s;
}

}  // namespace srtc::testing_basis
