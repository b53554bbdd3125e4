// Closed-loop frame rate at metis-lite and full METIS scale (libsrtc/doc/performance.md).
//
// The full calibration (IM, MMSE, KL, fit) takes minutes at full scale, so these benchmarks use a
// SYNTHETIC CM of the right size: s2m (n_modes x n_signals, float32) and m2c (n_act x n_modes) with
// random entries; the real PWFS, atmosphere, M4 c2p, controller, CCS and modal projection run
// unchanged. s2m is scaled so small that the loop stays effectively open (a random CM would
// diverge); the cost of every step is independent of the values (dense gemv, FFTs). The CCS sees
// tiny commands, so it never iterates its force loop: its cost here is the no-cut cost. The
// controller and the CCS are the configuration's (ccs.enabled as configured: on in both examples).
// Counters: frames/s, the per-step split (ms per frame) and the process's max RSS.
// BM_CmGemvMetis: the loop's CM product alone (float32 sgemv of the full-scale s2m shape through
// linalg::gemv), to read the frame's CM figure against the machine's memory bandwidth in one run.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <filesystem>
#include <random>

#include "srtc/io/config.hpp"
#include "srtc/linalg/blas.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {

/// Scale of the synthetic s2m: keeps the commands negligible (loop effectively open).
constexpr float kSyntheticCmScale = 1e-12f;
/// Modes of the synthetic CM as a fraction of the actuators (KL bases keep ~95 %).
constexpr double kModesPerActuator = 0.95;

double max_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;  // kB on Linux
}

void run_loop(benchmark::State& state, const char* config_file) {
  using namespace srtc;
  const std::string path = std::string(SRTC_SOURCE_DIR) + "/examples/" + config_file;
  if (!std::filesystem::exists(path)) {
    state.SkipWithError("configuration file missing");
    return;
  }
  const io::Config config = io::load_config(path);
  sim::LoopInputs in;
  in.pupil = config.pupil;
  in.wfs = config.wfs;
  in.wfs.n_threads = static_cast<int>(state.range(0));
  in.m4 = config.m4;
  in.atmosphere = config.atmosphere;
  in.controller = config.controller;
  in.ccs = config.ccs;
  in.modal_residuals = state.range(1) != 0;
  const dm::M4 m4(config.m4);
  // Signals of the PWFS on the simulated pupil (as the loop will build it).
  const geometry::SquareGrid grid = geometry::WfsGrid(config.wfs.grid).pupil_grid();
  const wfs::PyramidWfs probe(sim::simulated_pupil(config.pupil, 0.0, grid), in.wfs);
  const int n_signals = probe.n_signals(), n_act = m4.n_actuators();
  const int n_modes = static_cast<int>(kModesPerActuator * n_act);
  std::mt19937 rng(1);
  std::normal_distribution<float> g(0.0f, 1.0f);
  in.s2m = Eigen::MatrixXf::NullaryExpr(n_modes, n_signals, [&] { return kSyntheticCmScale * g(rng); });
  in.m2c = Eigen::MatrixXf::NullaryExpr(n_act, n_modes, [&] { return g(rng) / std::sqrt(float(n_act)); });
  in.valid_subapertures = probe.valid_subapertures();
  sim::ClosedLoop loop(in);
  metrics::MetricsOptions mo;
  metrics::MetricsAccumulator acc(mo, loop.grid(), loop.pupil());
  loop.add_observer([&](const sim::FrameView& f) { acc.add(f.science_residual_m); });
  loop.step();  // first frame (plans warm)
  const sim::FrameProfile before = loop.profile();
  for (auto _ : state) loop.step();
  const sim::FrameProfile& p = loop.profile();
  const double n = static_cast<double>(p.frames - before.frames);
  auto ms = [&](double now, double then) { return 1e3 * (now - then) / n; };
  state.counters["frames_per_s"] = benchmark::Counter(n, benchmark::Counter::kIsRate);
  state.counters["atmos_ms"] = ms(p.atmosphere_s, before.atmosphere_s);
  state.counters["mirror_ms"] = ms(p.mirror_s, before.mirror_s);
  state.counters["wfs_ms"] = ms(p.wfs_s, before.wfs_s);
  state.counters["cm_ms"] = ms(p.cm_s, before.cm_s);
  state.counters["control_ms"] = ms(p.control_s, before.control_s);
  state.counters["ccs_ms"] = ms(p.ccs_s, before.ccs_s);
  state.counters["modal_ms"] = ms(p.modal_s, before.modal_s);
  state.counters["metrics_ms"] = ms(p.observers_s, before.observers_s);
  state.counters["n_signals"] = n_signals;
  state.counters["n_modes"] = n_modes;
  state.counters["n_act"] = n_act;
  state.counters["max_rss_mb"] = max_rss_mb();
}

/// y = s2m s at the full-scale CM shape (n_modes x n_signals of BM_SimFrameMetis), float32.
void BM_CmGemvMetis(benchmark::State& state) {
  const int n_signals = 11064, n_act = 5352;
  const int n_modes = static_cast<int>(kModesPerActuator * n_act);
  std::mt19937 rng(2);
  std::normal_distribution<float> g(0.0f, 1.0f);
  const Eigen::MatrixXf s2m = Eigen::MatrixXf::NullaryExpr(n_modes, n_signals, [&] { return g(rng); });
  const Eigen::VectorXf s = Eigen::VectorXf::NullaryExpr(n_signals, [&] { return g(rng); });
  Eigen::VectorXf e(n_modes);
  for (auto _ : state) {
    srtc::linalg::gemv(s2m, s, e);
    benchmark::DoNotOptimize(e.data());
  }
  const double bytes = 4.0 * double(n_modes) * n_signals;
  state.counters["GB/s"] = benchmark::Counter(bytes * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["n_modes"] = n_modes;
  state.counters["n_signals"] = n_signals;
}
BENCHMARK(BM_CmGemvMetis)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_SimFrameMetisLite(benchmark::State& state) { run_loop(state, "metis-lite.yaml"); }
void BM_SimFrameMetis(benchmark::State& state) { run_loop(state, "metis.yaml"); }

// Args: FFT threads, modal residual projection on/off.
BENCHMARK(BM_SimFrameMetisLite)->Args({2, 1})->Args({2, 0})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(50);
BENCHMARK(BM_SimFrameMetis)->Args({2, 1})->Args({2, 0})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(20);

}  // namespace
