#include "srtc/sim/validation.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>

#include "srtc/core/timer.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/fragments.hpp"

namespace srtc::sim {
namespace {

constexpr double kMasPerRad = 180.0 / units::kPi * 3600.0 * 1e3;
constexpr double kNmPerM = 1e9;

/// Per-frame time series of the summary sheet (see validation.hpp), allocation-free per frame.
/// The piston, variance and tip-tilt plane of each frame are the loop's (FrameView); only the
/// petal means are computed here.
class TimeSeries {
 public:
  TimeSeries(const geometry::Map& w, const Eigen::ArrayXXi& petals, int n_petals, const geometry::SquareGrid& grid,
             double wavelength_m, int n_frames)
      : w_(w), petals_(petals), n_petals_(n_petals), wavelength_m_(wavelength_m) {
    petal_weight_.assign(n_petals, 0.0);
    petal_x_.assign(n_petals, 0.0);
    petal_y_.assign(n_petals, 0.0);
    // Column-major (iy, ix) maps, x along the columns (as metrics::ResidualStatisticsModel).
    for (int ix = 0; ix < w.cols(); ++ix)
      for (int iy = 0; iy < w.rows(); ++iy)
        if (petals(iy, ix) > 0) {
          petal_weight_[petals(iy, ix) - 1] += w(iy, ix);
          petal_x_[petals(iy, ix) - 1] += w(iy, ix) * grid.x_m(ix);
          petal_y_[petals(iy, ix) - 1] += w(iy, ix) * grid.y_m(iy);
        }
    for (int p = 0; p < n_petals; ++p)
      if (petal_weight_[p] > 0) petal_x_[p] /= petal_weight_[p], petal_y_[p] /= petal_weight_[p];
    strehl.reserve(n_frames);
    tip.reserve(n_frames);
    tilt.reserve(n_frames);
    petal.assign(n_petals, {});
    for (auto& p : petal) p.reserve(n_frames);
    petal_tt_removed.assign(n_petals, {});
    for (auto& p : petal_tt_removed) p.reserve(n_frames);
    petal_sum_.assign(n_petals, 0.0);
  }

  void add(const geometry::Map& q, const metrics::ResidualStatistics& stats, double turbulence_rms_m) {
    const double mean = stats.piston_m;
    strehl.push_back(metrics::wavefront_strehl(stats.variance_m2, wavelength_m_));
    tip.push_back(stats.tip_rad * kMasPerRad);
    tilt.push_back(stats.tilt_rad * kMasPerRad);
    std::fill(petal_sum_.begin(), petal_sum_.end(), 0.0);
    for (Eigen::Index i = 0; i < q.size(); ++i)
      if (petals_(i) > 0) petal_sum_[petals_(i) - 1] += w_(i) * q(i);
    // Petal p's mean of q - (c + t_x x + t_y y) is its mean of q minus the plane at its centroid (the
    // weighted mean of that residual over the pupil is 0 by the normal equations).
    for (int p = 0; p < n_petals_; ++p) {
      const bool lit = petal_weight_[p] > 0;
      const double mp = lit ? petal_sum_[p] / petal_weight_[p] : 0.0;
      petal[p].push_back(lit ? (mp - mean) * kNmPerM : 0.0);
      petal_tt_removed[p].push_back(
          lit ? (mp - stats.plane_c_m - stats.tip_rad * petal_x_[p] - stats.tilt_rad * petal_y_[p]) * kNmPerM : 0.0);
    }
    turb_var_sum_ += turbulence_rms_m;
    ++frames_;
  }
  double open_loop_rms_nm() const { return frames_ ? turb_var_sum_ / frames_ * kNmPerM : 0.0; }

  std::vector<double> strehl, tip, tilt;
  std::vector<std::vector<double>> petal, petal_tt_removed;

