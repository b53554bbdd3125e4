#include "srtc/sim/closed_loop.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::sim {
namespace {

/// Fitting regularisation of the residual projector: G = B^T W B + alpha s I with this tiny
/// alpha keeps G invertible for modes the pupil barely sees without biasing the others (relative
/// penalty 1e-6 of the mean modal norm).
constexpr double kProjectorAlpha = 1e-6;

std::string dims(Eigen::Index r, Eigen::Index c) { return std::to_string(r) + " x " + std::to_string(c); }

}  // namespace

void ThresholdOptions::validate(Problems& problems, const std::string& path) const {
  check_range(problems, join_path(path, "min_strehl"), min_strehl, 0.0, 1.0);
  check_min(problems, join_path(path, "max_petal_piston_nm"), max_petal_piston_nm, 0.0);
  check_min(problems, join_path(path, "max_wavefront_rms_nm"), max_wavefront_rms_nm, 0.0);
  check_min(problems, join_path(path, "max_tt_jitter_mas"), max_tt_jitter_mas, 0.0);
  check_min(problems, join_path(path, "max_warmup_residual_ratio"), max_warmup_residual_ratio, 0.0);
}

void SimOptions::validate(Problems& problems, const std::string& path) const {
  check_range(problems, join_path(path, "n_frames"), n_frames, 1, kMaxFrames);
  check_min(problems, join_path(path, "warmup_frames"), warmup_frames, 0);
  if (warmup_frames >= n_frames)
    problems.add(join_path(path, "warmup_frames"), value_text(warmup_frames),
                 "must be < validation.n_frames (" + value_text(n_frames) + ")");
  check_greater(problems, join_path(path, "science_wavelength_m"), science_wavelength_m, 0.0);
  if (!(science_wavelength_m >= wfs::kMinWavelengthM && science_wavelength_m <= wfs::kMaxWavelengthM))
    problems.add(join_path(path, "science_wavelength_m"), value_text(science_wavelength_m),
                 "must be in [" + value_text(wfs::kMinWavelengthM) + ", " + value_text(wfs::kMaxWavelengthM) + "] m");
  if (ncpa_zernike_nm.size() > static_cast<std::size_t>(kMaxNcpaZernike))
    problems.add(join_path(path, "ncpa_zernike_nm"), std::to_string(ncpa_zernike_nm.size()) + " values",
                 "must hold at most " + std::to_string(kMaxNcpaZernike) + " Zernike coefficients");
  m4_misregistration.validate(problems, join_path(path, "m4_misregistration"));
  check_range(problems, join_path(path, "true_m4_coupling"), true_m4_coupling, 0.0, 0.99);
  check_min(problems, join_path(path, "open_loop_frames"), open_loop_frames, 0);
  check_min(problems, join_path(path, "initial_cm_frames"), initial_cm_frames, 0);
  check_range(problems, join_path(path, "n_seeds"), n_seeds, 1, 1000);
  validate_scenarios(problems, path);
  validate_true_system(problems, path);
  thresholds.validate(problems, join_path(path, "thresholds"));
}

