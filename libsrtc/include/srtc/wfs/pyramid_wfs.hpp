#pragma once
// The modulated 4-faced pyramid WFS, physical-optics (Fourier) model. Derivation, quadrant order,
// sign and signal ordering: libsrtc/doc/pyramid_model.md.
//
// For each modulation point k (tilt alpha_k, weight w_k = 1/n_mod):
//   E_k = A exp(i (2 pi opd / lambda + alpha_k . (x - c)))        on the pupil grid, zero-padded to N_fft
//   E'_k = L[E_k],  L[u] = IFFT( M . FFT(r . u) ) / N_fft^2      M = field stop x exp(i Phi), r = half-pixel ramp
//   I = q sum_k w_k |E'_k|^2                                     q = photons per unit model intensity
// binned p x p (one detector pixel per subaperture per pupil image). A is the pupil transmission
// used as the pixel-averaged field amplitude. Quadrants (images) 1..4 = top-right, top-left,
// bottom-left, bottom-right (x right, y up, looking at the detector);
//   Sx = (I1 - I2 + I4 - I3) / n,   Sy = (I1 + I2 - I3 - I4) / n,
// so an OPD increasing with +x (+y) gives Sx > 0 (Sy > 0). Signals are ordered all Sx, then all Sy,
// over the valid subapertures in increasing subaperture index iy + n_sub ix; full-frame signals are
// I1, I2, I3, I4 blocks in the same order.
//
// Model and data (Pinocchio's Model/Data): PyramidModel is the immutable optical model (layout,
// pupil, modulation points, focal-plane mask, per-point pupil phasors, FFT plans, photometry),
// const after construction and shareable between threads; PyramidWfs owns one frame's data (the
// phase, the image accumulators, one FFT buffer per worker) and the valid set and reference of
// one sensor. A frame's modulation points are propagated in groups of kPointsPerWorker points
// per worker (on WorkerPool workers when options.n_threads allows), and every image pixel sums its points in
// the serial order k = 0 .. n_mod - 1, so an image is the same bit for bit for any number of
// threads, and equal to the one-worker loop. PyramidWfs is not thread safe (one
// instance per thread, or share the model). Set-up (constructor) allocates, plans and starts the
// workers; detector_image(opd, image), add_noise() and signals(image, out) allocate nothing once
// their outputs are sized (the closed loop's frame).
#include <Eigen/Core>
#include <array>
#include <complex>
#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include "srtc/core/worker_pool.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/wfs/pyramid_options.hpp"

