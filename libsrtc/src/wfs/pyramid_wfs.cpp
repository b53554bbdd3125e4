// Modulated pyramid WFS, Fourier-optics model (see pyramid_wfs.hpp and libsrtc/doc/pyramid_model.md).
#include "srtc/wfs/pyramid_wfs.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include "srtc/core/error.hpp"
#include "srtc/core/threads.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/fft.hpp"

namespace srtc::wfs {
namespace {

constexpr EnumName<FieldStop> kFieldStopNames[] = {
    {FieldStop::kNone, "none"}, {FieldStop::kRound, "round"}, {FieldStop::kSquare, "square"}};
constexpr EnumName<SignalType> kSignalNames[] = {{SignalType::kSlopes, "slopes"},
                                                 {SignalType::kFullFrame, "full_frame"}};
constexpr EnumName<Normalisation> kNormNames[] = {{Normalisation::kMeanFlux, "mean_flux"},
                                                  {Normalisation::kIncidentFlux, "incident_flux"}};

/// Guard band of the automatic FFT size between neighbouring pupil images and between an image and
/// its periodic copy, in subapertures (diffraction and modulation spread light over the edge).
constexpr int kAutoGuardSubapertures = 1;
/// Number of faces of the pyramid.
constexpr int kFaces = 4;

/// True when n is even and has no prime factor above 5 (fast FFTW sizes).
bool is_fft_friendly(int n) {
  if (n % 2 != 0) return false;
  for (int f : {2, 3, 5})
    while (n % f == 0) n /= f;
  return n == 1;
}

/// Focal-plane frequency of FFT index f on the half-pixel shifted grid: f + 1/2 folded into (-N/2, N/2).
inline double nu(int f, int n) { return f < n / 2 ? f + 0.5 : f + 0.5 - n; }

/// Quadrant index 0..3 (I1..I4) of signs (sx, sy).
inline int quadrant_of(bool right, bool up) { return up ? (right ? 0 : 1) : (right ? 3 : 2); }

}  // namespace

std::string_view to_string(FieldStop f) { return enum_to_string(f, kFieldStopNames); }
bool parse(std::string_view text, FieldStop& out) { return enum_parse(text, out, kFieldStopNames); }
std::vector<std::string_view> enum_names(FieldStop) { return enum_names_of(kFieldStopNames); }
std::string_view to_string(SignalType s) { return enum_to_string(s, kSignalNames); }
bool parse(std::string_view text, SignalType& out) { return enum_parse(text, out, kSignalNames); }
std::vector<std::string_view> enum_names(SignalType) { return enum_names_of(kSignalNames); }
std::string_view to_string(Normalisation n) { return enum_to_string(n, kNormNames); }
bool parse(std::string_view text, Normalisation& out) { return enum_parse(text, out, kNormNames); }
std::vector<std::string_view> enum_names(Normalisation) { return enum_names_of(kNormNames); }

void PyramidOptions::validate(Problems& problems, const std::string& path) const {
  grid.validate(problems, path);
  check_greater(problems, join_path(path, "wavelength_m"), wavelength_m, 0.0);
  check_greater(problems, join_path(path, "frame_rate_hz"), frame_rate_hz, 0.0);
  check_greater(problems, join_path(path, "lambda_over_d_diameter_m"), lambda_over_d_diameter_m, 0.0);
  check_min(problems, join_path(path, "modulation_radius_lambda_over_d"), modulation_radius_lambda_over_d, 0.0);
  if (!(modulation_points == -1 || modulation_points >= 1))
    problems.add(join_path(path, "modulation_points"), value_text(modulation_points),
                 "must be -1 (automatic) or >= 1: a modulated pyramid needs at least one modulation point");
  check_greater(problems, join_path(path, "modulation_error_factor"), modulation_error_factor, 0.0);
  if (!(fft_size == 0 || (fft_size >= 2 && fft_size % 2 == 0)))
    problems.add(join_path(path, "fft_size"), value_text(fft_size), "must be 0 (automatic) or an even size >= 2");
  check_greater(problems, join_path(path, "min_samples_per_lambda_over_d"), min_samples_per_lambda_over_d, 0.0);
  if (field_stop != FieldStop::kNone)
    check_greater(problems, join_path(path, "field_stop_size_lambda_over_d"), field_stop_size_lambda_over_d, 0.0);
  if (!(face_shifts_px.empty() || face_shifts_px.size() == 2 * kFaces))
    problems.add(join_path(path, "face_shifts_px"), value_text(face_shifts_px.size()) + " values",
                 "must be empty or hold 8 values x1, y1, ..., x4, y4");
  check_range(problems, join_path(path, "n_threads"), n_threads, 0, geometry::kMaxThreads);
  // Physical ranges (upper bounds keep the FFT and modulation loops bounded).
  if (!(wavelength_m >= kMinWavelengthM && wavelength_m <= kMaxWavelengthM))
    problems.add(join_path(path, "wavelength_m"), value_text(wavelength_m),
                 "must be in [" + value_text(kMinWavelengthM) + ", " + value_text(kMaxWavelengthM) + "] m (EUV to far infrared)");
  if (!(frame_rate_hz <= kMaxFrameRateHz))
    problems.add(join_path(path, "frame_rate_hz"), value_text(frame_rate_hz), "must be <= " + value_text(kMaxFrameRateHz) + " Hz");
  if (!(lambda_over_d_diameter_m <= geometry::kMaxSizeM))
    problems.add(join_path(path, "lambda_over_d_diameter_m"), value_text(lambda_over_d_diameter_m),
                 "must be <= " + value_text(geometry::kMaxSizeM) + " m");
  if (!(modulation_radius_lambda_over_d <= kMaxLambdaOverD))
    problems.add(join_path(path, "modulation_radius_lambda_over_d"), value_text(modulation_radius_lambda_over_d),
                 "must be <= " + value_text(kMaxLambdaOverD));
  if (modulation_points > kMaxModulationPoints)
    problems.add(join_path(path, "modulation_points"), value_text(modulation_points), "must be <= " + value_text(kMaxModulationPoints));
  if (fft_size > kMaxFftSize)
    problems.add(join_path(path, "fft_size"), value_text(fft_size), "must be <= " + value_text(kMaxFftSize));
  if (!(min_samples_per_lambda_over_d <= kMaxLambdaOverD))
    problems.add(join_path(path, "min_samples_per_lambda_over_d"), value_text(min_samples_per_lambda_over_d),
                 "must be <= " + value_text(kMaxLambdaOverD));
  if (field_stop != FieldStop::kNone && !(field_stop_size_lambda_over_d <= 100 * kMaxLambdaOverD))
    problems.add(join_path(path, "field_stop_size_lambda_over_d"), value_text(field_stop_size_lambda_over_d),
                 "must be <= " + value_text(100 * kMaxLambdaOverD));
  noise.validate(problems, join_path(path, "noise"));
}

int resolved_modulation_points(const PyramidOptions& o) {
  if (o.modulation_points > 0) return o.modulation_points;
  if (o.modulation_radius_lambda_over_d <= 0.0) return 1;
  const int n = kFaces * static_cast<int>(std::ceil(2.0 * units::kPi * o.modulation_radius_lambda_over_d / kFaces));
  return std::max(n, kFaces);
}

PyramidLayout make_layout(const PyramidOptions& o) {
  PyramidLayout l;
  l.n_sub = o.grid.n_subapertures;
  l.p = o.grid.pixels_per_subaperture;
  l.n_pupil = l.n_sub * l.p;
  l.pixel_m = o.grid.grid_span_m / l.n_pupil;
  const double d_px = o.lambda_over_d_diameter_m / l.pixel_m;  // pupil pixels across D
  if (o.fft_size == 0) {
    const int guard = kAutoGuardSubapertures * l.p;
    int n = std::max(2 * (l.n_pupil + guard), static_cast<int>(std::ceil(o.min_samples_per_lambda_over_d * d_px)));
    while (!is_fft_friendly(n) || 2 * (n / 4) < l.n_pupil + guard ||
           n - 2 * (n / 4) < l.n_pupil + guard)
      ++n;
    l.n_fft = n;
  } else {
    l.n_fft = o.fft_size;
  }
  l.image_shift = l.n_fft / 4;
  l.pupil_offset = (l.n_fft - l.n_pupil) / 2;
  l.samples_per_lambda_over_d = l.n_fft / d_px;
  const int s = l.image_shift;
  if (2 * s < l.n_pupil || l.n_fft - 2 * s < l.n_pupil)
    throw ConfigError("wfs.fft_size: " + std::to_string(l.n_fft) +
                      " is too small for the four pupil images (expected >= 2 x " + std::to_string(l.n_pupil) +
                      " pupil pixels so that images of " + std::to_string(l.n_pupil) +
                      " pixels shifted by N/4 do not overlap; use 0 for automatic)");
  if (l.samples_per_lambda_over_d < o.min_samples_per_lambda_over_d)
    throw ConfigError("wfs.fft_size: " + std::to_string(l.n_fft) + " gives " +
                      std::to_string(l.samples_per_lambda_over_d) + " samples per lambda/D (expected >= " +
                      std::to_string(o.min_samples_per_lambda_over_d) +
                      ", wfs.min_samples_per_lambda_over_d; need N >= " +
                      std::to_string(static_cast<int>(std::ceil(o.min_samples_per_lambda_over_d * d_px))) + ")");
  for (int q = 0; q < kFaces; ++q) {
    l.image_x0[q] = l.pupil_offset + kQuadrantSignX[q] * s;
    l.image_y0[q] = l.pupil_offset + kQuadrantSignY[q] * s;
  }
  return l;
}

struct PyramidModel::Impl {
  linalg::Fft2f forward, backward;
  std::vector<std::complex<float>> mask;                  // M / N^2, N x N
  std::vector<std::vector<std::complex<float>>> phasors;  // per k: A exp(i (tilt_k + ramp)) on the pupil
  // Plans without FFTW's buffered algorithms: their executions allocate nothing (the closed
  // loop's frame is allocation-free, tests/sim/closed_loop_test.cpp).
  Impl(int n, int n_threads)
      : forward(n, 1, linalg::FftDirection::kForward, linalg::FftPlanning::kMeasure, n_threads,
                linalg::FftAllocation::kNone),
        backward(n, 1, linalg::FftDirection::kBackward, linalg::FftPlanning::kMeasure, n_threads,
                 linalg::FftAllocation::kNone) {}
};

PyramidModel::~PyramidModel() = default;

PyramidModel::PyramidModel(const geometry::Map& pupil, const PyramidOptions& options, int fft_threads)
    : options_(options), pupil_(pupil) {
  Problems problems;
  options_.validate(problems, "wfs");
  problems.throw_if_any("pyramid WFS options");
  if (fft_threads < 1 || fft_threads > geometry::kMaxThreads)
    throw InvalidArgument(expected_got("PyramidModel fft_threads", "1 to " + std::to_string(geometry::kMaxThreads),
                                       std::to_string(fft_threads)));
  layout_ = make_layout(options_);
  const auto& l = layout_;
  if (pupil.rows() != l.n_pupil || pupil.cols() != l.n_pupil)
    throw DimensionMismatch(expected_got("PyramidWfs pupil", std::to_string(l.n_pupil) + "x" + std::to_string(l.n_pupil),
                                         std::to_string(pupil.rows()) + "x" + std::to_string(pupil.cols()),
                                         "sample the pupil on WfsGrid(options.grid).pupil_grid()"));
  const int n = l.n_fft;
  impl_ = std::make_unique<Impl>(n, fft_threads);

  // Modulation: alpha_k = 2 pi r pixel_m / D (cos theta_k, sin theta_k), theta_k = 2 pi k / n_mod.
  const int n_mod = resolved_modulation_points(options_);
  const double r = options_.modulation_radius_lambda_over_d * options_.modulation_error_factor;
  const double alpha = 2.0 * units::kPi * r * l.pixel_m / options_.lambda_over_d_diameter_m;
  for (int k = 0; k < n_mod; ++k) {
    const double theta = 2.0 * units::kPi * k / n_mod;
    tilts_.emplace_back(alpha * std::cos(theta), alpha * std::sin(theta));
    weights_.push_back(1.0 / n_mod);
  }

  // Focal-plane mask M = field stop x exp(i Phi), Phi = -2 pi (nu_x dx_q + nu_y dy_q) / N on face q.
  impl_->mask.resize(static_cast<std::size_t>(n) * n);
  const double fs_half = 0.5 * options_.field_stop_size_lambda_over_d * l.samples_per_lambda_over_d;
  const double inv_n2 = 1.0 / (static_cast<double>(n) * n);
  for (int fx = 0; fx < n; ++fx)
    for (int fy = 0; fy < n; ++fy) {
      const double vx = nu(fx, n), vy = nu(fy, n);
      double stop = 1.0;
      if (options_.field_stop == FieldStop::kRound) stop = (vx * vx + vy * vy <= fs_half * fs_half) ? 1.0 : 0.0;
      if (options_.field_stop == FieldStop::kSquare) stop = (std::max(std::abs(vx), std::abs(vy)) <= fs_half) ? 1.0 : 0.0;
      const int q = quadrant_of(vx > 0, vy > 0);
      double dx = kQuadrantSignX[q] * l.image_shift, dy = kQuadrantSignY[q] * l.image_shift;
      if (!options_.face_shifts_px.empty()) {
        dx += options_.face_shifts_px[2 * q];
        dy += options_.face_shifts_px[2 * q + 1];
      }
      const double phi = -2.0 * units::kPi * (vx * dx + vy * dy) / n;
      impl_->mask[fy + static_cast<std::size_t>(n) * fx] =
          std::complex<float>(std::polar(stop * inv_n2, phi));
    }

  // Per-point pupil phasors A exp(i (alpha_k . (x - c) + ramp)).
  const double c = 0.5 * (l.n_pupil - 1);
  impl_->phasors.assign(n_mod, std::vector<std::complex<float>>(static_cast<std::size_t>(l.n_pupil) * l.n_pupil));
  for (int k = 0; k < n_mod; ++k)
    for (int ix = 0; ix < l.n_pupil; ++ix)
      for (int iy = 0; iy < l.n_pupil; ++iy) {
        const double ph = tilts_[k].x() * (ix - c) + tilts_[k].y() * (iy - c) +
                          ramp_phase_rad(l.pupil_offset + iy, l.pupil_offset + ix);
        impl_->phasors[k][iy + static_cast<std::size_t>(l.n_pupil) * ix] =
            std::complex<float>(std::polar(pupil_(iy, ix), ph));
      }

  // Photometry: photons through the collecting area sum(t) pixel^2; the model carries sum(t^2) units
  // of intensity (Parseval), hence q = N_ph / sum(t^2).
  const double area_m2 = pupil_.sum() * l.pixel_m * l.pixel_m;
  photons_per_frame_ = options_.noise.zero_point_ph_s_m2 * std::pow(10.0, -0.4 * options_.noise.magnitude) *
                       options_.noise.throughput * area_m2 / options_.frame_rate_hz;
  const double energy = pupil_.square().sum();
  if (!(energy > 0.0))
    throw InvalidArgument(expected_got("PyramidWfs pupil", "a transmission map with some light", "an all-zero map"));
  // The options are finite and in range (validate), yet their product can leave the doubles: a
  // star of magnitude -30 at 1e-6 Hz, or one of magnitude 50 seen for 1 us, gives inf or 0 photons.
  if (!(std::isfinite(photons_per_frame_) && photons_per_frame_ > 0.0))
    throw InvalidArgument(expected_got(
        "photons per WFS frame (wfs.noise.zero_point_ph_s_m2 x 10^(-0.4 wfs.noise.magnitude) x wfs.noise.throughput x "
        "pupil area / wfs.frame_rate_hz)",
        "a finite number > 0", value_text(photons_per_frame_), "check the star's magnitude and the frame rate"));
  photon_scale_ = photons_per_frame_ / energy;
  incident_per_sub_ = photon_scale_ * l.p * l.p;
}

double PyramidModel::ramp_phase_rad(int iy, int ix) const { return -units::kPi * (ix + iy) / layout_.n_fft; }

std::complex<float>* PyramidModel::allocate_buffer() const {
  return linalg::Fft2f::allocate(static_cast<std::size_t>(layout_.n_fft) * layout_.n_fft);
}

void PyramidModel::release_buffer(std::complex<float>* buffer) noexcept { linalg::Fft2f::release(buffer); }

void PyramidModel::apply_optics(std::complex<float>* data) const {
  const int n = layout_.n_fft;
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy)
      data[iy + static_cast<std::size_t>(n) * ix] *= std::complex<float>(std::polar(1.0, ramp_phase_rad(iy, ix)));
  impl_->forward.execute(data);
  const std::size_t nn = static_cast<std::size_t>(n) * n;
  for (std::size_t i = 0; i < nn; ++i) data[i] *= impl_->mask[i];
  impl_->backward.execute(data);
}

