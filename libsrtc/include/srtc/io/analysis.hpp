#pragma once
// `srtc analyze`: AOSAT's metrics (PSF, PHS, TVC, FRG, ZRN; libsrtc/doc/metrics.md) of residual
// wavefronts a user already has, shared by the CLI (frames streamed from a FITS cube) and the
// Python module (a cube in memory): the options, the accumulator they set up and the JSON report.
#include <Eigen/Core>
#include <string>

#include "srtc/io/json.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"

namespace srtc::io {

/// The options of `srtc analyze` (the names of the CLI's flags in parentheses).
struct AnalysisOptions {
  double pixel_scale_m = 0.0;    ///< Pupil pixel size [m] (--pixel-scale-m), > 0.
  std::string unit = "nm";       ///< Unit of the cube (--unit): m, um, nm or rad (phase at wavelength_m).
  double wavelength_m = 3.7e-6;  ///< Wavelength of the metrics [m] (--wavelength-m; METIS L band).
  int psf_size = 512;            ///< PSF array side [px] (--psf-size), at most metrics::kMaxPsfSize.
  double loop_hz = 1000.0;       ///< Frame rate of the cube [Hz] (--loop-hz): the time axis of the report.
  int n_zernike = 21;            ///< Zernike coefficients, Noll j = 1..J (--n-zernike).
};

/// Metres per unit of a cube: 1 (m), 1e-6 (um), 1e-9 (nm), wavelength_m / 2 pi (rad: phase at
/// the wavelength). InvalidArgument for another unit.
double metres_per_unit(const std::string& unit, double wavelength_m);

/// The accumulator of `srtc analyze` for a pupil map (n x n, transmission in [0, 1]; map(iy, ix)):
/// AOSAT block on, run beside the other metrics on a second thread, single-threaded FFTs (results
/// bit-identical from run to run). Feed it frames in metres (n x n) with add(). Checks, before
/// anything is set up: the pupil square (IoError naming pupil_what), n_zernike at most the
/// smaller of metrics::kMaxZernike and the pupil's transmitting pixels (a fit of J polynomials
/// needs J samples), psf_size at most metrics::kMaxPsfSize, pixel_scale_m, wavelength_m and
/// loop_hz > 0 (InvalidArgument naming the option's flag).
metrics::MetricsAccumulator make_analysis(const AnalysisOptions& options, const Eigen::MatrixXd& pupil,
                                          const std::string& pupil_what = "--pupil");

/// The JSON report of `srtc analyze` (keys: n_frames, wavelength_m, pixel_scale_m, loop_hz,
/// duration_s, psf_pixel_mas, strehl_peak, strehl_wavefront, tt_*, wavefront_rms_nm, fragments,
/// zernike_mean_nm, zernike_rms_nm, tvc, and aosat / unbiased when the AOSAT block ran).
Json analysis_json(const metrics::MetricsSummary& summary, const AnalysisOptions& options);

}  // namespace srtc::io