 private:
  geometry::Map w_;
  Eigen::ArrayXXi petals_;
  int n_petals_;
  double wavelength_m_;
  std::vector<double> petal_weight_, petal_sum_, petal_x_, petal_y_;  ///< petal_x_/_y_: centroids [m].
  double turb_var_sum_ = 0;
  long frames_ = 0;
};

/// Per-petal mean of `opd` minus the pupil mean, weights w [same unit as opd], n_petals values.
std::vector<double> petal_pistons(const geometry::Map& opd, const geometry::Map& w, const Eigen::ArrayXXi& petals,
                                  int n_petals) {
  std::vector<double> sum(static_cast<std::size_t>(n_petals), 0.0), weight(sum);
  const double sw = w.sum();
  const double mean = sw > 0 ? (w * opd).sum() / sw : 0.0;
  for (Eigen::Index i = 0; i < opd.size(); ++i)
    if (petals(i) > 0 && petals(i) <= n_petals) {
      sum[static_cast<std::size_t>(petals(i) - 1)] += w(i) * opd(i);
      weight[static_cast<std::size_t>(petals(i) - 1)] += w(i);
    }
  for (int p = 0; p < n_petals; ++p)
    sum[static_cast<std::size_t>(p)] = weight[static_cast<std::size_t>(p)] > 0 ? sum[static_cast<std::size_t>(p)] / weight[static_cast<std::size_t>(p)] - mean : 0.0;
  return sum;
}

/// Petal p's piston minus the weight-averaged piston of the other petals.
double against_others(const std::vector<double>& piston, const std::vector<double>& weight, int p) {
  double s = 0, sw = 0;
  for (std::size_t k = 0; k < piston.size(); ++k)
    if (static_cast<int>(k) != p) s += weight[k] * piston[k], sw += weight[k];
  return piston[static_cast<std::size_t>(p)] - (sw > 0 ? s / sw : 0.0);
}

std::string fmt(double v) {
  std::ostringstream os;
  os.precision(4);
  os << v;
  return os.str();
}

}  // namespace

namespace {
/// sqrt(mean_k t(k)^2) of each series.
std::vector<double> rms_of_series(const std::vector<std::vector<double>>& series) {
  std::vector<double> rms;
  rms.reserve(series.size());
  for (const auto& t : series) {
    double s = 0;
    for (double v : t) s += v * v;
    rms.push_back(t.empty() ? 0.0 : std::sqrt(s / static_cast<double>(t.size())));
  }
  return rms;
}
}  // namespace

std::vector<double> ValidationResult::petal_piston_rms_nm() const {
  // sqrt(mean_k petal(k, p)^2) of the tip-tilt-removed pistons: the static part counts (a petal
  // left a wave off is an error), the global tip-tilt does not (the TT jitter is its own KPP), and
  // the petals are the geometric ones (petals.fits), not the fragments the sampled pupil happens to
  // separate (one fragment when the spiders are narrower than a pupil pixel).
  return rms_of_series(petal_piston_tt_removed_nm_t);
}

std::vector<double> ValidationResult::petal_piston_with_tt_rms_nm() const {
  return rms_of_series(petal_piston_nm_t);
}

double ValidationResult::max_petal_piston_rms_nm() const {
  const std::vector<double> rms = petal_piston_rms_nm();
  return rms.empty() ? 0.0 : *std::max_element(rms.begin(), rms.end());
}

void apply_thresholds(const ThresholdOptions& t, ValidationResult& r) {
  r.failures.clear();
  r.thresholds = t;
  if (t.min_strehl > 0 && !(r.metrics.strehl_peak >= t.min_strehl))
    r.failures.push_back("strehl_peak " + fmt(r.metrics.strehl_peak) + " < validation.thresholds.min_strehl " + fmt(t.min_strehl));
  if (t.max_petal_piston_nm > 0 && !(r.max_petal_piston_rms_nm() <= t.max_petal_piston_nm))
  {
    const std::vector<double> rms = r.petal_piston_rms_nm();
    const auto worst = std::max_element(rms.begin(), rms.end()) - rms.begin();
    r.failures.push_back("petal piston rms " + fmt(r.max_petal_piston_rms_nm()) + " nm (petal " +
                         std::to_string(worst + 1) + ") > validation.thresholds.max_petal_piston_nm " +
                         fmt(t.max_petal_piston_nm));
  }
  if (t.max_wavefront_rms_nm > 0 && !(r.metrics.wavefront_rms_nm <= t.max_wavefront_rms_nm))
    r.failures.push_back("wavefront_rms_nm " + fmt(r.metrics.wavefront_rms_nm) + " > validation.thresholds.max_wavefront_rms_nm " +
                         fmt(t.max_wavefront_rms_nm));
  if (t.max_tt_jitter_mas > 0 && !(r.metrics.tt_jitter_wf_mas <= t.max_tt_jitter_mas))
    r.failures.push_back("tt_jitter_wf_mas " + fmt(r.metrics.tt_jitter_wf_mas) + " > validation.thresholds.max_tt_jitter_mas " +
                         fmt(t.max_tt_jitter_mas));
  const double dropped = r.ccs.frames > 0 ? double(r.ccs.dropped_frames) / r.ccs.frames : 0.0;
  if (t.max_dropped_fraction >= 0 && dropped > t.max_dropped_fraction)
    r.failures.push_back("CCS dropped fraction " + fmt(dropped) + " > validation.thresholds.max_dropped_fraction " +
                         fmt(t.max_dropped_fraction));
  if (t.max_warmup_residual_ratio > 0 && r.warmup_worst_frame >= 0 &&
      !(r.warmup_max_residual_ratio <= t.max_warmup_residual_ratio))
    r.failures.push_back("the loop diverged in the warm-up: residual / turbulence rms " +
                         fmt(r.warmup_max_residual_ratio) + " at frame " + std::to_string(r.warmup_worst_frame) +
                         " > validation.thresholds.max_warmup_residual_ratio " + fmt(t.max_warmup_residual_ratio));
  r.passed = r.failures.empty();
}

ValidationResult run_validation(ClosedLoop& loop, const SimOptions& options,
                                const metrics::MetricsOptions& metrics_options,
                                const std::function<void(const geometry::Map&)>& dump, const FrameProgress& progress) {
  Problems problems;
  options.validate(problems, "validation");
  problems.throw_if_any("validation options");

  ValidationResult r;
  r.n_frames = options.n_frames;
  r.warmup_frames = options.warmup_frames;
  r.science_wavelength_m = options.science_wavelength_m;
  r.rotation_deg = loop.inputs().pupil.rotation_deg + loop.inputs().rotation_deg;
  r.pupil = loop.pupil();
  r.petal_labels = loop.petal_labels();
  r.frame_period_s = loop.frame_period_s();
  r.pupil_pixel_m = loop.grid().pixel_m;
  r.lambda_over_d_diameter_m = loop.inputs().pupil.nominal_diameter_m;
  {
    const auto& l = loop.wfs().layout();
    const double pitch_m = l.p * l.pixel_m;
    r.control_radius_lambda_d = pitch_m > 0 ? r.lambda_over_d_diameter_m / (2.0 * pitch_m) : 0.0;
  }
  const int measured = options.n_frames - options.warmup_frames;
  const int n_petals = loop.petal_labels().maxCoeff();
  TimeSeries series(loop.pupil(), loop.petal_labels(), n_petals, loop.grid(), options.science_wavelength_m, measured);
  metrics::MetricsOptions mo = metrics_options;
  mo.wavelength_m = options.science_wavelength_m;
  mo.loop_hz = 1.0 / loop.frame_period_s();
  metrics::MetricsAccumulator metrics(mo, loop.grid(), loop.pupil());
  metrics.reserve(measured);
  Eigen::VectorXd modal_sum = Eigen::VectorXd::Zero(loop.n_modes());
  long modal_frames = 0;
  const Eigen::Index n_act = loop.n_actuators();
  Eigen::ArrayXd x2 = Eigen::ArrayXd::Zero(n_act), xmax = x2, f2 = x2, fmax = x2;
  long actuator_frames = 0;
  r.ccs_modes_cut_t.reserve(static_cast<std::size_t>(measured));
  r.ccs_requested_force_n_t.reserve(static_cast<std::size_t>(measured));

  loop.add_observer([&](const FrameView& f) {
    if (f.frame < options.warmup_frames) {
      if (f.frame < options.open_loop_frames + kWarmupGraceFrames) return;  // grace counted from the closure
      // The loop's own piston-removed rms of this frame's science residual and turbulence.
      const double res = f.science_statistics.rms_m, turb = f.turbulence_rms_m;
      const double ratio = std::isfinite(res) ? (turb > 0 ? res / turb : 0.0) : INFINITY;
      if (r.warmup_worst_frame < 0 || ratio > r.warmup_max_residual_ratio) {
        r.warmup_max_residual_ratio = ratio;
        r.warmup_worst_frame = static_cast<int>(f.frame);
      }
      return;
    }
    series.add(f.science_residual_m, f.science_statistics, f.turbulence_rms_m);
    r.ccs_modes_cut_t.push_back(f.ccs.modes_cut);
    r.ccs_requested_force_n_t.push_back(f.ccs.requested_force_n);
    metrics.add(f.science_residual_m, f.science_statistics);
    if (f.modal_residual.size() > 0) {
      modal_sum += f.modal_residual.cast<double>().array().square().matrix();
      ++modal_frames;
    }
    if (dump) dump(f.science_residual_m);
    // Element loops: no temporaries in the per-frame path.
    const control::Ccs& ccs = loop.ccs();
    const Eigen::VectorXf& x = ccs.applied_positions();
    const Eigen::VectorXf& fo = ccs.applied_forces();
    for (Eigen::Index i = 0; i < n_act; ++i) {
      const double xi = x[i], fi = fo[i];
      x2[i] += xi * xi;
      xmax[i] = std::max(xmax[i], std::abs(xi));
      f2[i] += fi * fi;
      fmax[i] = std::max(fmax[i], std::abs(fi));
    }
    ++actuator_frames;
  });

  Timer timer;
  for (int k = 0; k < options.n_frames; ++k) {
    if (k == options.warmup_frames) loop.reset_ccs_counters();
    loop.step();
    if (progress) progress(k + 1, options.n_frames);
  }
  const double elapsed = timer.elapsed_s();
  r.frames_per_second = elapsed > 0 ? options.n_frames / elapsed : 0.0;
  r.profile = loop.profile();
  r.ccs = loop.ccs().counters();

  r.strehl_t = std::move(series.strehl);
  r.tip_mas_t = std::move(series.tip);
  r.tilt_mas_t = std::move(series.tilt);
  r.petal_piston_nm_t = std::move(series.petal);
  r.petal_piston_tt_removed_nm_t = std::move(series.petal_tt_removed);
  // Initial and final petal pistons (validation.hpp).
  {
    const geometry::Map zero = geometry::Map::Zero(loop.grid().n, loop.grid().n);
    const geometry::Map& initial = loop.initial_petal_opd_m().size() > 0 ? loop.initial_petal_opd_m() : zero;
    r.initial_petal_piston_nm = petal_pistons(initial, loop.pupil(), loop.petal_labels(), n_petals);
    for (double& v : r.initial_petal_piston_nm) v *= kNmPerM;
    r.final_petal_piston_nm.assign(static_cast<std::size_t>(n_petals), 0.0);
    std::vector<double> weight(static_cast<std::size_t>(n_petals), 0.0);
    for (Eigen::Index i = 0; i < loop.pupil().size(); ++i)
      if (loop.petal_labels()(i) > 0) weight[static_cast<std::size_t>(loop.petal_labels()(i) - 1)] += loop.pupil()(i);
    for (int p = 0; p < n_petals; ++p) {
      const auto& t = r.petal_piston_nm_t[static_cast<std::size_t>(p)];
      const std::size_t n_last =
          std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(kFinalPetalFraction * static_cast<double>(t.size()))));
      if (t.empty()) continue;
      double s = 0;
      for (std::size_t k = t.size() - std::min(n_last, t.size()); k < t.size(); ++k) s += t[k];
      r.final_petal_piston_nm[static_cast<std::size_t>(p)] = s / static_cast<double>(std::min(n_last, t.size()));
    }
    double largest = 0;
    for (int p = 0; p < n_petals; ++p)
      if (std::abs(r.initial_petal_piston_nm[static_cast<std::size_t>(p)]) > largest)
        largest = std::abs(r.initial_petal_piston_nm[static_cast<std::size_t>(p)]), r.driven_petal = p + 1;
    if (r.driven_petal > 0) {
      r.driven_petal_initial_nm = against_others(r.initial_petal_piston_nm, weight, r.driven_petal - 1);
      r.driven_petal_final_nm = against_others(r.final_petal_piston_nm, weight, r.driven_petal - 1);
    }
  }
  r.open_loop_rms_nm = series.open_loop_rms_nm();
  r.modal_variance_nm2 = modal_frames > 0 ? Eigen::VectorXd(modal_sum / modal_frames * kNmPerM * kNmPerM)
                                          : Eigen::VectorXd();
  if (actuator_frames > 0) {
    const double nf = static_cast<double>(actuator_frames);
    r.actuator_position_rms_m = (x2 / nf).sqrt().matrix();
    r.actuator_position_max_m = xmax.matrix();
    r.actuator_force_rms_n = (f2 / nf).sqrt().matrix();
    r.actuator_force_max_n = fmax.matrix();
  }
  r.metrics = metrics.summary();
  r.fragment_petal = geometry::fragment_petals(metrics.fragment_labels(), static_cast<int>(r.metrics.fragments.size()),
                                     r.petal_labels);
  apply_thresholds(options.thresholds, r);
  return r;
}