namespace {

/// E_k = phasor_k x phase on the pupil block of buf, zero elsewhere; then L (FFT, mask, inverse FFT).
void propagate_point_into(const PyramidLayout& l, const std::complex<float>* phasor, const std::complex<float>* phase,
                          const std::vector<std::complex<float>>& mask, const linalg::Fft2f& forward,
                          const linalg::Fft2f& backward, std::complex<float>* buf) noexcept {
  const int n = l.n_fft, np = l.n_pupil, o = l.pupil_offset;
  const std::size_t nn = static_cast<std::size_t>(n) * n;
  const std::complex<float> zero(0.0f, 0.0f);
  std::fill(buf, buf + static_cast<std::size_t>(n) * o, zero);                       // columns left of the pupil
  std::fill(buf + static_cast<std::size_t>(n) * (o + np), buf + nn, zero);           // and right of it
  for (int ix = 0; ix < np; ++ix) {
    std::complex<float>* col = buf + static_cast<std::size_t>(n) * (o + ix);
    std::fill(col, col + o, zero);
    std::fill(col + o + np, col + n, zero);
    const std::complex<float>* a = phasor + static_cast<std::size_t>(np) * ix;
    if (phase) {
      const std::complex<float>* e = phase + static_cast<std::size_t>(np) * ix;
      for (int iy = 0; iy < np; ++iy) col[o + iy] = a[iy] * e[iy];
    } else {
      for (int iy = 0; iy < np; ++iy) col[o + iy] = a[iy];
    }
  }
  forward.execute(buf);
  for (std::size_t i = 0; i < nn; ++i) buf[i] *= mask[i];
  backward.execute(buf);
}

}  // namespace

