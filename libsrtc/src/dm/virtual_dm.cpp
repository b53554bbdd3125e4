// Virtual Fried DM: bilinear influence functions at the subaperture corners.
//   h_a(x, y) = max(0, 1 - |x - x_a| / d) * max(0, 1 - |y - y_a| / d),  d = subaperture size,
//   x_a = -span/2 + ix d (ix = 0..n), sampled at the pupil-grid pixel centres.
#include "srtc/dm/virtual_dm.hpp"

#include <cmath>

#include "srtc/core/error.hpp"

namespace srtc::dm {

void VdmOptions::validate(Problems& problems, const std::string& path) const {
  check_greater(problems, join_path(path, "push_amplitude_m"), push_amplitude_m, 0.0);
  check_range(problems, join_path(path, "valid_threshold"), valid_threshold, 0.0, 1.0);
}

namespace {
// Pixels (first index, weights) of the 1-D hat function centred at x_a with half-width d.
void hat_1d(const geometry::SquareGrid& g, double x_a, double d, int& first, std::vector<double>& w) {
  const double centre_index = x_a / g.pixel_m + 0.5 * (g.n - 1);
  const double half = d / g.pixel_m;
  first = std::max(0, static_cast<int>(std::floor(centre_index - half)));
  const int last = std::min(g.n - 1, static_cast<int>(std::ceil(centre_index + half)));
  w.clear();
  for (int i = first; i <= last; ++i) w.push_back(std::max(0.0, 1.0 - std::abs(g.x_m(i) - x_a) / d));
}
}  // namespace

VirtualDm::VirtualDm(const geometry::WfsGrid& grid, const geometry::Map& pupil, const VdmOptions& options)
    : options_(options) {
  Problems problems;
  options_.validate(problems, "vdm");
  problems.throw_if_any("vdm options");
  pupil_grid_ = grid.pupil_grid();
  n_side_ = grid.n_subapertures() + 1;
  pixels_per_subaperture_ = grid.options().pixels_per_subaperture;
  subaperture_m_ = grid.subaperture_m();
  if (pupil.rows() != pupil_grid_.n || pupil.cols() != pupil_grid_.n)
    throw DimensionMismatch(expected_got("VDM pupil map", std::to_string(pupil_grid_.n) + " x " + std::to_string(pupil_grid_.n),
                                         std::to_string(pupil.rows()) + " x " + std::to_string(pupil.cols()),
                                         "sample the pupil on WfsGrid::pupil_grid()"));
  const double d = subaperture_m_;
  const double x0 = -0.5 * grid.options().grid_span_m;
  // 1-D hats per actuator column/row (same along x and y).
  std::vector<int> first(n_side_);
  std::vector<std::vector<double>> w(n_side_);
  for (int k = 0; k < n_side_; ++k) hat_1d(pupil_grid_, x0 + k * d, d, first[k], w[k]);

  std::vector<Eigen::Triplet<double>> triplets;
  std::vector<double> overlap;
  int col = 0;
  for (int ix = 0; ix < n_side_; ++ix) {
    for (int iy = 0; iy < n_side_; ++iy) {
      double sum_h = 0, sum_hp = 0;
      for (std::size_t a = 0; a < w[ix].size(); ++a)
        for (std::size_t b = 0; b < w[iy].size(); ++b) {
          const double h = w[ix][a] * w[iy][b];
          sum_h += h;
          sum_hp += h * pupil(first[iy] + int(b), first[ix] + int(a));
        }
      const double ov = sum_h > 0 ? sum_hp / sum_h : 0.0;
      if (!(ov >= options_.valid_threshold) || sum_h == 0) continue;
      valid_.push_back(iy + n_side_ * ix);
      overlap.push_back(ov);
      for (std::size_t a = 0; a < w[ix].size(); ++a)
        for (std::size_t b = 0; b < w[iy].size(); ++b) {
          const double h = w[ix][a] * w[iy][b];
          if (h > 0) triplets.emplace_back(pupil_grid_.index(first[ix] + int(a), first[iy] + int(b)), col, h);
        }
      ++col;
    }
  }
  v2p_.resize(pupil_grid_.size(), col);
  v2p_.setFromTriplets(triplets.begin(), triplets.end());
  overlap_ = Eigen::Map<const Eigen::VectorXd>(overlap.data(), Eigen::Index(overlap.size()));
}

Eigen::Vector2i VirtualDm::grid_position(int j) const {
  const int g = valid_.at(std::size_t(j));
  return {g / n_side_, g % n_side_};
}

Eigen::Vector2d VirtualDm::position_m(int j) const {
  const Eigen::Vector2i q = grid_position(j);
  const double x0 = -0.5 * pupil_grid_.span_m();
  return {x0 + q.x() * subaperture_m_, x0 + q.y() * subaperture_m_};
}

}  // namespace srtc::dm
