// Full-scale MMSE reconstructor (issue 4 item 6, target <= 60 s): a synthetic interaction matrix
// of the METIS shape (Fried-geometry gradients of the valid VDM actuators of 90 x 90 subapertures
// of 0.444 m over the ELT annulus, ~11,000 signals x ~5,600 actuators), not the PWFS IM. The
// dense products dominate, so the timing does not depend on the IM's values.
//
//   srtc_bench --benchmark_filter=mmse_reconstructor
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cmath>
#include <map>

#include "srtc/core/timer.hpp"
#include "srtc/linalg/blas.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"

namespace {

using namespace srtc;

constexpr int kSubapertures = 90;
constexpr double kSubaperture_m = 0.444;                    // 40 m / 90 (DESIGN.md section 2)
constexpr double kOuterRadius_m = 19.5, kInnerRadius_m = 5.5;  // ELT annulus, approximately
constexpr double kR0_m = 0.144, kL0_m = 25.0;               // median at 30 deg zenith

struct SyntheticIm {
  Eigen::MatrixXd v2s;
  Eigen::MatrixX2d positions;
};

SyntheticIm metis_shaped_im() {
  const int n = kSubapertures;
  auto inside = [](double x, double y) {
    const double r = std::hypot(x, y);
    return r < kOuterRadius_m && r > kInnerRadius_m;
  };
  auto corner = [&](int i) { return (i - 0.5 * n) * kSubaperture_m; };
  // Valid subapertures: centre inside the annulus; valid actuators: corners of valid subapertures.
  std::map<std::pair<int, int>, int> act;
  std::vector<std::pair<int, int>> subs;
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy)
      if (inside(corner(ix) + kSubaperture_m / 2, corner(iy) + kSubaperture_m / 2)) {
        subs.emplace_back(ix, iy);
        for (int dx = 0; dx < 2; ++dx)
          for (int dy = 0; dy < 2; ++dy) act.emplace(std::make_pair(ix + dx, iy + dy), 0);
      }
  int k = 0;
  for (auto& [key, idx] : act) idx = k++;
  SyntheticIm im;
  const int ns = int(subs.size());
  im.v2s = Eigen::MatrixXd::Zero(2 * ns, k);
  im.positions.resize(k, 2);
  for (const auto& [key, idx] : act) im.positions.row(idx) << corner(key.first), corner(key.second);
  for (int s = 0; s < ns; ++s) {
    const auto [ix, iy] = subs[s];
    const int a00 = act[{ix, iy}], a10 = act[{ix + 1, iy}], a01 = act[{ix, iy + 1}], a11 = act[{ix + 1, iy + 1}];
    im.v2s(s, a10) += 0.5, im.v2s(s, a11) += 0.5, im.v2s(s, a00) -= 0.5, im.v2s(s, a01) -= 0.5;
    im.v2s(ns + s, a01) += 0.5, im.v2s(ns + s, a11) += 0.5, im.v2s(ns + s, a00) -= 0.5, im.v2s(ns + s, a10) -= 0.5;
  }
  return im;
}

double max_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

void BM_MmseFullScale(benchmark::State& state) {
  const SyntheticIm im = metis_shaped_im();
  const Eigen::VectorXd noise = Eigen::VectorXd::Constant(im.v2s.rows(), 1e-18);  // (1 nm)^2
  reconstruction::MmseOptions o;
  o.prior = state.range(0) ? reconstruction::PriorModel::kBiLaplacian : reconstruction::PriorModel::kVonKarman;
  reconstruction::Reconstructor r;
  for (auto _ : state) {
    r = reconstruction::compute_mmse(im.v2s, noise, im.positions, kSubaperture_m, o, kR0_m, kL0_m);
    benchmark::DoNotOptimize(r.s2v.data());
  }
  const double m = double(im.v2s.rows()), n = double(im.v2s.cols());
  const auto& rep = r.report;
  state.counters["n_signals"] = m;
  state.counters["n_vdm"] = n;
  state.counters["t_prior_s"] = rep.time_prior_s;
  state.counters["t_syrk_s"] = rep.time_normal_s;
  state.counters["t_chol_s"] = rep.time_factor_s;
  state.counters["t_solve_s"] = rep.time_solve_s;
  state.counters["syrk_gflops"] = m * n * n / rep.time_normal_s * 1e-9;  // n^2 m flops (both halves computed once)
  state.counters["solve_gflops"] = 2.0 * n * n * m / rep.time_solve_s * 1e-9;
  state.counters["rcond"] = rep.rcond;
  state.counters["max_rss_mb"] = max_rss_mb();
  state.SetLabel(std::string(to_string(rep.status)) + (o.prior == reconstruction::PriorModel::kVonKarman ? " von_karman" : " bi_laplacian"));
}
BENCHMARK(BM_MmseFullScale)->Name("mmse_reconstructor_full_scale")->Arg(0)->Arg(1)->Iterations(1)
    ->Unit(benchmark::kSecond)->UseRealTime();

// The bare double-precision GEMM of the normal-matrix shape (n_vdm x n_signals x n_vdm), for the
// fraction of the machine the reconstructor reaches.
void BM_NormalMatrixDgemm(benchmark::State& state) {
  const SyntheticIm im = metis_shaped_im();
  Eigen::MatrixXd c(im.v2s.cols(), im.v2s.cols());
  for (auto _ : state) {
    linalg::gemm(1.0, im.v2s, true, im.v2s, false, 0.0, c);
    benchmark::DoNotOptimize(c.data());
  }
  const double m = double(im.v2s.rows()), n = double(im.v2s.cols());
  state.counters["gflops"] = benchmark::Counter(2.0 * n * n * m * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_NormalMatrixDgemm)->Name("mmse_reconstructor_dgemm_reference")->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