void PyramidModel::propagate_point(const std::complex<float>* phase, int k, std::complex<float>* buffer) const noexcept {
  propagate_point_into(layout_, impl_->phasors[static_cast<std::size_t>(k)].data(), phase, impl_->mask, impl_->forward,
                       impl_->backward, buffer);
}

void PyramidModel::accumulate_face(const std::complex<float>* const* fields, int k0, int n_fields, int q,
                                   Eigen::ArrayXXf& acc_q) const noexcept {
  const auto& l = layout_;
  const int n = l.n_fft, np = l.n_pupil;
  for (int j = 0; j < n_fields; ++j) {
    const float w = static_cast<float>(weights_[static_cast<std::size_t>(k0 + j)]);
    const Eigen::Map<const Eigen::ArrayXXcf> out(fields[j], n, n);
    acc_q += w * out.block(l.image_y0[q], l.image_x0[q], np, np).abs2();
  }
}

Eigen::ArrayXXd PyramidModel::full_plane_intensity(const std::complex<float>* phase) const {
  const int n = layout_.n_fft;
  std::complex<float>* buf = allocate_buffer();
  Eigen::ArrayXXf full = Eigen::ArrayXXf::Zero(n, n);
  for (int k = 0; k < n_modulation_points(); ++k) {
    propagate_point(phase, k, buf);
    full += static_cast<float>(weights_[k]) * Eigen::Map<const Eigen::ArrayXXcf>(buf, n, n).abs2();
  }
  release_buffer(buf);
  return full.cast<double>() * photon_scale_;
}

