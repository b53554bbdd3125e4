#pragma once
// Streaming AO performance metrics with AOSAT's definitions (mfeldt/AOSAT analyzers psf, phs,
// tvc, frg, zrn), fed one residual OPD map per frame: nothing of the residual cube is stored
// (per-pixel Welford accumulators of the PSF, two tip-tilt values per frame for the quantiles).
// Every definition, with its formula: libsrtc/doc/metrics.md.
#include <Eigen/Core>
#include <complex>
#include <memory>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/metrics/aosat_metrics.hpp"
#include "srtc/metrics/residual_statistics.hpp"

namespace srtc::metrics {

/// Most Zernike polynomials fitted (Noll j <= 10000: radial order ~140); the pupil must also
/// support them: n_zernike <= the pupil's transmitting pixels (MetricsAccumulator).
inline constexpr int kMaxZernike = 10000;
/// Largest PSF array side [px] (16384^2 complex doubles: 4 GiB).
inline constexpr int kMaxPsfSize = 16384;

struct MetricsOptions {
  /// Science wavelength [m] (METIS L band).
  double wavelength_m = 3.7e-6;
  /// Side of the PSF array [px]; the pupil grid is zero-padded to it, centred. The PSF pixel is
  /// lambda / (psf_size pixel_m). Must be >= the pupil grid's n; 0 disables the PSF metrics
  /// (strehl_peak, PSF tip-tilt, TVC).
  int psf_size = 512;
  /// Number of Zernike polynomials fitted (Noll j = 1 .. n_zernike); 0 disables ZRN.
  int n_zernike = 21;
  /// Zernike radius [m]; 0 = the pupil's outer radius (farthest transmitting pixel centre + half a pixel).
  double zernike_radius_m = 0.0;
  /// TVC: multiple of the temporal standard deviation (AOSAT: 5 sigma).
  double tvc_sigma = 5.0;
  /// Quantile reported with the tip-tilt jitter (AOSAT: 90 %).
  double tt_quantile = 0.9;
  /// Pupil pixels with transmission >= this form the fragments (4-connected).
  double fragment_threshold = 0.5;
  /// Threads of the PSF FFTs (0 = all cores). With more than one, FFTW may start a worker thread
  /// (an allocation) inside add() when its pool is still busy; 1 makes add() allocation-free.
  int fft_threads = 0;
  /// Also compute the AOSAT parity block (metrics/aosat_metrics.hpp) at wavelength_m, psf_size
  /// and n_zernike: a second (double) FFT per frame, and add() then allocates. Skipped (no
  /// block, has_aosat false) when AOSAT's sdim (psf_size, or the grid's n when 0) is odd or < 32.
  bool aosat = false;
  /// Run the AOSAT block on a second thread (two cores): add() queues a copy of the frame (a ring
  /// of 8; add() blocks while it is full) and goes on with the rest; summary() waits for the
  /// queue. Each accumulator sees the same operations in the same order, so the results are
  /// bit-identical to the serial run. An error of the block's add() is thrown by a later add()
  /// or summary().
  bool aosat_concurrent = false;
  /// Frame rate of the residuals [Hz] (AOSAT loopfreq: its correlation time in ms).
  double loop_hz = 1000.0;

