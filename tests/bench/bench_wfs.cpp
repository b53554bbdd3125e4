// PWFS and interaction-matrix benchmarks at full METIS scale (examples/metis.yaml): one noise-free
// frame, the FFT at the model's size (the machine's limit for it), and the full fast IM (envelope
// and actual pupil) with a brute-force check of a random sample of columns. Figures: libsrtc/doc/performance.md.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <fstream>
#include <memory>
#include <random>
#include <string>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/config.hpp"
#include "srtc/linalg/fft.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

/// Columns of the full IM checked against the brute force.
constexpr int kCheckedColumns = 20;
/// calibration.edge_tolerance of the segment-gap approximation whose error is reported.
constexpr double kGapTolerance = 0.05;
/// Pupil angle of the actual-pupil IM benchmark (the issue-9 reference case) [deg].
constexpr double kActualRotationDeg = 17.0;

io::Config metis() { return io::load_config(std::string(SRTC_SOURCE_DIR) + "/examples/metis.yaml"); }

/// Peak resident memory of the process [GB] (VmHWM).
double peak_rss_gb() {
  std::ifstream f("/proc/self/status");
  std::string key;
  while (f >> key) {
    if (key == "VmHWM:") {
      double kb = 0;
      f >> kb;
      return kb / 1024.0 / 1024.0;
    }
    std::getline(f, key);
  }
  return 0.0;
}

/// Arg: wfs.n_threads (1: one worker, FFTs on one thread; 2: two frame workers of one FFT
/// thread each on a 2-core machine).
void BM_PwfsFrameMetis(benchmark::State& state) {
  io::Config c = metis();
  c.wfs.n_threads = static_cast<int>(state.range(0));
  const geometry::WfsGrid grid(c.wfs.grid);
  const geometry::Map pupil = geometry::ElPupil(c.pupil).sample(grid.pupil_grid());
  wfs::PyramidWfs w(pupil, c.wfs);
  const geometry::Map opd = geometry::Map::Zero(pupil.rows(), pupil.cols());
  for (auto _ : state) {
    Eigen::VectorXd s = w.signals(w.detector_image(opd));
    benchmark::DoNotOptimize(s.data());
  }
  state.counters["n_fft"] = w.layout().n_fft;
  state.counters["n_mod"] = w.n_modulation_points();
  state.counters["n_signals"] = w.n_signals();
  state.counters["fft_pairs"] = w.n_modulation_points();
  state.counters["workers"] = w.n_workers();
}
BENCHMARK(BM_PwfsFrameMetis)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_FftMetisSize(benchmark::State& state) {
  const io::Config c = metis();
  const int n = wfs::make_layout(c.wfs).n_fft;
  // Arg 0: FFTW's free choice (buffered solvers allowed: they malloc inside every execution);
  // arg 1: the PWFS's plan (linalg::FftAllocation::kNone: no buffered solvers, patient search).
  const auto allocation = state.range(0) ? linalg::FftAllocation::kNone : linalg::FftAllocation::kAllowed;
  linalg::Fft2f fft(n, 1, linalg::FftDirection::kForward, linalg::FftPlanning::kMeasure, c.wfs.n_threads, allocation);
  std::complex<float>* buf = linalg::Fft2f::allocate(static_cast<std::size_t>(n) * n);
  for (std::size_t i = 0; i < static_cast<std::size_t>(n) * n; ++i) buf[i] = std::complex<float>(std::sin(0.1 * i), 0.0f);
  for (auto _ : state) {
    fft.execute(buf);
    benchmark::DoNotOptimize(buf);
  }
  linalg::Fft2f::release(buf);
  const double flop = 5.0 * n * n * std::log2(static_cast<double>(n) * n);  // 5 N log2 N convention
  state.counters["n_fft"] = n;
  state.counters["GFLOP/s"] = benchmark::Counter(flop * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_FftMetisSize)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

/// The full fast IM of `c` (its calibration section) with a brute-force check of a random sample
/// of columns and, on the same sample, the error of the segment-gap approximation
/// (calibration.edge_tolerance = kGapTolerance) against the exact IM.
void run_full_im(benchmark::State& state, const io::Config& c) {
  const geometry::WfsGrid grid(c.wfs.grid);
  const geometry::Map pupil = calibration::calibration_pupil(c.pupil, grid, c.calibration);
  wfs::PyramidWfs w(pupil, c.wfs);
  const dm::VirtualDm vdm(grid, pupil, c.vdm);
  calibration::ImResult im;
  for (auto _ : state) im = calibration::compute_interaction_matrix(w, vdm, c.calibration);
  // Random sample of columns against the brute force (one full propagation per push).
  std::mt19937 rng(42);
  std::vector<int> sample;
  for (int i = 0; i < kCheckedColumns; ++i) sample.push_back(std::uniform_int_distribution<int>(0, vdm.n_valid() - 1)(rng));
  const Eigen::MatrixXd brute = calibration::interaction_columns(w, vdm, sample, calibration::ImMethod::kBrute).v2s;
  const Eigen::MatrixXd fast = calibration::interaction_columns(w, vdm, sample, c.calibration).v2s;
  calibration::ImOptions gap = c.calibration;
  gap.edge_tolerance = kGapTolerance;
  const Eigen::MatrixXd approx = calibration::interaction_columns(w, vdm, sample, gap).v2s;
  double err = 0.0, gap_err = 0.0;
  for (int i = 0; i < kCheckedColumns; ++i) {
    err = std::max(err, (fast.col(i) - brute.col(i)).norm() / brute.col(i).norm());
    gap_err = std::max(gap_err, (approx.col(i) - fast.col(i)).norm() / fast.col(i).norm());
  }
  state.counters["n_actuators"] = vdm.n_valid();
  state.counters["n_kept"] = static_cast<double>(im.kept.size());
  state.counters["n_signals"] = w.n_signals();
  state.counters["n_edge_act"] = im.report.n_edge_actuators;
  state.counters["n_edge_entries"] = static_cast<double>(im.report.n_edge_entries);
  state.counters["setup_s"] = im.report.time_setup_s;
  state.counters["columns_s"] = im.report.time_columns_s;
  state.counters["max_rel_err"] = err;
  state.counters["gap_tol_max_rel_err"] = gap_err;
  state.counters["peak_rss_GB"] = peak_rss_gb();
}

/// Envelope pupil (the default calibration).
void BM_ImatMetisFull(benchmark::State& state) { run_full_im(state, metis()); }
BENCHMARK(BM_ImatMetisFull)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

/// Actual pupil rotated by 17 deg (spiders, 4 mm segment gaps: every actuator has edge entries).
void BM_ImatMetisActual(benchmark::State& state) {
  io::Config c = metis();
  c.calibration.pupil = calibration::CalibrationPupil::kActual;
  c.calibration.rotation_deg = kActualRotationDeg;
  run_full_im(state, c);
}
BENCHMARK(BM_ImatMetisActual)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

}  // namespace