void PyramidModel::bin_images(const ImageAccumulators& acc, Eigen::ArrayXXd& image) const {
  const auto& l = layout_;
  if (image.rows() != 2 * l.n_sub || image.cols() != 2 * l.n_sub) image.resize(2 * l.n_sub, 2 * l.n_sub);
  image.setZero();
  for (int q = 0; q < kFaces; ++q) {
    const int r0 = kQuadrantSignY[q] > 0 ? l.n_sub : 0, c0 = kQuadrantSignX[q] > 0 ? l.n_sub : 0;
    for (int ix = 0; ix < l.n_pupil; ++ix)
      for (int iy = 0; iy < l.n_pupil; ++iy) image(r0 + iy / l.p, c0 + ix / l.p) += acc[q](iy, ix);
  }
  image *= photon_scale_;
}

// ---- PyramidWfs: one sensor's frame data on a (possibly shared) model.

struct PyramidWfs::Buffers {
  std::vector<std::complex<float>*> buffer;  // one per worker, from the model's allocate_buffer()
  ~Buffers() {
    for (auto* b : buffer) PyramidModel::release_buffer(b);
  }
};

PyramidWfs::~PyramidWfs() = default;
PyramidWfs::PyramidWfs(PyramidWfs&&) noexcept = default;
PyramidWfs& PyramidWfs::operator=(PyramidWfs&&) noexcept = default;

