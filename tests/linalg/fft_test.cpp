// Tests of linalg/fft.hpp: FFTW transforms against a naive DFT, round trip and Parseval.
#include "srtc/linalg/fft.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <limits>
#include <numbers>
#include <random>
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