Spread spread_of(const std::vector<double>& v) {
  Spread s;
  if (v.empty()) return s;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  double sum = 0.0, sum2 = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / static_cast<double>(v.size());
  for (double x : v) sum2 += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(sum2 / static_cast<double>(v.size()));
  return s;
}

MultiSeedValidation run_validation_seeds(const LoopInputs& inputs, const SimOptions& options,
                                         const metrics::MetricsOptions& metrics_options,
                                         const std::function<void(const SeedRun&)>& on_run,
                                         const FrameProgress& progress) {
  Problems problems;
  options.validate(problems, "validation");
  problems.throw_if_any("validation options");
  MultiSeedValidation out;
  const int n = options.n_seeds;
  std::vector<double> strehl, petal, tt, wf;
  for (int k = 0; k < n; ++k) {
    LoopInputs in = inputs;
    in.atmosphere.seed = inputs.atmosphere.seed + k;
    in.noise_seed = options.noise_seed + k;
    in.vibration_seed = inputs.vibration_seed + k;
    in.lwe.seed = inputs.lwe.seed + static_cast<std::uint64_t>(k);
    in.windshake.seed = inputs.windshake.seed + static_cast<std::uint64_t>(k);
    SimOptions o = options;
    o.noise_seed = in.noise_seed;
    ClosedLoop loop(in);
    const FrameProgress p = progress ? FrameProgress([&, k](long done, long total) {
      progress(static_cast<long>(k) * total + done, static_cast<long>(n) * total);
    })
                                     : FrameProgress();
    SeedRun run{in.atmosphere.seed, in.noise_seed, run_validation(loop, o, metrics_options, {}, p)};
    for (const std::string& f : run.result.failures)
      out.failures.push_back("seeds " + std::to_string(run.atmosphere_seed) + "/" + std::to_string(run.noise_seed) +
                             ": " + f);
    out.passed = out.passed && run.result.passed;
    strehl.push_back(run.result.metrics.strehl_peak);
    petal.push_back(run.result.max_petal_piston_rms_nm());
    tt.push_back(run.result.metrics.tt_jitter_wf_mas);
    wf.push_back(run.result.metrics.wavefront_rms_nm);
    if (on_run) on_run(run);
    out.runs.push_back(std::move(run));
  }
  // The worst run: the lowest Strehl (a NaN Strehl is the worst of all).
  for (int k = 1; k < n; ++k) {
    const double a = out.runs[k].result.metrics.strehl_peak, b = out.runs[out.worst].result.metrics.strehl_peak;
    if (std::isnan(b)) continue;
    if (std::isnan(a) || a < b) out.worst = k;
  }
  out.strehl_peak = spread_of(strehl);
  out.max_petal_piston_rms_nm = spread_of(petal);
  out.tt_jitter_wf_mas = spread_of(tt);
  out.wavefront_rms_nm = spread_of(wf);
  return out;
}

}  // namespace srtc::sim
