#pragma once
// Pupil fragments and petals: the one labelling of srtc and its mapping to the petal numbering.
//
// Two numberings of the same six pieces of the ELT pupil exist, for two readers:
//   * fragment labels (label_fragments): the 4-connected components of (transmission >= threshold)
//     numbered 1..n in raster order of their first pixel, FITS order (rows y outer, columns x
//     inner), i.e. scipy.ndimage.label on an array [y, x]. This is AOSAT's order: the metrics
//     (metrics::MetricsAccumulator, the AOSAT block) report fragments in it. It depends on the
//     pupil's rotation (which petal is met first changes with the angle).
//   * petal labels (geometry::ElPupil::petal_labels): 1..n_petals by the sector between spiders
//     that holds the pixel's direction, counted from the first spider (pupil_model.md). The sheet
//     (summary.txt/json, petals.fits, the plots) numbers petals in this order; it turns with the
//     pupil.
// fragment_petals is the mapping between them: fragment f -> the petal label most of its pixels
// carry. On the ELT pupil sampled finer than the spider width it is a bijection at every angle
// (tests/geometry/fragments_test.cpp), and each fragment's pixels all carry its petal.
#include <vector>

#include <Eigen/Core>

#include "srtc/geometry/grid.hpp"

namespace srtc::geometry {

/// 4-connected components of (transmission >= threshold) (a NaN is outside): 0 outside, labels
/// 1..n in raster order of their first pixel (see above). n through n_labels when given.
Eigen::ArrayXXi label_fragments(const Map& transmission, double threshold, int* n_labels = nullptr);

/// For each fragment label f = 1..n_fragments of `fragments` (label_fragments), the petal label
/// (0 outside, 1..n) that most of its pixels carry in `petals` (same size): element f - 1. 0 when
/// none carries a petal, or when the sizes differ. Ties go to the lower petal label.
std::vector<int> fragment_petals(const Eigen::ArrayXXi& fragments, int n_fragments, const Eigen::ArrayXXi& petals);

}  // namespace srtc::geometry
