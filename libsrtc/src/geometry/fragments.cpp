// Pupil fragments: 4-connected components labelled in raster order, and their petals.
#include "srtc/geometry/fragments.hpp"

#include <algorithm>
#include <utility>

namespace srtc::geometry {

Eigen::ArrayXXi label_fragments(const Map& transmission, double threshold, int* n_labels) {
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

std::vector<int> fragment_petals(const Eigen::ArrayXXi& fragments, int n_fragments, const Eigen::ArrayXXi& petals) {
  std::vector<int> out(static_cast<std::size_t>(std::max(0, n_fragments)), 0);
  if (fragments.rows() != petals.rows() || fragments.cols() != petals.cols() || petals.size() == 0 || n_fragments <= 0)
    return out;
  const int n_petals = std::max(0, petals.maxCoeff());
  std::vector<long> count(static_cast<std::size_t>(n_fragments) * (n_petals + 1), 0);
  for (Eigen::Index i = 0; i < fragments.size(); ++i)
    if (fragments(i) > 0 && fragments(i) <= n_fragments && petals(i) > 0)
      ++count[static_cast<std::size_t>(fragments(i) - 1) * (n_petals + 1) + petals(i)];
  for (int f = 0; f < n_fragments; ++f) {
    long best = 0;
    for (int p = 1; p <= n_petals; ++p)
      if (count[static_cast<std::size_t>(f) * (n_petals + 1) + p] > best)
        best = count[static_cast<std::size_t>(f) * (n_petals + 1) + p], out[f] = p;
  }
  return out;
}

}  // namespace srtc::geometry
