// Strip screens: long runs against the von Karman variance and structure function (across the
// strip and along it, up to many L0: no periodicity), with tolerances from the scatter of
// independent blocks of the run; the FFT + subharmonics screen's small-scale statistics.
#include "srtc/atmos/phase_screen.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"

namespace srtc::atmos {
namespace {
// Test geometry (scale free: L0 = 20 pixels so that a short strip spans many L0).
constexpr int kWidth = 48;
constexpr double kPixel_m = 0.25;
constexpr double kL0_m = 5.0;
constexpr double kR0_m = 0.5;
constexpr int kBlocks = 16;       // independent blocks of the run
constexpr int kBlockRows = 640;   // 160 m = 32 L0 each: blocks are nearly independent
constexpr double kSigmas = 4.0;   // tolerance in standard errors of the block mean

struct Estimate {
  double mean = 0.0, se = 0.0;
};
Estimate block_stats(const std::vector<double>& v) {
  Estimate e;
  for (double x : v) e.mean += x;
  e.mean /= v.size();
  double s = 0.0;
  for (double x : v) s += (x - e.mean) * (x - e.mean);
  e.se = std::sqrt(s / (v.size() - 1) / v.size());
  return e;
}

TEST(PhaseScreen, LongStripMatchesVonKarman) {
  auto model = std::make_shared<ScreenExtension>(kWidth, kPixel_m, kL0_m, 2, 64);
  const int n_rows = model->depth() + 2;
  InfinitePhaseScreen scr(model, n_rows, kR0_m, 42);
  // Run the strip and keep it (rows in order of generation; row i+1 is one pixel further).
  const int total = kBlocks * kBlockRows;
  Eigen::ArrayXXd run(kWidth, total);
  for (int i = 0; i < total; ++i) {
    scr.add_row();
    run.col(i) = Eigen::Map<const Eigen::ArrayXd>(scr.row(scr.first_row()), kWidth);
  }
  const std::vector<int> lags_across = {1, 2, 4, 8, 16, 32};
  const std::vector<int> lags_along = {1, 2, 4, 8, 16, 32, 64, 128, 320};
  std::vector<std::vector<double>> d_across(lags_across.size()), d_along(lags_along.size());
  std::vector<double> var;
  for (int b = 0; b < kBlocks; ++b) {
    const auto blk = run.middleCols(b * kBlockRows, kBlockRows);
    var.push_back((blk - blk.mean()).square().mean());
    for (std::size_t l = 0; l < lags_across.size(); ++l) {
      const int d = lags_across[l];
      d_across[l].push_back((blk.topRows(kWidth - d) - blk.bottomRows(kWidth - d)).square().mean());
    }
  }
  for (std::size_t l = 0; l < lags_along.size(); ++l) {
    const int d = lags_along[l];
    // Along the run: pairs (i, i + d) with i in block b (pairs may straddle blocks).
    for (int b = 0; b < kBlocks; ++b) {
      const int n = std::min(kBlockRows, total - d - b * kBlockRows);
      if (n < kBlockRows / 2) continue;
      d_along[l].push_back((run.middleCols(b * kBlockRows, n) - run.middleCols(b * kBlockRows + d, n)).square().mean());
    }
  }
  // Variance about the block mean: E = C(0) - var(block mean), var(block mean) ~ Phi(0) / A
  // (the integral of C over the plane is the PSD at f = 0; A = block area, >> L0^2).
  const Estimate v = block_stats(var);
  const double c0 = von_karman_covariance(0.0, kR0_m, kL0_m);
  const double area = kWidth * kPixel_m * kBlockRows * kPixel_m;
  EXPECT_NEAR(v.mean, c0 - von_karman_psd(0.0, kR0_m, kL0_m) / area, kSigmas * v.se) << "variance, se " << v.se;
  for (std::size_t l = 0; l < lags_across.size(); ++l) {
    const Estimate e = block_stats(d_across[l]);
    const double th = von_karman_structure_function(lags_across[l] * kPixel_m, kR0_m, kL0_m);
    EXPECT_NEAR(e.mean, th, kSigmas * e.se) << "across, lag " << lags_across[l] << " px, se/th " << e.se / th;
  }
  for (std::size_t l = 0; l < lags_along.size(); ++l) {
    const Estimate e = block_stats(d_along[l]);
    const double th = von_karman_structure_function(lags_along[l] * kPixel_m, kR0_m, kL0_m);
    EXPECT_NEAR(e.mean, th, kSigmas * e.se) << "along, lag " << lags_along[l] << " px, se/th " << e.se / th;
  }
}

TEST(PhaseScreen, FftScreenSmallScalesMatchVonKarman) {
  const int n = 256;
  std::mt19937_64 rng(7);
  std::vector<std::vector<double>> d(3);
  const std::vector<int> lags = {1, 4, 16};
  for (int rep = 0; rep < 4; ++rep) {
    Eigen::ArrayXXd a, b;
    fft_phase_screen_pair(n, kPixel_m, kR0_m, kL0_m, 3, rng, a, b);
    for (const auto* s : {&a, &b})
      for (int q = 0; q < 4; ++q) {  // 4 independent-ish quadrants of 128 x 128 px
        const auto blk = s->block((q % 2) * n / 2, (q / 2) * n / 2, n / 2, n / 2);
        for (std::size_t l = 0; l < lags.size(); ++l) {
          const int k = lags[l];
          d[l].push_back((blk.leftCols(n / 2 - k) - blk.rightCols(n / 2 - k)).square().mean());
        }
      }
  }
  // The expected structure function of this generator along x: the same sum over the FFT
  // frequencies and the subharmonics, D(r) = 2 sum_k Phi(f_k) df_k^2 (1 - cos(2 pi f_kx r)).
  // (It lacks the power beyond Nyquist, so it is below the continuous von Karman D at 1 px.)
  const double df = 1.0 / (n * kPixel_m);
  for (std::size_t l = 0; l < lags.size(); ++l) {
    const double r = lags[l] * kPixel_m;
    double th = 0.0;
    for (int kx = -n / 2; kx < n / 2; ++kx)
      for (int ky = -n / 2; ky < n / 2; ++ky)
        if (kx != 0 || ky != 0)
          th += 2.0 * von_karman_psd(df * std::hypot(kx, ky), kR0_m, kL0_m) * df * df * (1.0 - std::cos(2.0 * M_PI * kx * df * r));
    for (int p = 1; p <= 3; ++p) {
      const double dfp = df / std::pow(3.0, p);
      for (int i = -1; i <= 1; ++i)
        for (int j = -1; j <= 1; ++j)
          if (i != 0 || j != 0)
            th += 2.0 * von_karman_psd(dfp * std::hypot(i, j), kR0_m, kL0_m) * dfp * dfp * (1.0 - std::cos(2.0 * M_PI * i * dfp * r));
    }
    const Estimate e = block_stats(d[l]);
    EXPECT_NEAR(e.mean, th, kSigmas * e.se) << "lag " << lags[l];
    EXPECT_LT(th, von_karman_structure_function(r, kR0_m, kL0_m));
  }
}

TEST(PhaseScreen, RejectsBadArguments) {
  EXPECT_THROW(ScreenExtension(1, kPixel_m, kL0_m), InvalidArgument);
  auto model = std::make_shared<ScreenExtension>(8, kPixel_m, kL0_m, 2, 8);
  EXPECT_THROW(InfinitePhaseScreen(model, model->depth(), kR0_m, 1), InvalidArgument);
}

}  // namespace
}  // namespace srtc::atmos
