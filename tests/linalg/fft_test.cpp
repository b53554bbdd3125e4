// Tests of linalg/fft.hpp: FFTW transforms against a naive DFT, round trip and Parseval.
#include "srtc/linalg/fft.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <limits>
#include <numbers>
#include <random>
#include <utility>
#include <vector>

#include "srtc/core/error.hpp"

namespace srtc::linalg {
namespace {

/// Naive 2-D DFT of an n x n column-major array: X(u, v) = sum x(i, j) exp(-+2 pi i (u i + v j) / n).
std::vector<std::complex<double>> naive_dft(const std::complex<double>* x, int n, int sign) {
  std::vector<std::complex<double>> out(static_cast<std::size_t>(n) * n);
  for (int v = 0; v < n; ++v)
    for (int u = 0; u < n; ++u) {
      std::complex<double> s = 0;
      for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
          const double phase = sign * 2 * std::numbers::pi * double((u * i + v * j) % n) / n;
          s += x[i + n * j] * std::polar(1.0, phase);
        }
      out[u + n * v] = s;
    }
  return out;
}

/// FFT rounding error grows like eps log2(N) relative to the rms of the data (Gentleman &
/// Sande); a factor 5 margin.
template <class T>
double fft_tolerance(int n) {
  return 5.0 * std::numeric_limits<T>::epsilon() * std::log2(double(n) * n + 1) + std::numeric_limits<T>::epsilon();
}

class Fft2fTest : public ::testing::TestWithParam<int> {};

TEST_P(Fft2fTest, MatchesNaiveDftForwardAndBackwardOnABatch) {
  const int n = GetParam(), batch = 3;
  const std::size_t count = static_cast<std::size_t>(n) * n;
  std::mt19937 rng(1);
  std::normal_distribution<double> g;
  std::vector<std::complex<double>> x(count * batch);
  for (auto& v : x) v = {g(rng), g(rng)};
  for (auto dir : {FftDirection::kForward, FftDirection::kBackward}) {
    Fft2f fft(n, batch, dir, FftPlanning::kEstimate, 2);
    std::complex<float>* data = Fft2f::allocate(count * batch);
    for (std::size_t i = 0; i < x.size(); ++i) data[i] = std::complex<float>(x[i]);
    fft.execute(data);
    for (int b = 0; b < batch; ++b) {
      const auto ref = naive_dft(x.data() + b * count, n, dir == FftDirection::kForward ? -1 : +1);
      double err2 = 0, ref2 = 0;
      for (std::size_t i = 0; i < count; ++i) {
        err2 += std::norm(std::complex<double>(data[b * count + i]) - ref[i]);
        ref2 += std::norm(ref[i]);
      }
      EXPECT_LE(std::sqrt(err2 / ref2), fft_tolerance<float>(n)) << "batch " << b;
    }
    Fft2f::release(data);
  }
}

INSTANTIATE_TEST_SUITE_P(Sizes, Fft2fTest, ::testing::Values(1, 6, 8, 15));

TEST(Fft2f, RoundTripScalesByNSquaredAndParsevalHolds) {
  const int n = 64;
  const std::size_t count = static_cast<std::size_t>(n) * n;
  Fft2f forward(n, 1, FftDirection::kForward, FftPlanning::kMeasure, 2);
  Fft2f backward(n, 1, FftDirection::kBackward, FftPlanning::kMeasure, 2);
  std::complex<float>* data = Fft2f::allocate(count);
  std::mt19937 rng(2);
  std::normal_distribution<float> g;
  std::vector<std::complex<float>> x(count);
  double energy = 0;
  for (std::size_t i = 0; i < count; ++i) {
    x[i] = data[i] = {g(rng), g(rng)};
    energy += std::norm(std::complex<double>(x[i]));
  }
  forward.execute(data);
  // Parseval (unnormalised DFT): sum |X|^2 = N sum |x|^2 with N = n^2.
  double energy_f = 0;
  for (std::size_t i = 0; i < count; ++i) energy_f += std::norm(std::complex<double>(data[i]));
  EXPECT_NEAR(energy_f / (double(count) * energy), 1.0, 2 * fft_tolerance<float>(n));
  backward.execute(data);
  double err2 = 0;
  for (std::size_t i = 0; i < count; ++i)
    err2 += std::norm(std::complex<double>(data[i]) / double(count) - std::complex<double>(x[i]));
  EXPECT_LE(std::sqrt(err2 / energy), 2 * fft_tolerance<float>(n));
  Fft2f::release(data);
}

TEST(Fft2f, AllocateIsAlignedAndZeroed) {
  std::complex<float>* p = Fft2f::allocate(1000);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(p) % 64, 0u);
  for (int i = 0; i < 1000; ++i) EXPECT_EQ(p[i], std::complex<float>(0));
  Fft2f::release(p);
  EXPECT_THROW(Fft2f(0), InvalidArgument);
  EXPECT_THROW(Fft2f(8, 0), InvalidArgument);
}