namespace {

/// Frame workers and FFT threads of n_threads (0 = all cores) for a model of max_workers workers.
std::pair<int, int> split_threads(int n_threads, int max_workers) {
  const int threads = resolve_threads(n_threads);
  const int workers = std::max(1, std::min(threads, max_workers));
  return {workers, std::max(1, threads / workers)};
}

std::shared_ptr<const PyramidModel> make_model(const geometry::Map& pupil, const PyramidOptions& options) {
  // Validated again by the model; resolve_modulation_points needs valid options to bound its loop.
  Problems problems;
  options.validate(problems, "wfs");
  problems.throw_if_any("pyramid WFS options");
  const int max_workers = max_frame_workers(resolved_modulation_points(options));
  return std::make_shared<const PyramidModel>(pupil, options, split_threads(options.n_threads, max_workers).second);
}

}  // namespace

PyramidWfs::PyramidWfs(const geometry::Map& pupil, const PyramidOptions& options) : model_(make_model(pupil, options)) {
  set_up(split_threads(options.n_threads, model_->max_workers()).first);
}

PyramidWfs::PyramidWfs(std::shared_ptr<const PyramidModel> model, int n_workers) : model_(std::move(model)) {
  if (!model_) throw InvalidArgument("PyramidWfs: the shared model is null");
  if (n_workers < 1 || n_workers > WorkerPool::kMaxWorkers)
    throw InvalidArgument(expected_got("PyramidWfs n_workers", "1 to " + std::to_string(WorkerPool::kMaxWorkers),
                                       std::to_string(n_workers)));
  set_up(std::min(n_workers, model_->max_workers()));
}