void SimOptions::validate_scenarios(Problems& problems, const std::string& path) const {
  const auto item = [&](const char* key, std::size_t i) { return join_path(path, key) + "[" + std::to_string(i) + "]"; };
  // Water-vapour NCPA.
  check_min(problems, join_path(path, "ncpa_water_vapour_rms_nm"), ncpa_water_vapour_rms_nm, 0.0);
  check_range(problems, join_path(path, "ncpa_water_vapour_n_zernike"), ncpa_water_vapour_n_zernike, 1,
              kMaxWaterVapourZernike);
  // Initial petal error (the petal count is checked against the pupil where it is known:
  // sim::apply_scenarios, ClosedLoop).
  if (initial_petal_piston_nm.size() > static_cast<std::size_t>(kMaxPetals))
    problems.add(join_path(path, "initial_petal_piston_nm"), std::to_string(initial_petal_piston_nm.size()) + " values",
                 "must hold at most one piston per petal (" + std::to_string(kMaxPetals) + ")");
  for (std::size_t i = 0; i < initial_petal_piston_nm.size(); ++i)
    if (!std::isfinite(initial_petal_piston_nm[i]))
      problems.add(item("initial_petal_piston_nm", i), value_text(initial_petal_piston_nm[i]), "must be finite [nm]");
  if (initial_petal_pattern != "none" && initial_petal_pattern != "single" && initial_petal_pattern != "vortex")
    problems.add(join_path(path, "initial_petal_pattern"), "\"" + initial_petal_pattern + "\"",
                 "must be none, single or vortex");
  if (!std::isfinite(initial_petal_amplitude_nm))
    problems.add(join_path(path, "initial_petal_amplitude_nm"), value_text(initial_petal_amplitude_nm), "must be finite [nm]");
  check_range(problems, join_path(path, "initial_petal"), initial_petal, 1, kMaxPetals);
  // Vibration lines: parallel lists.
  const std::size_t n = vibration_frequency_hz.size();
  if (n > static_cast<std::size_t>(kMaxVibrationLines))
    problems.add(join_path(path, "vibration_frequency_hz"), std::to_string(n) + " lines",
                 "must hold at most " + std::to_string(kMaxVibrationLines) + " lines");
  const auto same_size = [&](const char* key, std::size_t size, bool may_be_empty) {
    if (size != n && !(may_be_empty && size == 0))
      problems.add(join_path(path, key), std::to_string(size) + " values",
                   std::string("must have one value per vibration line (") + std::to_string(n) +
                       " in vibration_frequency_hz)" + (may_be_empty ? " or be empty" : ""));
  };
  same_size("vibration_amplitude_mas", vibration_amplitude_mas.size(), false);
  same_size("vibration_axis", vibration_axis.size(), true);
  same_size("vibration_damping", vibration_damping.size(), true);
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(vibration_frequency_hz[i]) || !(vibration_frequency_hz[i] > 0))
      problems.add(item("vibration_frequency_hz", i), value_text(vibration_frequency_hz[i]), "must be a finite number > 0 [Hz]");
  for (std::size_t i = 0; i < vibration_amplitude_mas.size(); ++i)
    if (!std::isfinite(vibration_amplitude_mas[i]) || !(vibration_amplitude_mas[i] >= 0))
      problems.add(item("vibration_amplitude_mas", i), value_text(vibration_amplitude_mas[i]),
                   "must be a finite number >= 0 [mas rms]");
  for (std::size_t i = 0; i < vibration_axis.size(); ++i) {
    VibrationAxis a{};
    if (!parse_vibration_axis(vibration_axis[i], a))
      problems.add(item("vibration_axis", i), "\"" + vibration_axis[i] + "\"", "must be x, y or both");
  }
  for (std::size_t i = 0; i < vibration_damping.size(); ++i)
    if (!(vibration_damping[i] >= 0 && vibration_damping[i] < 1))
      problems.add(item("vibration_damping", i), value_text(vibration_damping[i]),
                   "must be in [0, 1) (0 = pure sine, else the damping ratio of the resonance)");
  // Low-wind effect (lwe.hpp) and wind shake (vibrations.hpp).
  const auto finite_min = [&](const char* key, double v, double min, const char* unit) {
    if (!std::isfinite(v) || !(v >= min))
      problems.add(join_path(path, key), value_text(v), "must be a finite number >= " + value_text(min) + unit);
  };
  finite_min("lwe_mu", lwe_mu, 0.0, "");
  finite_min("lwe_rms_nm", lwe_rms_nm, 0.0, " [nm]");
  finite_min("lwe_tiptilt_fraction", lwe_tiptilt_fraction, 0.0, "");
  finite_min("lwe_ramp_s", lwe_ramp_s, 0.0, " [s]");
  if (!std::isfinite(lwe_time_constant_s) || !(lwe_time_constant_s > 0))
    problems.add(join_path(path, "lwe_time_constant_s"), value_text(lwe_time_constant_s), "must be a finite time > 0 [s]");
  if (!lwe_fits.empty() && (!std::isfinite(lwe_fits_rate_hz) || !(lwe_fits_rate_hz > 0)))
    problems.add(join_path(path, "lwe_fits_rate_hz"), value_text(lwe_fits_rate_hz),
                 "must be a finite rate > 0 [frames/s] when validation.lwe_fits is set");
  finite_min("windshake_rms_mas", windshake_rms_mas, 0.0, " [mas]");
}

geometry::Map simulated_pupil(const geometry::PupilOptions& pupil, double rotation_deg,
                              const geometry::SquareGrid& grid) {
  return geometry::ElPupil(pupil).rotated(rotation_deg).sample(grid);
}

