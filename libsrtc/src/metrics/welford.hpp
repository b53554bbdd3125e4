#pragma once
// Welford's running mean and population variance of a scalar (internal to the metrics module):
//   mean_n = mean_{n-1} + (x - mean_{n-1}) / n,  M2_n = M2_{n-1} + (x - mean_{n-1}) (x - mean_n),
//   std = sqrt(M2 / n).
#include <algorithm>
#include <cmath>

namespace srtc::metrics::detail {

struct Welford {
  long n = 0;
  double mean = 0.0, m2 = 0.0;
  void add(double x) {
    ++n;
    const double d = x - mean;
    mean += d / static_cast<double>(n);
    m2 += d * (x - mean);
  }
  double std() const { return n > 0 ? std::sqrt(std::max(0.0, m2 / static_cast<double>(n))) : 0.0; }
};

}  // namespace srtc::metrics::detail
