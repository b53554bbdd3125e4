// Geometry and M4 operator construction at full METIS scale (libsrtc/doc/performance.md).
//   BM_PupilSample/n        : ElPupil::sample on an n x n grid over 40 m (180 = METIS p = 2)
//   BM_PupilConstruct       : building the 798-segment pupil (lattice, polygons, ordering)
//   BM_VirtualDm/p          : VDM v2p for 90 x 90 subapertures, p pixels each
//   BM_M4Construct          : default M4 (5352 actuators): layout + thin-plate stiffness
//   BM_M4C2p/n              : c2p on an n x n pupil grid with a generic mis-registration
#include <benchmark/benchmark.h>

#include "srtc/dm/m4.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"

namespace {
/// Span of the PWFS pupil grid [m] (METIS baseline).
constexpr double kSpan_m = 40.0;

void BM_PupilSample(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const srtc::geometry::ElPupil pupil{srtc::geometry::PupilOptions{}};
  const srtc::geometry::SquareGrid grid{n, kSpan_m / n};
  for (auto _ : state) {
    auto map = pupil.sample(grid);
    benchmark::DoNotOptimize(map.data());
  }
  state.counters["pixels"] = double(n) * n;
}
BENCHMARK(BM_PupilSample)->Arg(180)->Arg(360)->Arg(720)->Arg(1440)->Unit(benchmark::kMillisecond);

void BM_PupilConstruct(benchmark::State& state) {
  for (auto _ : state) {
    srtc::geometry::ElPupil pupil{srtc::geometry::PupilOptions{}};
    benchmark::DoNotOptimize(&pupil);
  }
}
BENCHMARK(BM_PupilConstruct)->Unit(benchmark::kMillisecond);

void BM_VirtualDm(benchmark::State& state) {
  srtc::geometry::WfsGridOptions o;
  o.pixels_per_subaperture = static_cast<int>(state.range(0));
  const srtc::geometry::WfsGrid wfs(o);
  const auto map = srtc::geometry::ElPupil{srtc::geometry::PupilOptions{}}.sample(wfs.pupil_grid());
  for (auto _ : state) {
    srtc::dm::VirtualDm vdm(wfs, map, srtc::dm::VdmOptions{});
    benchmark::DoNotOptimize(&vdm);
    state.counters["n_valid"] = vdm.n_valid();
  }
}
BENCHMARK(BM_VirtualDm)->Arg(2)->Arg(4)->Unit(benchmark::kMillisecond);

void BM_M4Construct(benchmark::State& state) {
  for (auto _ : state) {
    srtc::dm::M4 m4{srtc::dm::M4Options{}};
    benchmark::DoNotOptimize(&m4);
    state.counters["K_nnz"] = double(m4.stiffness_n_per_m().nonZeros());
  }
}
BENCHMARK(BM_M4Construct)->Unit(benchmark::kMillisecond);

void BM_M4C2p(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const srtc::dm::M4 m4{srtc::dm::M4Options{}};
  const srtc::geometry::SquareGrid grid{n, kSpan_m / n};
  const srtc::geometry::Misregistration mis{0.05, -0.03, 0.5, 1.002, 0.998};
  for (auto _ : state) {
    auto c2p = m4.c2p(grid, 10.0, mis);
    benchmark::DoNotOptimize(c2p.valuePtr());
    state.counters["nnz"] = double(c2p.nonZeros());
  }
}
BENCHMARK(BM_M4C2p)->Arg(180)->Arg(360)->Unit(benchmark::kMillisecond);

}  // namespace