namespace srtc::wfs {

using BoolMap = Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic>;

/// Placement of the pupil and of the four pupil images on the N_fft x N_fft computing grid.
/// Array pixel (iy, ix) has linear index iy + N ix (column-major).
struct PyramidLayout {
  int n_sub = 0;           ///< Subapertures per side.
  int p = 0;               ///< Pupil pixels per subaperture side.
  int n_pupil = 0;         ///< Pupil-grid pixels per side (n_sub p).
  int n_fft = 0;           ///< Computing grid size N.
  int pupil_offset = 0;    ///< Pupil pixel (iy, ix) sits at array (offset + iy, offset + ix).
  int image_shift = 0;     ///< Nominal image shift S: image q is the pupil moved by (sx_q S, sy_q S).
  double pixel_m = 0.0;    ///< Pupil pixel size [m].
  double samples_per_lambda_over_d = 0.0;  ///< Focal-plane samples per lambda/D = N pixel_m / D.
  /// Array index of pixel (0, 0) of each pupil image (x, y), in quadrant order 1..4.
  std::array<int, 4> image_x0{}, image_y0{};
  /// Centre of the pupil in array coordinates (both axes): offset + (n_pupil - 1) / 2.
  double centre() const { return pupil_offset + 0.5 * (n_pupil - 1); }
};

/// Sign of the image shift (x, y) of quadrant q = 0..3 (I1..I4).
constexpr std::array<int, 4> kQuadrantSignX = {+1, -1, -1, +1};
constexpr std::array<int, 4> kQuadrantSignY = {+1, +1, -1, -1};

/// Resolves the layout (automatic or forced FFT size) and checks it; throws ConfigError naming the
/// offending field when the configuration cannot work (FFT too small, images overlapping).
PyramidLayout make_layout(const PyramidOptions& options);

/// Frame workers of one sensor at most (the FFTs of the points beyond are threaded instead).
inline constexpr int kMaxFrameWorkers = 4;
/// Modulation points per worker in one group of a frame (one pool run each; 2 measured fastest
/// at METIS scale on 2 cores, performance.md). The image does not depend on it.
inline constexpr int kPointsPerWorker = 2;
/// Frame workers that a sensor with n_mod modulation points can use: min(kMaxFrameWorkers, n_mod).
constexpr int max_frame_workers(int n_mod) { return n_mod < kMaxFrameWorkers ? n_mod : kMaxFrameWorkers; }

/// The four pupil-image accumulators of the high-resolution intensity (n_pupil x n_pupil each,
/// quadrant order I1..I4), in model intensity units.
using ImageAccumulators = std::array<Eigen::ArrayXXf, 4>;

/// The immutable optical model of the modulated pyramid (see the file comment). Every method is
/// const and thread safe; the FFT plans run on the caller's buffer.
class PyramidModel {
 public:
  /// pupil: transmission in [0, 1] on WfsGrid(options.grid).pupil_grid(). fft_threads: threads
  /// of each FFT (>= 1). Throws ConfigError for invalid options, DimensionMismatch for a pupil of
  /// the wrong size, InvalidArgument for a dark pupil or a photon count out of range.
  PyramidModel(const geometry::Map& pupil, const PyramidOptions& options, int fft_threads = 1);
  ~PyramidModel();
  PyramidModel(const PyramidModel&) = delete;
  PyramidModel& operator=(const PyramidModel&) = delete;

  const PyramidOptions& options() const { return options_; }
  const PyramidLayout& layout() const { return layout_; }
  const geometry::Map& pupil() const { return pupil_; }
  int n_modulation_points() const { return static_cast<int>(tilts_.size()); }
  const std::vector<Eigen::Vector2d>& modulation_tilts() const { return tilts_; }
  const std::vector<double>& modulation_weights() const { return weights_; }
  double photons_per_frame() const { return photons_per_frame_; }
  double photons_per_unit_intensity() const { return photon_scale_; }
  double incident_flux_per_subaperture() const { return incident_per_sub_; }

  /// Frame workers that a sensor on this model can use: max_frame_workers(n_modulation_points()).
  int max_workers() const { return max_frame_workers(n_modulation_points()); }

  /// An N_fft x N_fft FFT buffer (64-byte aligned, zero-filled; release with release_buffer()).
  std::complex<float>* allocate_buffer() const;
  static void release_buffer(std::complex<float>* buffer) noexcept;
  /// buffer = E'_k = L[phasor_k x phase] of modulation point k (overwritten; N_fft x N_fft).
  /// phase: exp(i 2 pi opd / lambda) on the pupil grid (column-major n_pupil^2), or nullptr for
  /// a flat wavefront. buffer: from allocate_buffer(), one per concurrent caller. Allocation-free.
  void propagate_point(const std::complex<float>* phase, int k, std::complex<float>* buffer) const noexcept;
  /// acc_q += w_k |fields[j]|^2 on image region q (n_pupil x n_pupil, already sized) for
  /// j = 0 .. n_fields - 1 in that order, fields[j] the output E'_k of point k = k0 + j: each
  /// pixel adds its points in the serial order. Allocation-free.
  void accumulate_face(const std::complex<float>* const* fields, int k0, int n_fields, int q,
                       Eigen::ArrayXXf& acc_q) const noexcept;
  /// The full N_fft x N_fft output intensity [photons] (diagnostics; allocates; phase as above).
  Eigen::ArrayXXd full_plane_intensity(const std::complex<float>* phase) const;
  /// L applied in place (see PyramidWfs::apply_optics).
  void apply_optics(std::complex<float>* data) const;
  double ramp_phase_rad(int iy, int ix) const;
  /// Bins acc into a detector image [photons] (resized if it is not (2 n_sub) x (2 n_sub)).
  void bin_images(const ImageAccumulators& acc, Eigen::ArrayXXd& image) const;

