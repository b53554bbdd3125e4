// Zernike polynomials: Noll indexing, closed forms, orthonormality over the disk.
#include "srtc/metrics/zernike.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "srtc/core/error.hpp"

namespace srtc::metrics {
namespace {

TEST(Zernike, NollIndexing) {
  const int expect[][3] = {{1, 0, 0}, {2, 1, 1}, {3, 1, 1}, {4, 2, 0}, {5, 2, 2}, {6, 2, 2}, {7, 3, 1},
                           {8, 3, 1}, {9, 3, 3}, {10, 3, 3}, {11, 4, 0}, {15, 4, 4}, {16, 5, 1}, {22, 6, 0}};
  for (const auto& e : expect) {
    int n, m;
    noll_to_nm(e[0], n, m);
    EXPECT_EQ(n, e[1]) << "j " << e[0];
    EXPECT_EQ(m, e[2]) << "j " << e[0];
  }
  int n, m;
  EXPECT_THROW(noll_to_nm(0, n, m), InvalidArgument);
}

TEST(Zernike, ClosedForms) {
  for (double rho : {0.0, 0.3, 0.9})
    for (double th : {0.1, 2.0}) {
      EXPECT_NEAR(zernike(1, rho, th), 1.0, 1e-14);
      EXPECT_NEAR(zernike(2, rho, th), 2.0 * rho * std::cos(th), 1e-14);
      EXPECT_NEAR(zernike(3, rho, th), 2.0 * rho * std::sin(th), 1e-14);
      EXPECT_NEAR(zernike(4, rho, th), std::sqrt(3.0) * (2.0 * rho * rho - 1.0), 1e-14);
      EXPECT_NEAR(zernike(5, rho, th), std::sqrt(6.0) * rho * rho * std::sin(2.0 * th), 1e-14);
      EXPECT_NEAR(zernike(8, rho, th), std::sqrt(8.0) * (3.0 * rho * rho * rho - 2.0 * rho) * std::cos(th), 1e-13);
      EXPECT_NEAR(zernike(11, rho, th), std::sqrt(5.0) * (6.0 * std::pow(rho, 4) - 6.0 * rho * rho + 1.0), 1e-13);
    }
}

TEST(Zernike, OrthonormalOverTheDisk) {
  // Pixelised disk of 256 px across: the sums over pixels approximate the disk integrals to
  // O(edge pixels / disk pixels) ~ 4 / 256 for the low orders.
  const geometry::SquareGrid grid{256, 1.0 / 128.0};
  const int nz = 15;
  std::vector<geometry::Map> z;
  for (int j = 1; j <= nz; ++j) z.push_back(zernike_map(j, grid, 1.0));
  const geometry::Map disk = (z[0] != 0.0).cast<double>();
  const double area = disk.sum();
  for (int i = 0; i < nz; ++i)
    for (int j = 0; j <= i; ++j)
      EXPECT_NEAR((z[i] * z[j]).sum() / area, i == j ? 1.0 : 0.0, 4.0 * 4.0 / 256.0) << i + 1 << "," << j + 1;
}

}  // namespace
}  // namespace srtc::metrics
