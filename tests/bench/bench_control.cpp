// Real-time path of the control module at full METIS scale: one CCS frame (gap/speed on 50
// modes, forces, full shape) and one PI step, 5352 actuators x 4500 modes.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <random>
#include <vector>

#include "srtc/control/ccs.hpp"
#include "srtc/control/controller.hpp"

namespace {

constexpr int kActuators = 5352;  // M4, 6 x 892
constexpr int kModes = 4500;      // order of the full force-aware KL basis (DESIGN.md section 4)
constexpr double kPeriodS = 1e-3;  // 1 kHz loop

/// A banded stand-in for the stiffness matrix: 13 non-zeros per row like a thin-plate stencil.
Eigen::SparseMatrix<double> banded_stiffness() {
  std::vector<Eigen::Triplet<double>> t;
  for (int i = 0; i < kActuators; ++i)
    for (int d = -6; d <= 6; ++d)
      if (i + d >= 0 && i + d < kActuators) t.emplace_back(i, i + d, d == 0 ? 2e4 : -1e3);
  Eigen::SparseMatrix<double> k(kActuators, kActuators);
  k.setFromTriplets(t.begin(), t.end());
  return k;
}

void BM_CcsFrame(benchmark::State& state) {
  std::mt19937 rng(3);
  std::normal_distribution<float> g;
  Eigen::MatrixXf m2c(kActuators, kModes);
  for (Eigen::Index i = 0; i < m2c.size(); ++i) m2c.data()[i] = 1e-8f * g(rng);
  srtc::control::Ccs ccs;
  ccs.prepare(m2c, banded_stiffness(), kPeriodS);
  Eigen::VectorXf request(kModes), applied(kModes);
  for (int j = 0; j < kModes; ++j) request(j) = 0.01f * g(rng);
  for (auto _ : state) {
    const auto frame = ccs.apply(request, applied);
    benchmark::DoNotOptimize(frame);
  }
  state.counters["cut_frames"] = static_cast<double>(ccs.counters().cut_frames);
}
BENCHMARK(BM_CcsFrame)->Name("ccs_frame_5352x4500")->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PiStep(benchmark::State& state) {
  srtc::control::ModalController ctl;
  ctl.prepare(kModes);
  Eigen::VectorXf e = Eigen::VectorXf::Random(kModes);
  for (auto _ : state) {
    const Eigen::VectorXf& c = ctl.step(e);
    ctl.accept(c);
    benchmark::DoNotOptimize(c.data());
  }
}
BENCHMARK(BM_PiStep)->Name("pi_step_4500_modes")->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