double ClosedLoop::weighted_rms(const geometry::Map& opd, const geometry::Map& weight) {
  const double sw = weight.sum();
  if (!(sw > 0)) return 0.0;
  const double mean = (opd * weight).sum() / sw;
  return std::sqrt(std::max(0.0, ((opd - mean).square() * weight).sum() / sw));
}

ClosedLoop::~ClosedLoop() = default;

ClosedLoop::ClosedLoop(LoopInputs inputs)
    : in_(std::move(inputs)), controller_(in_.controller), ccs_(in_.ccs), rng_(static_cast<unsigned>(in_.noise_seed)) {
  const geometry::WfsGrid wfs_grid(in_.wfs.grid);
  grid_ = wfs_grid.pupil_grid();
  const geometry::ElPupil pupil = geometry::ElPupil(in_.pupil).rotated(in_.rotation_deg);
  pupil_map_ = pupil.sample(grid_);
  petals_ = pupil.petal_labels(grid_);

  // PWFS of the simulated pupil (the true sensor: true_system.hpp), with the calibration's valid
  // subapertures.
  wfs_ = make_true_pwfs(pupil_map_, in_.wfs, in_.true_errors, in_.valid_subapertures);
  if (in_.s2m.cols() != wfs_->n_signals())
    throw DimensionMismatch(expected_got("CM s2m columns (= PWFS signals)", std::to_string(wfs_->n_signals()),
                                         std::to_string(in_.s2m.cols()),
                                         "the CM was made for other valid subapertures or signal type: pass the "
                                         "calibration directory (--calibration) or the matching configuration"));
  if (in_.m2c.cols() != in_.s2m.rows())
    throw DimensionMismatch(expected_got("m2c columns (= CM modes)", std::to_string(in_.s2m.rows()),
                                         std::to_string(in_.m2c.cols()), "m2c and s2m must come from the same CM"));
  if (in_.s2m_initial.size() > 0 && (in_.s2m_initial.rows() != in_.s2m.rows() || in_.s2m_initial.cols() != in_.s2m.cols()))
    throw DimensionMismatch(expected_got("initial CM", dims(in_.s2m.rows(), in_.s2m.cols()),
                                         dims(in_.s2m_initial.rows(), in_.s2m_initial.cols()),
                                         "the initial CM must come from the same calibration"));

  // True M4 influence functions at the simulation's angle and mis-registration.
  const dm::M4 m4(in_.m4);
  if (m4.n_actuators() != in_.m2c.rows())
    throw DimensionMismatch(expected_got("m2c rows (= M4 actuators of the true model)", std::to_string(m4.n_actuators()),
                                         std::to_string(in_.m2c.rows()),
                                         "the true M4 model (m4:, validation.true_m4_coupling) must have the CM's actuators"));
  // IF model error (true_system.hpp): width factors s_a inside c2p, gains g_a on its columns.
  const Eigen::SparseMatrix<double> c2p =
      true_c2p(m4, grid_, in_.pupil.rotation_deg + in_.rotation_deg, in_.m4_misregistration, in_.true_errors);
  c2p_ = c2p.cast<float>();
  c2p_.makeCompressed();

  // Controller and CCS.
  const int n_modes = static_cast<int>(in_.s2m.rows());
  controller_.prepare(n_modes);
  const Eigen::SparseMatrix<double>& k = in_.stiffness_n_per_m.size() > 0 ? in_.stiffness_n_per_m : m4.stiffness_n_per_m();
  ccs_.prepare(in_.m2c, k, frame_period_s());

  // Atmosphere on the pupil grid.
  if (in_.turbulence) atmosphere_ = std::make_unique<atmos::Atmosphere>(in_.atmosphere, grid_, frame_period_s());

  const Eigen::Index np = grid_.size();
  for (const geometry::Map* m : {&in_.static_opd_m, &in_.ncpa_opd_m})
    if (m->size() > 0 && (m->rows() != grid_.n || m->cols() != grid_.n))
      throw DimensionMismatch(expected_got("static / NCPA OPD map", dims(grid_.n, grid_.n), dims(m->rows(), m->cols()),
                                           "sample it on the PWFS pupil grid"));

  // Modal projector Q = G^-1 m2c^T, G = m2c^T c2p^T W c2p m2c (fitting module, tiny alpha).
  const Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(pupil_map_.data(), np);
  w_ = (w / w.sum()).cast<float>();
  if (in_.modal_residuals) {
    fitting::FittingOptions fo;
    fo.alpha_f = kProjectorAlpha;
    const fitting::FittingCache cache =
        fitting::build_fitting_cache(c2p, w, in_.m2c.cast<double>(), Eigen::VectorXd::Ones(n_modes), fo);
    q_ = cache.q;
  }

  // Initial petal pistons on the simulated pupil's petal labels.
  if (!in_.initial_petal_piston_m.empty()) {
    const int n_petals = pupil.n_petals();
    if (in_.initial_petal_piston_m.size() > static_cast<std::size_t>(n_petals))
      throw ConfigError(expected_got("initial petal pistons (validation.initial_petal_piston_nm)",
                                     "at most one per petal of the pupil (" + std::to_string(n_petals) + ")",
                                     std::to_string(in_.initial_petal_piston_m.size()) + " values"));
    for (double v : in_.initial_petal_piston_m)
      if (!std::isfinite(v))
        throw ConfigError("initial petal pistons (validation.initial_petal_piston_nm): " + value_text(v) + " (must be finite)");
    petal_opd_ = geometry::Map::Zero(grid_.n, grid_.n);
    for (Eigen::Index i = 0; i < petal_opd_.size(); ++i)
      if (petals_(i) > 0 && petals_(i) <= static_cast<int>(in_.initial_petal_piston_m.size()))
        petal_opd_(i) = in_.initial_petal_piston_m[static_cast<std::size_t>(petals_(i) - 1)];
  }
  // Low-wind effect on the simulated pupil's petals (lwe.hpp).
  lwe_ = LowWindEffect(in_.lwe, grid_, pupil_map_, petals_, frame_period_s(), in_.open_loop_frames);
  // Wind shake from its PSD (vibrations.hpp).
  if (!in_.windshake.psd.empty()) windshake_ = synthesize_windshake(in_.windshake, frame_period_s());
  // Vibration tilt planes and their generator.
  if (!in_.vibrations.empty() || !windshake_.x_rad.empty()) {
    if (!in_.vibrations.empty())
      vibrations_ = Vibrations(in_.vibrations, frame_period_s(), static_cast<std::uint64_t>(in_.vibration_seed));
    x_map_.resize(grid_.n, grid_.n);
    y_map_.resize(grid_.n, grid_.n);
    for (int ix = 0; ix < grid_.n; ++ix)
      for (int iy = 0; iy < grid_.n; ++iy) {
        x_map_(iy, ix) = grid_.x_m(ix);
        y_map_(iy, ix) = grid_.y_m(iy);
      }
  }

  stats_model_ = metrics::ResidualStatisticsModel(grid_, pupil_map_);
  image_ = Eigen::ArrayXXd::Zero(2 * wfs_grid.n_subapertures(), 2 * wfs_grid.n_subapertures());
  signals_d_ = Eigen::VectorXd::Zero(wfs_->n_signals());
  turb_ = geometry::Map::Zero(grid_.n, grid_.n);
  wfs_res_ = turb_;
  sci_res_ = turb_;
  x_ = Eigen::VectorXf::Zero(in_.m2c.rows());
  // Delay line of applied shapes, with the controller's n + f split (controller.hpp).
  shape_line_.assign(static_cast<std::size_t>(controller_.delay_whole() + 2), Eigen::VectorXf::Zero(in_.m2c.rows()));
  shape_head_ = 0;
  opd_m4_ = Eigen::VectorXf::Zero(np);
  r_f_ = Eigen::VectorXf::Zero(np);
  signals_ = Eigen::VectorXf::Zero(in_.s2m.cols());
  error_ = Eigen::VectorXf::Zero(n_modes);
  applied_ = Eigen::VectorXf::Zero(n_modes);
  zero_modes_ = Eigen::VectorXf::Zero(n_modes);
  u_ = Eigen::VectorXf::Zero(in_.m2c.rows());
  modal_ = in_.modal_residuals ? Eigen::VectorXf::Zero(n_modes) : Eigen::VectorXf();
}