void PyramidWfs::set_up(int n_workers) {
  const int np = model_->layout().n_pupil;
  phase_.resize(static_cast<std::size_t>(np) * np);
  for (auto& a : acc_) a = Eigen::ArrayXXf::Zero(np, np);
  buffers_ = std::make_unique<Buffers>();
  const int n_buffers = n_workers > 1 ? 2 * kPointsPerWorker * n_workers : 1;  // two groups in flight
  for (int b = 0; b < n_buffers; ++b) buffers_->buffer.push_back(model_->allocate_buffer());
  if (n_workers > 1) pool_ = std::make_unique<WorkerPool>(n_workers);
  compute_reference_and_valid();
}

geometry::SquareGrid PyramidWfs::pupil_grid() const { return {layout().n_pupil, layout().pixel_m}; }

void PyramidWfs::fill_phase(const geometry::Map& opd_m) {
  const int np = layout().n_pupil;
  if (opd_m.rows() != np || opd_m.cols() != np)
    throw DimensionMismatch(expected_got("OPD map", std::to_string(np) + "x" + std::to_string(np),
                                         std::to_string(opd_m.rows()) + "x" + std::to_string(opd_m.cols()),
                                         "the OPD [m] must be sampled on the pupil grid"));
  const double k0 = 2.0 * units::kPi / options().wavelength_m;
  for (int ix = 0; ix < np; ++ix)
    for (int iy = 0; iy < np; ++iy)
      phase_[iy + static_cast<std::size_t>(np) * ix] = std::complex<float>(std::polar(1.0, k0 * opd_m(iy, ix)));
}

void PyramidWfs::propagate_accumulate(const geometry::Map* opd_m) {
  if (opd_m) fill_phase(*opd_m);
  const std::complex<float>* phase = opd_m ? phase_.data() : nullptr;
  for (auto& a : acc_) a.setZero();
  const int n_mod = model_->n_modulation_points();
  std::complex<float>* const* buffer = buffers_->buffer.data();
  if (!pool_) {
    for (int k = 0; k < n_mod; ++k) {
      model_->propagate_point(phase, k, buffer[0]);
      for (int q = 0; q < kFaces; ++q) model_->accumulate_face(buffer, k, 1, q, acc_[q]);
    }
    return;
  }
  // Groups of g points (kPointsPerWorker per worker), pipelined over two buffer sets: run r propagates group r
  // into set r % 2 (tasks 0 .. n_fields - 1) while it adds group r - 1 (set (r - 1) % 2) to the
  // four faces (the next four tasks). Each face is one task, so each pixel adds its points in
  // the serial order whichever worker runs it.
  const int g = kPointsPerWorker * pool_->size();
  const int n_groups = (n_mod + g - 1) / g;
  for (int r = 0; r <= n_groups; ++r) {
    const int k0 = r * g, prev_k0 = k0 - g;
    const int n_fields = r < n_groups ? std::min(g, n_mod - k0) : 0;
    const int n_prev = r > 0 ? std::min(g, n_mod - prev_k0) : 0;
    std::complex<float>* const* fields = buffer + (r % 2) * g;
    const std::complex<float>* const* prev = buffer + ((r + 1) % 2) * g;
    auto task = [&](int t, int /*worker*/) {
      if (t < n_fields)
        model_->propagate_point(phase, k0 + t, fields[t]);
      else
        model_->accumulate_face(prev, prev_k0, n_prev, t - n_fields, acc_[static_cast<std::size_t>(t - n_fields)]);
    };
    pool_->run(n_fields + (r > 0 ? kFaces : 0), task);
  }
}

