// Linear-algebra benchmarks: 4000^3 sgemm/dgemm through srtc::linalg::gemm and 2-D single
// precision in-place FFTs (2 threads, FFTW_MEASURE), the roofline figures of DESIGN.md section 5.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <cmath>
#include <complex>
#include <random>

#include "srtc/linalg/blas.hpp"
#include "srtc/linalg/fft.hpp"

namespace {

/// Square product size of the DESIGN.md section 5 reference figures.
constexpr int kGemmSize = 4000;
/// Thread count of the reference FFT figures (the development machine's 2 cores).
constexpr int kFftThreads = 2;

template <class T>
void BM_Gemm(benchmark::State& state) {
  using Matrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>;
  const int n = static_cast<int>(state.range(0));
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Matrix a(n, n), b(n, n), c(n, n);
  for (Eigen::Index i = 0; i < a.size(); ++i) a.data()[i] = static_cast<T>(u(rng));
  for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = static_cast<T>(u(rng));
  c.setZero();
  for (auto _ : state) {
    srtc::linalg::gemm(T(1), a, false, b, false, T(0), c);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  // 2 n^3 flop per product.
  const double flop = 2.0 * double(n) * n * n;
  state.counters["GFLOP/s"] =
      benchmark::Counter(flop * 1e-9 * state.iterations(), benchmark::Counter::kIsRate);
  const auto info = srtc::linalg::blas_info();
  state.SetLabel(info.kernel + ", " + std::to_string(info.n_threads) + " threads");
}
BENCHMARK(BM_Gemm<float>)->Name("sgemm")->Arg(kGemmSize)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Gemm<double>)->Name("dgemm")->Arg(kGemmSize)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Fft2f(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  srtc::linalg::Fft2f fft(n, 1, srtc::linalg::FftDirection::kForward, srtc::linalg::FftPlanning::kMeasure,
                          kFftThreads);
  const std::size_t count = static_cast<std::size_t>(n) * n;
  std::complex<float>* data = srtc::linalg::Fft2f::allocate(count);
  std::mt19937 rng(2);
  std::normal_distribution<float> g;
  for (std::size_t i = 0; i < count; ++i) data[i] = {g(rng), g(rng)};
  for (auto _ : state) {
    fft.execute(data);
    benchmark::DoNotOptimize(data);
    benchmark::ClobberMemory();
  }
  srtc::linalg::Fft2f::release(data);
  // Conventional FFT flop count 5 N log2 N with N = n^2 points.
  const double points = double(n) * n;
  const double flop = 5.0 * points * std::log2(points);
  state.counters["GFLOP/s"] =
      benchmark::Counter(flop * 1e-9 * state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Fft2f)
    ->Name("fft2f_inplace_2threads")
    ->Arg(256)
    ->Arg(384)
    ->Arg(512)
    ->Arg(768)
    ->Arg(1024)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
