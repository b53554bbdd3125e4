// Atmosphere and metrics per-frame cost at METIS-like pupil grids (libsrtc/doc/performance.md).
//   BM_AtmosphereSetup/n/layers : construction (stencil model + FFT initial screens) [one-off]
//   BM_AtmosphereFrame/n/layers : advance() + opd() of one 1 kHz frame, median profile winds
//   BM_MetricsAdd/n/psf         : MetricsAccumulator::add() of one residual (PSF FFT included)
#include <benchmark/benchmark.h>

#include <cmath>

#include "srtc/atmos/atmosphere.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"

namespace {
/// Span of the simulated pupil grid [m] (the PWFS's 40 m square).
constexpr double kSpan_m = 40.0;
constexpr double kFrame_s = 1e-3;  // 1 kHz loop

srtc::atmos::AtmosphereOptions options(int layers) {
  srtc::atmos::AtmosphereOptions o;
  o.n_layers = layers;
  return o;
}

void BM_AtmosphereSetup(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const srtc::geometry::SquareGrid grid{n, kSpan_m / n};
  for (auto _ : state) {
    srtc::atmos::Atmosphere atm(options(static_cast<int>(state.range(1))), grid, kFrame_s);
    benchmark::DoNotOptimize(&atm);
  }
}
BENCHMARK(BM_AtmosphereSetup)->Args({180, 35})->Args({360, 10})->Unit(benchmark::kSecond)->Iterations(1);

void BM_AtmosphereFrame(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const srtc::geometry::SquareGrid grid{n, kSpan_m / n};
  srtc::atmos::Atmosphere atm(options(static_cast<int>(state.range(1))), grid, kFrame_s);
  srtc::geometry::Map m(n, n);
  for (auto _ : state) {
    atm.advance();
    atm.opd(m);
    benchmark::DoNotOptimize(m.data());
  }
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_AtmosphereFrame)->Args({180, 35})->Args({180, 10})->Args({360, 35})->Unit(benchmark::kMillisecond);

void BM_MetricsAdd(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const srtc::geometry::SquareGrid grid{n, kSpan_m / n};
  srtc::geometry::Map pupil(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      const double r = std::hypot(grid.x_m(ix), grid.y_m(iy));
      pupil(iy, ix) = (r < 19.5 && r > 5.5 && std::abs(grid.x_m(ix)) > 0.3) ? 1.0 : 0.0;
    }
  srtc::metrics::MetricsOptions o;
  o.psf_size = static_cast<int>(state.range(1));
  srtc::metrics::MetricsAccumulator acc(o, grid, pupil);
  acc.reserve(1 << 20);
  srtc::geometry::Map res(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) res(iy, ix) = 1e-7 * std::sin(0.3 * ix) * std::cos(0.2 * iy);
  for (auto _ : state) acc.add(res);
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_MetricsAdd)->Args({180, 512})->Args({360, 1024})->Unit(benchmark::kMillisecond);

}  // namespace