Eigen::ArrayXXd PyramidWfs::bin_images(const ImageAccumulators& acc) const {
  Eigen::ArrayXXd image;
  bin_images(acc, image);
  return image;
}

Eigen::ArrayXXd PyramidWfs::detector_image(const geometry::Map& opd_m) {
  Eigen::ArrayXXd image;
  detector_image(opd_m, image);
  return image;
}

void PyramidWfs::detector_image(const geometry::Map& opd_m, Eigen::ArrayXXd& image) {
  propagate_accumulate(&opd_m);
  bin_images(acc_, image);
}

Eigen::ArrayXXd PyramidWfs::full_plane_intensity(const geometry::Map& opd_m) {
  fill_phase(opd_m);
  return model_->full_plane_intensity(phase_.data());
}

double PyramidWfs::quadrant_flux(const Eigen::ArrayXXd& image, int n_sub, int q, int iy, int ix) {
  return image((kQuadrantSignY[q] > 0 ? n_sub : 0) + iy, (kQuadrantSignX[q] > 0 ? n_sub : 0) + ix);
}

void PyramidWfs::compute_reference_and_valid() {
  propagate_accumulate(nullptr);
  reference_image_ = bin_images(acc_);
  const int ns = layout().n_sub;
  // The valid set depends on the pupil and the threshold only: it is taken on the noise-free
  // image in the model's own intensity units (a fully illuminated subaperture carries p^2), not in
  // photons, which the star, the throughput and the frame rate scale (their 0 or inf made every
  // grid subaperture valid: 0 >= 0).
  const Eigen::ArrayXXd unit_image = bin_images(acc_) / photons_per_unit_intensity();
  const double thr = options().grid.valid_subaperture_threshold * layout().p * layout().p / kFaces;
  BoolMap valid = BoolMap::Constant(ns, ns, false);
  for (int ix = 0; ix < ns; ++ix)
    for (int iy = 0; iy < ns; ++iy)
      for (int q = 0; q < kFaces; ++q)
        if (quadrant_flux(unit_image, ns, q, iy, ix) >= thr) valid(iy, ix) = true;
  set_valid_subapertures(valid);
}

void PyramidWfs::set_valid_subapertures(const BoolMap& valid) {
  const int ns = layout().n_sub;
  if (valid.rows() != ns || valid.cols() != ns)
    throw DimensionMismatch(expected_got("valid subaperture mask", std::to_string(ns) + "x" + std::to_string(ns),
                                         std::to_string(valid.rows()) + "x" + std::to_string(valid.cols())));
  valid_ = valid;
  valid_index_.clear();
  for (int ix = 0; ix < ns; ++ix)
    for (int iy = 0; iy < ns; ++iy)
      if (valid_(iy, ix)) valid_index_.push_back(iy + ns * ix);
  if (valid_index_.empty())
    throw InvalidArgument(expected_got("valid subapertures", ">= 1", "0",
                                       "the pupil images are dark: check the pupil and wfs.valid_subaperture_threshold"));
  reference_ = raw_signals(reference_image_);
}

void PyramidWfs::set_reference_signals(const Eigen::VectorXd& reference) {
  if (reference.size() != n_signals())
    throw DimensionMismatch(expected_got("reference signals", std::to_string(n_signals()), std::to_string(reference.size())));
  reference_ = reference;
}

int PyramidWfs::n_signals() const {
  return (options().signal == SignalType::kSlopes ? 2 : kFaces) * n_valid_subapertures();
}