  template <class V>
  void visit_fields(V& v) {
    v.field("wavelength_m", wavelength_m, "Science wavelength of the metrics [m].");
    v.field("fft_threads", fft_threads, "Threads of the PSF FFTs (0 = all cores; 1 = allocation-free add()).");
    v.field("psf_size", psf_size, "PSF array side [px] (pupil zero-padded, centred); 0 = no PSF metrics.");
    v.field("n_zernike", n_zernike, "Zernike coefficients fitted (Noll order from j = 1); 0 = none.");
    v.field("zernike_radius_m", zernike_radius_m, "Zernike radius [m]; 0 = the pupil's outer radius.");
    v.field("tvc_sigma", tvc_sigma, "TVC: multiple of the temporal standard deviation.");
    v.field("tt_quantile", tt_quantile, "Quantile of the tip-tilt excursion reported with the jitter.");
    v.field("fragment_threshold", fragment_threshold, "Minimum transmission of a fragment pixel.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// FRG: one pupil fragment (AOSAT frg): temporal mean and standard deviation of the fragment's
/// piston (plane value at its centroid, global piston removed) and of its tip (x) and tilt (y)
/// as the angle of the fitted plane.
struct FragmentStats {
  double piston_mean_nm = 0, piston_rms_nm = 0;
  double tip_mean_mas = 0, tip_rms_mas = 0;
  double tilt_mean_mas = 0, tilt_rms_mas = 0;
  int n_pixels = 0;
  double centroid_x_m = 0, centroid_y_m = 0;
};

/// TVC versus separation (rings of one PSF pixel).
struct TvcCurves {
  std::vector<double> separation_arcsec;
  std::vector<double> nocor_mean, nocor_min, nocor_max;
  std::vector<double> icor_mean, icor_min, icor_max;
  std::vector<double> raw_contrast;       ///< Ring mean of the long-exposure PSF / its peak.
  std::vector<double> raw_contrast_icor;  ///< Ring mean of the ideal-coronagraph long exposure / nocor peak.
};

struct MetricsSummary {
  long n_frames = 0;
  double wavelength_m = 0;
  double strehl_peak = 0;       ///< max(long-exposure PSF) / max(perfect PSF), same grid.
  double strehl_wavefront = 0;  ///< mean_k exp(-sigma_k^2), sigma_k the phase rms [rad].
  double tt_jitter_psf_mas = 0, tt_q90_psf_mas = 0;
  double tt_jitter_wf_mas = 0, tt_q90_wf_mas = 0;
  double wavefront_rms_nm = 0;  ///< mean_k sigma_k (OPD, global piston removed) [nm].
  std::vector<FragmentStats> fragments;
  std::vector<double> zernike_mean_nm, zernike_rms_nm;  ///< Noll j = 1 .. n_zernike.
  TvcCurves tvc;
  Eigen::ArrayXXd long_exposure_psf;  ///< psf_size^2, zero frequency at (psf_size/2, psf_size/2), / perfect peak.
  Eigen::ArrayXXd tvc_nocor_map, tvc_icor_map;  ///< Same layout.
  double psf_pixel_mas = 0;
  Eigen::ArrayXXd mean_residual_nm;  ///< Temporal mean of the residual (piston removed), 0 outside [nm].
  /// Temporal rms of the residual per pixel, sqrt(mean_k q'_k^2) (static part included), 0 outside [nm].
  Eigen::ArrayXXd rms_residual_nm;
  Eigen::VectorXd modal_mean, modal_variance;  ///< add_modal(): per-mode temporal mean and variance.
  Eigen::VectorXd modal_mean_square;           ///< add_modal(): per-mode mean of the square.
  bool has_aosat = false;  ///< MetricsOptions::aosat: `aosat` holds AOSAT's definitions.
  AosatSummary aosat;
};

class MetricsAccumulator {
 public:
  /// transmission: the pupil (n x n, in [0, 1]) on `grid`. Set-up: fragment labels and plane
  /// fits, the Zernike least-squares projector, the FFT plan and the perfect PSF.
  MetricsAccumulator(const MetricsOptions& options, const geometry::SquareGrid& grid, const geometry::Map& transmission);
  ~MetricsAccumulator();
  MetricsAccumulator(MetricsAccumulator&&) noexcept;
  MetricsAccumulator& operator=(MetricsAccumulator&&) noexcept;

  /// One residual OPD map [m] (n x n). No allocation beyond the per-frame tip-tilt series
  /// (reserve() it); throws DimensionMismatch on a wrong size.
  void add(const geometry::Map& residual_m);
  /// The same frame with its statistics computed already (residual_statistics.hpp, by a
  /// ResidualStatisticsModel of this pupil: the closed loop's, shared with the validation's time
  /// series): the global piston, the piston-removed rms (strehl_wavefront, wavefront_rms_nm) and
  /// the wavefront tip-tilt (tt_jitter_wf) come from `statistics` instead of this accumulator's
  /// own passes over the pupil. Both give the same figures up to round-off (summation order).
  void add(const geometry::Map& residual_m, const ResidualStatistics& statistics);
  /// Optional modal residual coefficients of the same frame (any unit; the summary reports
  /// per-mode temporal mean, variance and mean square in that unit squared).
  void add_modal(const Eigen::Ref<const Eigen::VectorXd>& coefficients);
  /// Reserves the tip-tilt series for n frames.
  void reserve(long n_frames);

  long n_frames() const;
  /// The fragment labels of the pupil (geometry::label_fragments: AOSAT's raster order).
  const Eigen::ArrayXXi& fragment_labels() const;
  /// The metrics of the frames added so far.
  MetricsSummary summary() const;

 private:
  void add_frame(const geometry::Map& residual_m, const ResidualStatistics* statistics);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace srtc::metrics
