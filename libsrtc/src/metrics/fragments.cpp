// Pupil fragments: 4-connected components labelled in raster order.
#include <vector>

#include "srtc/metrics/metrics_accumulator.hpp"

namespace srtc::metrics {

Eigen::ArrayXXi label_fragments(const geometry::Map& transmission, double threshold, int* n_labels) {
  const Eigen::Index ny = transmission.rows(), nx = transmission.cols();
  Eigen::ArrayXXi labels = Eigen::ArrayXXi::Zero(ny, nx);
  int next = 0;
  std::vector<std::pair<Eigen::Index, Eigen::Index>> stack;
  // Raster (FITS) order: y rows outer, x inner; a label is assigned at the first pixel met.
  for (Eigen::Index iy = 0; iy < ny; ++iy)
    for (Eigen::Index ix = 0; ix < nx; ++ix) {
      if (labels(iy, ix) != 0 || !(transmission(iy, ix) >= threshold)) continue;
      labels(iy, ix) = ++next;
      stack.assign(1, {iy, ix});
      while (!stack.empty()) {
        const auto [y, x] = stack.back();
        stack.pop_back();
        const Eigen::Index nb[4][2] = {{y - 1, x}, {y + 1, x}, {y, x - 1}, {y, x + 1}};
        for (const auto& q : nb) {
          if (q[0] < 0 || q[0] >= ny || q[1] < 0 || q[1] >= nx) continue;
          if (labels(q[0], q[1]) != 0 || !(transmission(q[0], q[1]) >= threshold)) continue;
          labels(q[0], q[1]) = next;
          stack.push_back({q[0], q[1]});
        }
      }
    }
  if (n_labels) *n_labels = next;
  return labels;
}

}  // namespace srtc::metrics