Eigen::VectorXd PyramidWfs::raw_signals(const Eigen::ArrayXXd& image) const {
  Eigen::VectorXd s;
  raw_signals(image, s);
  return s;
}

void PyramidWfs::raw_signals(const Eigen::ArrayXXd& image, Eigen::VectorXd& s) const {
  const int ns = layout().n_sub, nv = n_valid_subapertures();
  if (image.rows() != 2 * ns || image.cols() != 2 * ns)
    throw DimensionMismatch(expected_got("detector image", std::to_string(2 * ns) + "x" + std::to_string(2 * ns),
                                         std::to_string(image.rows()) + "x" + std::to_string(image.cols())));
  double norm = incident_flux_per_subaperture();
  if (options().normalisation == Normalisation::kMeanFlux) {
    double sum = 0.0;
    for (int idx : valid_index_)
      for (int q = 0; q < kFaces; ++q) sum += quadrant_flux(image, ns, q, idx % ns, idx / ns);
    norm = sum / nv;
  }
  const double inv = norm > 0.0 ? 1.0 / norm : 0.0;
  if (s.size() != n_signals()) s.resize(n_signals());
  for (int v = 0; v < nv; ++v) {
    const int iy = valid_index_[v] % ns, ix = valid_index_[v] / ns;
    const double i1 = quadrant_flux(image, ns, 0, iy, ix), i2 = quadrant_flux(image, ns, 1, iy, ix);
    const double i3 = quadrant_flux(image, ns, 2, iy, ix), i4 = quadrant_flux(image, ns, 3, iy, ix);
    if (options().signal == SignalType::kSlopes) {
      s[v] = (i1 - i2 + i4 - i3) * inv;
      s[nv + v] = (i1 + i2 - i3 - i4) * inv;
    } else {
      s[v] = i1 * inv;
      s[nv + v] = i2 * inv;
      s[2 * nv + v] = i3 * inv;
      s[3 * nv + v] = i4 * inv;
    }
  }
}

Eigen::VectorXd PyramidWfs::signals(const Eigen::ArrayXXd& image) const { return raw_signals(image) - reference_; }

void PyramidWfs::signals(const Eigen::ArrayXXd& image, Eigen::VectorXd& out) const {
  raw_signals(image, out);
  out -= reference_;
}

void PyramidWfs::add_noise(Eigen::ArrayXXd& image, std::mt19937_64& rng) const {
  if (!options().noise.enabled) return;
  const double f = std::sqrt(options().noise.excess_noise_factor);
  std::normal_distribution<double> gauss(0.0, 1.0);
  for (Eigen::Index i = 0; i < image.size(); ++i) {
    const double mean = std::max(image(i), 0.0);
    double v = mean;
    if (mean > 0.0) {
      std::poisson_distribution<long long> poisson(mean);
      // Excess noise: keep the mean, scale the photon-noise deviation by sqrt(F^2).
      v = mean + f * (static_cast<double>(poisson(rng)) - mean);
    }
    if (options().noise.read_noise_e > 0.0) v += options().noise.read_noise_e * gauss(rng);
    image(i) = v;
  }
}

Eigen::VectorXd PyramidWfs::noise_variance() const {
  const int ns = layout().n_sub, nv = n_valid_subapertures();
  const double fe = options().noise.excess_noise_factor, ron2 = options().noise.read_noise_e * options().noise.read_noise_e;
  double norm = incident_flux_per_subaperture();
  if (options().normalisation == Normalisation::kMeanFlux) {
    double sum = 0.0;
    for (int idx : valid_index_)
      for (int q = 0; q < kFaces; ++q) sum += quadrant_flux(reference_image_, ns, q, idx % ns, idx / ns);
    norm = sum / nv;
  }
  const double inv2 = 1.0 / (norm * norm);
  Eigen::VectorXd var(n_signals());
  for (int v = 0; v < nv; ++v) {
    const int iy = valid_index_[v] % ns, ix = valid_index_[v] / ns;
    double total = 0.0;
    for (int q = 0; q < kFaces; ++q) {
      const double iq = quadrant_flux(reference_image_, ns, q, iy, ix);
      total += iq;
      if (options().signal == SignalType::kFullFrame) var[q * nv + v] = (fe * iq + ron2) * inv2;
    }
    if (options().signal == SignalType::kSlopes) var[v] = var[nv + v] = (fe * total + kFaces * ron2) * inv2;
  }
  return var;
}

}  // namespace srtc::wfs
