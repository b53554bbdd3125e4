// `srtc analyze` per-frame cost (issue 12: a 60,000-frame 180 x 180 cube at 512 x 512 PSF sampling
// in minutes; libsrtc/doc/performance.md): MetricsAccumulator::add with the AOSAT block, as the
// command runs it (single-threaded FFTs, the block on a second thread), and serially.
// Frames: 64 random residual screens (tip-tilt + smooth low-order terms + pixel noise, ~100 nm
// rms) on a 180-px annular pupil, cycled; the cost does not depend on the values except through
// the Gaussian fit's iterations, which these frames exercise as real residuals do.
// Counter ms_per_frame (wall clock); numerically also the minutes for the 60,000 frames.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <random>
#include <vector>

#include "srtc/metrics/metrics_accumulator.hpp"

namespace {

constexpr int kPupilPx = 180;
constexpr double kPixel_m = 39.0 / kPupilPx;

srtc::geometry::Map annulus(const srtc::geometry::SquareGrid& g) {
  srtc::geometry::Map t(g.n, g.n);
  for (int ix = 0; ix < g.n; ++ix)
    for (int iy = 0; iy < g.n; ++iy) {
      const double r = std::hypot(g.x_m(ix), g.y_m(iy));
      t(iy, ix) = (r <= 19.5 && r >= 5.5) ? 1.0 : 0.0;
    }
  return t;
}

std::vector<srtc::geometry::Map> screens(const srtc::geometry::SquareGrid& g, int count) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  std::vector<srtc::geometry::Map> out;
  for (int k = 0; k < count; ++k) {
    const double tx = 3e-9 * n01(rng), ty = 3e-9 * n01(rng), a = 40e-9 * n01(rng), b = 40e-9 * n01(rng);
    srtc::geometry::Map w(g.n, g.n);
    for (int ix = 0; ix < g.n; ++ix)
      for (int iy = 0; iy < g.n; ++iy) {
        const double x = g.x_m(ix) / 19.5, y = g.y_m(iy) / 19.5;
        w(iy, ix) = tx * g.x_m(ix) + ty * g.y_m(iy) + a * (2 * (x * x + y * y) - 1) + b * (x * x - y * y) + 60e-9 * n01(rng);
      }
    out.push_back(std::move(w));
  }
  return out;
}

// Args: PSF side, AOSAT block concurrent (1) or serial (0).
void BM_AnalyzeFrame(benchmark::State& state) {
  using namespace srtc;
  const geometry::SquareGrid grid{kPupilPx, kPixel_m};
  metrics::MetricsOptions o;
  o.psf_size = static_cast<int>(state.range(0));
  o.aosat = true;
  o.aosat_concurrent = state.range(1) != 0;
  o.fft_threads = 1;
  metrics::MetricsAccumulator acc(o, grid, annulus(grid));
  const auto frames = screens(grid, 64);
  acc.reserve(1 << 20);
  std::size_t k = 0;
  const auto start = std::chrono::steady_clock::now();
  for (auto _ : state) acc.add(frames[k++ % frames.size()]);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  state.counters["ms_per_frame"] = benchmark::Counter(ms, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_AnalyzeFrame)->Args({512, 1})->Args({512, 0})->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3.0);

}  // namespace