 private:
  PyramidOptions options_;
  PyramidLayout layout_;
  geometry::Map pupil_;
  std::vector<Eigen::Vector2d> tilts_;
  std::vector<double> weights_;
  double photons_per_frame_ = 0.0, photon_scale_ = 0.0, incident_per_sub_ = 0.0;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class PyramidWfs {
 public:
  /// pupil: transmission in [0, 1] on WfsGrid(options.grid).pupil_grid(). Throws ConfigError for
  /// invalid options, DimensionMismatch for a pupil of the wrong size. Plans the FFTs, computes the
  /// flat-wavefront reference, the valid subapertures and the reference signals.
  /// Builds its own model; options.n_threads threads (0 = all cores) serve the frame: up to
  /// max_workers() workers, each FFT on the threads left over.
  PyramidWfs(const geometry::Map& pupil, const PyramidOptions& options);
  /// A sensor on a shared model with n_workers frame workers (>= 1; at most max_workers() are used).
  PyramidWfs(std::shared_ptr<const PyramidModel> model, int n_workers);
  ~PyramidWfs();
  PyramidWfs(PyramidWfs&&) noexcept;
  PyramidWfs& operator=(PyramidWfs&&) noexcept;

  const PyramidModel& model() const { return *model_; }
  const std::shared_ptr<const PyramidModel>& shared_model() const { return model_; }
  /// Workers of the frame (the calling thread included).
  int n_workers() const { return pool_ ? pool_->size() : 1; }
  /// The frame workers (nullptr with one worker), lent to the caller's other per-frame work
  /// between frames (the closed loop's atmosphere); one run at a time, from the sensor's thread.
  WorkerPool* worker_pool() { return pool_.get(); }
  const PyramidOptions& options() const { return model_->options(); }
  const PyramidLayout& layout() const { return model_->layout(); }
  const geometry::Map& pupil() const { return model_->pupil(); }
  geometry::SquareGrid pupil_grid() const;
  int n_modulation_points() const { return model_->n_modulation_points(); }
  /// Modulation tilt alpha_k of point k [rad per pupil pixel] (x, y) and its weight.
  const std::vector<Eigen::Vector2d>& modulation_tilts() const { return model_->modulation_tilts(); }
  const std::vector<double>& modulation_weights() const { return model_->modulation_weights(); }

  // ---- Photometry
  /// Incident photons per frame on the whole pupil: zp 10^(-0.4 mag) throughput area / frame rate.
  double photons_per_frame() const { return model_->photons_per_frame(); }
  /// Photons per unit model intensity |E'|^2 (so that the full output plane holds photons_per_frame()).
  double photons_per_unit_intensity() const { return model_->photons_per_unit_intensity(); }
  /// Incident photons per fully illuminated subaperture and frame (the incident-flux normaliser).
  double incident_flux_per_subaperture() const { return model_->incident_flux_per_subaperture(); }

  // ---- Valid subapertures and signals
  /// Valid subapertures (n_sub x n_sub, (iy, ix)).
  const BoolMap& valid_subapertures() const { return valid_; }
  int n_valid_subapertures() const { return static_cast<int>(valid_index_.size()); }
  /// Subaperture index iy + n_sub ix of each valid subaperture, increasing.
  const std::vector<int>& valid_subaperture_indices() const { return valid_index_; }
  int n_signals() const;
  /// Replaces the valid mask (e.g. by the calibration's) and recomputes the reference signals.
  void set_valid_subapertures(const BoolMap& valid);
  /// Reference signals (flat wavefront, noise-free), subtracted by signals().
  const Eigen::VectorXd& reference_signals() const { return reference_; }
  void set_reference_signals(const Eigen::VectorXd& reference);
  /// Noise-free detector image of a flat wavefront [photons].
  const Eigen::ArrayXXd& reference_image() const { return reference_image_; }

  // ---- Forward model
  /// Noise-free detector image [photons per frame], (2 n_sub) x (2 n_sub): image q occupies the
  /// block of rows (sy_q > 0 ? n_sub : 0) + iy and columns (sx_q > 0 ? n_sub : 0) + ix, i.e. the
  /// four images as they lie on the detector with the gaps between them removed.
  /// opd_m: OPD [m] on the pupil grid (n_pupil x n_pupil).
  Eigen::ArrayXXd detector_image(const geometry::Map& opd_m);
  /// The same into `image` (resized to (2 n_sub) x (2 n_sub) if it is not: the only allocation).
  /// Real-time safe once `image` is sized: no allocation, the same values as detector_image().
  void detector_image(const geometry::Map& opd_m, Eigen::ArrayXXd& image);
  /// The full N_fft x N_fft output intensity [photons] before binning (diagnostics, flux checks).
  Eigen::ArrayXXd full_plane_intensity(const geometry::Map& opd_m);
  /// Adds photon noise (Poisson, variance scaled by the excess-noise factor) and Gaussian read
  /// noise to a detector image, with rng.
  void add_noise(Eigen::ArrayXXd& image, std::mt19937_64& rng) const;
  /// Signals of a detector image: normalised, reference subtracted (size n_signals()).
  Eigen::VectorXd signals(const Eigen::ArrayXXd& image) const;
  /// The same into `out` (resized to n_signals() if it is not); allocation-free once sized.
  void signals(const Eigen::ArrayXXd& image, Eigen::VectorXd& out) const;
  /// Signals without the reference subtraction.
  Eigen::VectorXd raw_signals(const Eigen::ArrayXXd& image) const;
  void raw_signals(const Eigen::ArrayXXd& image, Eigen::VectorXd& out) const;
  /// Flux of quadrant q (0..3) at subaperture (iy, ix) of a detector image.
  static double quadrant_flux(const Eigen::ArrayXXd& image, int n_sub, int q, int iy, int ix);
  /// Diagonal noise covariance of the signals at the configured flux [signal units^2]: photon noise
  /// (x excess factor) and read noise of the reference frame, propagated through the normaliser.
  Eigen::VectorXd noise_variance() const;

  // ---- Building blocks (used by the fast interaction matrix)
  /// Applies the optical operator L in place on an N x N array (column-major, 64-byte aligned as
  /// from linalg::Fft2f::allocate): multiply by the ramp r, FFT, multiply by M, inverse FFT, 1/N^2.
  /// L[delta_q](x) = exp(i ramp_phase(q)) g(x - q) with g = L[delta_0] periodic.
  void apply_optics(std::complex<float>* data) const { model_->apply_optics(data); }
  /// Phase of the half-pixel ramp r at array pixel (iy, ix): -pi (ix + iy) / N [rad].
  double ramp_phase_rad(int iy, int ix) const { return model_->ramp_phase_rad(iy, ix); }
  /// Bins a high-resolution intensity of the four image regions into a detector image [photons]:
  /// acc(q)(cy, cx) for q = 0..3 are n_pupil x n_pupil arrays of model intensity.
  Eigen::ArrayXXd bin_images(const ImageAccumulators& acc) const;
  /// The same into `image` (resized if it is not (2 n_sub) x (2 n_sub)).
  void bin_images(const ImageAccumulators& acc, Eigen::ArrayXXd& image) const { model_->bin_images(acc, image); }

 private:
  void set_up(int n_workers);
  /// phase_ = exp(i 2 pi opd / lambda); DimensionMismatch for an OPD off the pupil grid.
  void fill_phase(const geometry::Map& opd_m);
  void propagate_accumulate(const geometry::Map* opd_m);
  void compute_reference_and_valid();

  std::shared_ptr<const PyramidModel> model_;
  BoolMap valid_;
  std::vector<int> valid_index_;
  Eigen::VectorXd reference_;
  Eigen::ArrayXXd reference_image_;
  // One frame's data.
  std::vector<std::complex<float>> phase_;  // exp(i 2 pi opd / lambda) of the current frame
  ImageAccumulators acc_;                     // the frame's image regions, points in serial order
  struct Buffers;                             // FFT buffers: two groups of kPointsPerWorker per worker
  std::unique_ptr<Buffers> buffers_;
  std::unique_ptr<WorkerPool> pool_;          // last: its workers stop before the data goes
};

}  // namespace srtc::wfs
