#pragma once
// Virtual Fried DM (VDM): (n+1)^2 actuators at the subaperture corners of the PWFS grid with
// bilinear influence functions ("pyramidlets") on the pupil grid. VDM coefficients are metres of
// OPD at the actuator (the influence function peaks at 1 there).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/geometry/wfs_grid.hpp"

namespace srtc::dm {

struct VdmOptions {
  double push_amplitude_m = 50e-9;  ///< Push-pull amplitude for the interaction matrix [m OPD].
  /// An actuator is valid when sum(h_j * pupil) / sum(h_j) >= valid_threshold.
  double valid_threshold = 0.03;

  template <class V>
  void visit_fields(V& v) {
    v.field("push_amplitude_m", push_amplitude_m, "Push-pull amplitude for the interaction matrix [m OPD].");
    v.field("valid_threshold", valid_threshold, "Minimum overlap of an actuator influence function with the pupil.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

class VirtualDm {
 public:
  /// pupil: transmission on grid.pupil_grid() (decides which actuators are valid).
  VirtualDm(const geometry::WfsGrid& grid, const geometry::Map& pupil, const VdmOptions& options);

  const VdmOptions& options() const { return options_; }
  int n_side() const { return n_side_; }  ///< n_subapertures + 1.
  int n_actuators_total() const { return n_side_ * n_side_; }
  int n_valid() const { return static_cast<int>(valid_.size()); }
  /// Grid index (iy + n_side * ix) of each valid actuator, increasing.
  const std::vector<int>& valid_indices() const { return valid_; }
  /// Position of valid actuator j in the pupil frame [m].
  Eigen::Vector2d position_m(int j) const;
  /// (ix, iy) on the actuator grid of valid actuator j.
  Eigen::Vector2i grid_position(int j) const;
  /// Influence functions on the pupil grid: N_pix x n_valid, unit peak, no pupil weighting.
  const Eigen::SparseMatrix<double>& v2p() const { return v2p_; }
  /// Overlap sum(h_j pupil)/sum(h_j) of every valid actuator.
  const Eigen::VectorXd& overlap() const { return overlap_; }
  const geometry::SquareGrid& pupil_grid() const { return pupil_grid_; }

 private:
  VdmOptions options_;
  geometry::SquareGrid pupil_grid_;
  int n_side_ = 0;
  int pixels_per_subaperture_ = 0;
  double subaperture_m_ = 0;
  std::vector<int> valid_;
  Eigen::SparseMatrix<double> v2p_;
  Eigen::VectorXd overlap_;
};

}  // namespace srtc::dm
