// CM update for a new pupil angle at full METIS scale, against a bare sgemm of the same shape in
// the same benchmark (target: update <= 1.25 x sgemm), and the cost and peak memory of the
// angle-independent fitting cache.
//
// Synthetic matrices of the right sizes and sparsity (building the real IM, reconstructor and
// force-aware basis takes many minutes on 2 cores): 5352 M4 actuators on a hexagonal lattice of
// 0.5 m pitch (Gaussian influence functions, coupling 0.2, 2.5-pitch support), a 91 x 91 Fried
// VDM of 0.444 m pitch (bilinear influence functions) restricted to the annulus, a 180 x 180
// pupil grid of 0.222 m (2 pixels per subaperture), an annular pupil with 6 spiders, s2v random
// (n_vdm x 11,700 signals), Q random (5,000 modes). The update path is the production one
// (cm::CmUpdater with the angle model of tests/fitting/synthetic_system.hpp).
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cmath>
#include <memory>

#include "../fitting/synthetic_system.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/linalg/blas.hpp"

namespace {

using srtc::testing_fit::SyntheticSystem;

constexpr int kSignals = 11700;  ///< ~5,850 valid subapertures x 2 slopes (DESIGN.md section 4).
constexpr int kModes = 5000;     ///< Controlled modes (4,000-5,300 expected).

double peak_rss_gb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0 / 1024.0;  // ru_maxrss is in KiB on Linux
}

struct FullScale {
  std::unique_ptr<SyntheticSystem> sys;
  srtc::cm::Calibration cal;
  srtc::cm::AngleModel model;
  FullScale() {
    // r_out so that the 0.5 m lattice holds ~5,352 actuators; r_in: M4 inner radius 4.6 m.
    sys = std::make_unique<SyntheticSystem>(40.0 / 180, 180, 19.6, 4.6, 40.0 / 90, 0.54);
    cal.pupil_grid = sys->grid;
    cal.v2p = sys->v2p();
    cal.s2v = Eigen::MatrixXd::Random(sys->n_vdm(), kSignals);
    cal.m2c = Eigen::MatrixXd::Random(sys->n_act(), kModes);  // only its shape matters for a modal update
    cal.lambda = Eigen::VectorXd::Ones(kModes);
    cal.fitting.q = Eigen::MatrixXf::Random(kModes, sys->n_act());
    cal.fitting.alpha_f = 0.1;
    model.c2p = [this](double deg, const srtc::geometry::Misregistration& m) { return sys->c2p(deg, m); };
    model.pupil = [this](double deg) { return sys->pupil(deg); };
  }
};
FullScale& full_scale() {
  static FullScale f;
  return f;
}

// One update per iteration, alternated with a bare sgemm of the same shape (Q x X^T^T) so that
// both see the same machine load; counters give the ratio and the breakdown.
void BM_CmUpdateVsSgemm(benchmark::State& state) {
  FullScale& f = full_scale();
  // f lives for the whole run (a static): a non-owning shared_ptr, so the full-scale calibration
  // is not copied (its peak_rss_gb stays that of one calibration).
  srtc::cm::CmUpdater updater(std::shared_ptr<const srtc::cm::Calibration>(std::shared_ptr<void>(), &f.cal), f.model,
                              srtc::fitting::FittingOptions{});
  srtc::cm::UpdateTiming last;
  Eigen::MatrixXf x_t = Eigen::MatrixXf::Random(kSignals, f.sys->n_act());
  Eigen::MatrixXf c(kModes, kSignals);
  double t_update = 0, t_gemm = 0, t_sparse = 0, t_proj = 0, t_cm_gemm = 0;
  double angle = 0.5;
  for (auto _ : state) {
    srtc::Timer t;
    auto [cm, timing] = updater.update(angle, {});
    t_update += t.elapsed_s();
    benchmark::DoNotOptimize(cm.data.data());
    t_sparse += timing.sparse_s;
    t_proj += timing.projector_s;
    t_cm_gemm += timing.gemm_s;
    last = timing;
    t.reset();
    srtc::linalg::gemm(1.0f, f.cal.fitting.q, false, x_t, true, 0.0f, c);
    t_gemm += t.elapsed_s();
    benchmark::DoNotOptimize(c.data());
    angle += 0.5;
  }
  const double n = double(state.iterations());
  state.counters["update_s"] = t_update / n;
  state.counters["sgemm_s"] = t_gemm / n;
  state.counters["ratio_to_sgemm"] = t_update / t_gemm;
  state.counters["projector_s"] = t_proj / n;
  state.counters["sparse_x_s2v_s"] = t_sparse / n;
  state.counters["update_gemm_s"] = t_cm_gemm / n;
  state.counters["sgemm_gflops"] = 2.0 * kModes * f.sys->n_act() * double(kSignals) / (t_gemm / n) / 1e9;
  state.counters["n_act"] = f.sys->n_act();
  state.counters["n_vdm"] = f.sys->n_vdm();
  state.counters["n_signals"] = kSignals;
  state.counters["n_modes"] = kModes;
  state.counters["projector_nnz"] = double(last.projector_nnz);
  state.counters["peak_rss_gb"] = peak_rss_gb();
}
BENCHMARK(BM_CmUpdateVsSgemm)->Unit(benchmark::kSecond)->Iterations(3)->UseRealTime();

// The angle-independent fitting cache at full scale: G = m2c^T A m2c + penalty (dgemm), its
// Cholesky and Q = G^-1 m2c^T; peak memory of the process with the whole synthetic calibration.
void BM_FittingCacheFullScale(benchmark::State& state) {
  FullScale& f = full_scale();
  const Eigen::SparseMatrix<double> c2p0 = f.sys->c2p(0);
  const Eigen::VectorXd w0 = f.sys->pupil(0);
  // Random full-rank basis; the penalty keeps G positive definite.
  Eigen::MatrixXd m2c = Eigen::MatrixXd::Random(f.sys->n_act(), kModes);
  Eigen::VectorXd lambda(kModes);
  for (int k = 0; k < kModes; ++k) lambda[k] = std::pow(k + 1.0, -11.0 / 6);  // Kolmogorov-like decay
  srtc::fitting::FittingReport report;
  for (auto _ : state) {
    auto build = srtc::fitting::build_fitting(c2p0, w0, m2c, lambda, srtc::fitting::FittingOptions{});
    benchmark::DoNotOptimize(build.cache.q.data());
    report = build.report;
  }
  state.counters["build_s"] = report.wall_time_s;
  state.counters["rcond"] = report.rcond;
  state.counters["peak_rss_gb"] = peak_rss_gb();
}
BENCHMARK(BM_FittingCacheFullScale)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

}  // namespace
