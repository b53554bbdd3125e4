#include "srtc/metrics/zernike.hpp"

#include <cmath>
#include <string>

#include "srtc/core/error.hpp"

namespace srtc::metrics {

void noll_to_nm(int j, int& n, int& m) {
  if (j < 1) throw InvalidArgument(expected_got("Noll index j", ">= 1", std::to_string(j)));
  n = 0;
  while ((n + 1) * (n + 2) / 2 < j) ++n;
  // Within order n the indices run from n(n+1)/2 + 1; |m| takes the values of parity n in
  // increasing order, each (m != 0) twice.
  const int k = j - n * (n + 1) / 2 - 1;  // 0 .. n
  m = (n % 2 == 0) ? 2 * ((k + 1) / 2) : 2 * (k / 2) + 1;
}

double zernike(int j, double rho, double theta_rad) {
  int n = 0, m = 0;
  noll_to_nm(j, n, m);
  // R_n^m(rho) = sum_s (-1)^s (n-s)! / (s! ((n+m)/2-s)! ((n-m)/2-s)!) rho^(n-2s)
  double r = 0.0;
  for (int s = 0; s <= (n - m) / 2; ++s) {
    const double c = std::tgamma(n - s + 1.0) /
                     (std::tgamma(s + 1.0) * std::tgamma((n + m) / 2 - s + 1.0) * std::tgamma((n - m) / 2 - s + 1.0));
    r += (s % 2 ? -c : c) * std::pow(rho, n - 2 * s);
  }
  if (m == 0) return std::sqrt(n + 1.0) * r;
  const double a = std::sqrt(2.0 * (n + 1.0)) * r;
  return (j % 2 == 0) ? a * std::cos(m * theta_rad) : a * std::sin(m * theta_rad);
}

geometry::Map zernike_map(int j, const geometry::SquareGrid& grid, double radius_m, bool clip_outside) {
  if (!(radius_m > 0.0)) throw InvalidArgument(expected_got("zernike_map radius_m", "> 0", std::to_string(radius_m)));
  geometry::Map z(grid.n, grid.n);
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const double x = grid.x_m(ix) / radius_m, y = grid.y_m(iy) / radius_m;
      const double rho = std::hypot(x, y);
      z(iy, ix) = (clip_outside && rho > 1.0) ? 0.0 : zernike(j, rho, std::atan2(y, x));
    }
  return z;
}

}  // namespace srtc::metrics