TEST(Fft2d, MatchesNaiveDftAndRoundTrips) {
  const int n = 10;
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  Eigen::ArrayXXcd x(n, n);
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = {g(rng), g(rng)};
  Eigen::ArrayXXcd y = x;
  Fft2d forward(n, FftDirection::kForward);
  Fft2d backward(n, FftDirection::kBackward, FftPlanning::kMeasure, 1);
  forward.execute(y);
  const auto ref = naive_dft(x.data(), n, -1);
  const Eigen::Map<const Eigen::ArrayXXcd> r(ref.data(), n, n);
  EXPECT_LE(std::sqrt((y - r).abs2().sum() / r.abs2().sum()), fft_tolerance<double>(n) * 100);
  backward.execute(y);
  y /= double(n * n);
  EXPECT_LE(std::sqrt((y - x).abs2().sum() / x.abs2().sum()), fft_tolerance<double>(n) * 100);
  Eigen::ArrayXXcd wrong(n, n + 1);
  EXPECT_THROW(forward.execute(wrong), DimensionMismatch);
}

// The pruned transform of a zero-padded pupil (srtc analyze's PSFs) against the naive DFT and the
// full 2-D FFTs, float and double, both planner modes; the block may touch either edge.
TEST(PaddedFft2, EqualsTheFullTransformOfTheZeroPaddedArray) {
  const int n = 24;
  std::mt19937 rng(5);
  std::normal_distribution<double> g;
  for (const auto& [first, count] : {std::pair{7, 10}, std::pair{0, 5}, std::pair{20, 4}, std::pair{0, 24}}) {
    Eigen::ArrayXXcd x = Eigen::ArrayXXcd::Zero(n, n);
    for (int c = first; c < first + count; ++c)
      for (int r = 3; r < 19; ++r) x(r, c) = {g(rng), g(rng)};
    const auto ref = naive_dft(x.data(), n, -1);
    const Eigen::Map<const Eigen::ArrayXXcd> r(ref.data(), n, n);
    Eigen::ArrayXXcd full = x;
    Fft2d(n, FftDirection::kForward, FftPlanning::kEstimate, 1).execute(full);
    for (const auto planning : {FftPlanning::kEstimate, FftPlanning::kMeasure}) {
      PaddedFft2<double> d(n, first, count, planning, 1);
      for (int pass = 0; pass < 2; ++pass) {  // a second frame: zero() clears the first's output
        d.zero();
        for (int c = first; c < first + count; ++c)
          for (int rr = 0; rr < n; ++rr) d.data()[rr + n * c] = x(rr, c);
        d.execute();
        const Eigen::Map<const Eigen::ArrayXXcd> y(d.data(), n, n);
        EXPECT_LE(std::sqrt((y - r).abs2().sum() / r.abs2().sum()), fft_tolerance<double>(n) * 100) << first << " " << count;
        EXPECT_LE(std::sqrt((y - full).abs2().sum() / r.abs2().sum()), fft_tolerance<double>(n) * 100);
      }
      PaddedFft2<float> f(n, first, count, planning, 1);
      std::complex<float>* xf = Fft2f::allocate(std::size_t(n) * n);
      for (int i = 0; i < n * n; ++i) xf[i] = std::complex<float>(x.data()[i]);
      Fft2f(n, 1, FftDirection::kForward, planning, 1).execute(xf);
      f.zero();
      for (int c = first; c < first + count; ++c)
        for (int rr = 0; rr < n; ++rr) f.data()[rr + n * c] = std::complex<float>(x(rr, c));
      f.execute();
      double e2 = 0, e2full = 0;
      for (int i = 0; i < n * n; ++i) {
        e2 += std::norm(std::complex<double>(f.data()[i]) - ref[static_cast<std::size_t>(i)]);
        e2full += std::norm(std::complex<double>(f.data()[i]) - std::complex<double>(xf[i]));
      }
      Fft2f::release(xf);
      EXPECT_LE(std::sqrt(e2 / r.abs2().sum()), fft_tolerance<float>(n) * 10);
      EXPECT_LE(std::sqrt(e2full / r.abs2().sum()), fft_tolerance<float>(n) * 10);
    }
  }
  EXPECT_THROW(PaddedFft2<double>(8, 5, 4), InvalidArgument);
  EXPECT_THROW(PaddedFft2<float>(8, -1, 2), InvalidArgument);
  EXPECT_THROW(PaddedFft2<float>(8, 0, 0), InvalidArgument);
}

TEST(Fft, ShiftMovesZeroFrequencyToTheCentreAndBack) {
  Eigen::ArrayXXd a = Eigen::ArrayXXd::Zero(6, 6);
  a(0, 0) = 1.0;
  a(1, 0) = 2.0;
  fftshift_in_place(a);
  EXPECT_EQ(a(3, 3), 1.0);
  EXPECT_EQ(a(4, 3), 2.0);
  EXPECT_EQ(a.sum(), 3.0);
  fftshift_in_place(a);
  EXPECT_EQ(a(0, 0), 1.0);
  EXPECT_EQ(a(1, 0), 2.0);
}

}  // namespace
}  // namespace srtc::linalg
