// Full-scale force-aware KL basis of M4 (issue 4 item 6, target <= 180 s): the analytic M4 of
// 6 x 892 = 5352 actuators (dm::M4 defaults) on the ELT pupil (geometry defaults) sampled at 3
// pixels per M4 pitch over 40 m, r0 = 0.144 m (median at 30 deg), L0 = 25 m, every mode.
//
//   srtc_bench --benchmark_filter=kl_basis
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include "srtc/basis/m4_kl_inputs.hpp"
#include "srtc/core/timer.hpp"

namespace {

using namespace srtc;

constexpr double kSpan_m = 40.0;
constexpr int kPixelsPerPitch = 3;
constexpr double kR0_m = 0.144, kL0_m = 25.0;

double max_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

void BM_KlBasisFullScale(benchmark::State& state) {
  Timer setup;
  const dm::M4 m4{dm::M4Options{}};
  const geometry::ElPupil pupil{geometry::PupilOptions{}};
  const geometry::SquareGrid grid = basis::kl_grid(m4, kSpan_m, kPixelsPerPitch);
  const basis::KlInputs in = basis::make_kl_inputs(m4, pupil, grid);
  const double t_setup = setup.elapsed_s();
  basis::KlOptions o;
  o.force_aware = state.range(0) != 0;
  basis::ModalBasis b;
  for (auto _ : state) {
    b = basis::compute_kl_basis(in, kR0_m, kL0_m, o);
    benchmark::DoNotOptimize(b.m2c.data());
  }
  const auto& r = b.report;
  state.counters["n_act"] = r.n_actuators;
  state.counters["n_visible"] = r.n_visible_actuators;
  state.counters["n_modes"] = r.n_modes;
  state.counters["grid_n"] = grid.n;
  state.counters["t_setup_c2p_s"] = t_setup;
  state.counters["t_hht_s"] = r.time_covariance_s;
  state.counters["t_seed_s"] = r.time_seed_s;
  state.counters["t_kl_s"] = r.time_kl_s;
  state.counters["t_diag_s"] = r.time_diagnostics_s;
  state.counters["rms_force_n"] = r.rms_force_n;
  state.counters["fitting_error_nm"] = 1e9 * r.fitting_error_m;
  state.counters["max_rss_mb"] = max_rss_mb();
  state.SetLabel(std::string(to_string(r.status)) + (o.force_aware ? " force_aware" : " plain"));
}
BENCHMARK(BM_KlBasisFullScale)->Name("kl_basis_full_scale")->Arg(1)->Arg(0)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