void ClosedLoop::step() {
  Timer t;
  const Eigen::Index np = grid_.size();
  // Open-loop phase phi_k.
  if (atmosphere_) {
    if (frame_ > 0) atmosphere_->advance();
    atmosphere_->opd(turb_, wfs_->worker_pool());  // the PWFS's frame workers: bit-identical to the serial sum
  } else {
    turb_.setZero();
  }
  if (in_.static_opd_m.size() > 0) turb_ += in_.static_opd_m;
  if (petal_opd_.size() > 0) turb_ += petal_opd_;
  if (!vibrations_.empty() || !windshake_.x_rad.empty()) {
    vib_x_ = vib_y_ = 0.0;
    if (!vibrations_.empty()) vibrations_.next(vib_x_, vib_y_);
    if (!windshake_.x_rad.empty()) {
      const auto i = static_cast<std::size_t>(frame_ % static_cast<long>(windshake_.x_rad.size()));
      vib_x_ += windshake_.x_rad[i];
      vib_y_ += windshake_.y_rad[i];
    }
    turb_ += vib_x_ * x_map_ + vib_y_ * y_map_;
  }
  if (!lwe_.empty()) lwe_.add_next(turb_);
  profile_.atmosphere_s += t.elapsed_s();
  t.reset();

  // M4 surface x = m2c y_{k-1} = (1 - f) m2c a_{k-1-n} + f m2c a_{k-2-n} from the applied shapes,
  // and its OPD c2p x (float).
  {
    const int size = static_cast<int>(shape_line_.size()), n = controller_.delay_whole();
    const float f = controller_.delay_fraction();
    const auto& s0 = shape_line_[static_cast<std::size_t>(((shape_head_ - n) % size + size) % size)];
    const auto& s1 = shape_line_[static_cast<std::size_t>(((shape_head_ - n - 1) % size + size) % size)];
    x_ = (1.0f - f) * s0 + f * s1;
  }
  opd_m4_.noalias() = c2p_ * x_;
  Eigen::Map<Eigen::ArrayXd> res(wfs_res_.data(), np);
  res = Eigen::Map<const Eigen::ArrayXd>(turb_.data(), np) - opd_m4_.cast<double>().array();
  profile_.mirror_s += t.elapsed_s();
  t.reset();

  // PWFS with noise.
  wfs_->detector_image(wfs_res_, image_);
  wfs_->add_noise(image_, rng_);
  wfs_->signals(image_, signals_d_);
  signals_ = signals_d_.cast<float>();
  profile_.wfs_s += t.elapsed_s();
  t.reset();

  // CM: e = s2m s.
  const bool open = frame_ < in_.open_loop_frames;
  const bool initial = in_.s2m_initial.size() > 0 && frame_ < in_.open_loop_frames + in_.initial_cm_frames;
  linalg::gemv(initial ? in_.s2m_initial : in_.s2m, signals_, error_);
  profile_.cm_s += t.elapsed_s();
  t.reset();

  // Controller, CCS, echo. Open loop: the request is replaced by zero (mirror stays flat).
  const Eigen::VectorXf& request = controller_.step(open ? zero_modes_ : error_);
  profile_.control_s += t.elapsed_s();
  t.reset();
  ccs_frame_ = ccs_.apply(request, applied_);
  profile_.ccs_s += t.elapsed_s();
  t.reset();
  controller_.accept(applied_);
  shape_head_ = (shape_head_ + 1) % static_cast<int>(shape_line_.size());
  shape_line_[static_cast<std::size_t>(shape_head_)] = ccs_.applied_positions();
  profile_.control_s += t.elapsed_s();
  t.reset();

  // Science path and modal projection of the residual.
  sci_res_ = wfs_res_;
  if (in_.ncpa_opd_m.size() > 0) sci_res_ += in_.ncpa_opd_m;
  // Once per frame, for every observer (residual_statistics.hpp; the same sums as weighted_rms).
  stats_ = stats_model_.compute(sci_res_);
  last_turb_rms_ = stats_model_.rms(turb_);
  if (in_.modal_residuals) {
    // u = c2p^T W r with W r = (w r - w (w . r)) / sum(w)  (piston removed, pupil mean metric).
    r_f_ = res.cast<float>();
    const float mean = w_.dot(r_f_);
    r_f_ = (w_.array() * (r_f_.array() - mean)).matrix();
    u_.noalias() = c2p_.transpose() * r_f_;
    linalg::gemv(q_, u_, modal_);
  }
  profile_.modal_s += t.elapsed_s();
  t.reset();

  const FrameView view{frame_, sci_res_, wfs_res_, turb_, modal_, ccs_frame_, stats_, last_turb_rms_};
  for (auto& o : observers_) o(view);
  profile_.observers_s += t.elapsed_s();
  ++profile_.frames;
  ++frame_;
}

void ClosedLoop::run(int n_frames) {
  for (int i = 0; i < n_frames; ++i) step();
}

}  // namespace srtc::sim
