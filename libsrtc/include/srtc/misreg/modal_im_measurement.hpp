#pragma once
// A simulated measurement of the modal interaction matrix of M4 modes, push-pull through the
// physical PWFS model of the true system (libsrtc/doc/misregistration.md):
//   a_k      = opd_rms_m / rms_w(c2p_true m2c(:, k))       amplitude of mode k [mode units]
//   M(:, k)  = mean over n_average of (s(+G a_k B_k) - s(-G a_k B_k)) / (2 a_k),  B_k = c2p_true m2c(:, k)
// (G = optical_gain: a PWFS whose small-signal response is G times the model's, simulated by
// pushing G a_k; the noise stays that of the frames). On residual turbulence instead, the pushes
// are about background OPD frames phi_f (f = 0 .. F-1, pair r about frame r mod F):
//   M(:, k)  = mean over r of (s(phi_{r mod F} + G a_k B_k) - s(phi_{r mod F} - G a_k B_k)) / (2 a_k)
// so that the PWFS's own loss of sensitivity about a residual (its optical gain per mode) is in M;
// the per-mode optical gain against a flat-wavefront measurement M0 is
//   g_k = <M(:, k), M0(:, k)> / |M0(:, k)|^2                                    (modal_optical_gains)
// s(.): PyramidWfs signals of a detector image, with photon and read noise when the PWFS's
// options enable it (one noisy frame per push, independent draws). Noise variance of an entry:
//   var M(i, k) = 2 var_s(i) / (2 a_k)^2 / n_average      var_s = PyramidWfs::noise_variance()
// Not real-time.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <random>
#include <string>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/progress.hpp"
#include "srtc/misreg/misreg_identification.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::misreg {

struct MeasurementOptions {
  /// Pupil-weighted rms OPD of each push [m]. 50 nm is 0.14 rad at the 2.2 um PWFS wavelength:
  /// inside the PWFS's linear range (at METIS-lite the noise-free estimate moved by < 0.02 % of
  /// magnification from 20 nm to 50 nm) with 2.5 x the signal-to-noise of 20 nm.
  double opd_rms_m = 50e-9;
  /// Optical gain G of the simulated PWFS relative to the model (1 = the model's regime).
  double optical_gain = 1.0;
  /// Push-pull pairs averaged per mode (1 = one measurement per mode).
  int n_average = 1;

  template <class V>
  void visit_fields(V& v) {
    v.field("opd_rms_m", opd_rms_m, "Pupil-weighted rms OPD of each push [m].");
    v.field("n_average", n_average, "Push-pull pairs averaged per mode.");
    v.field("optical_gain", optical_gain, "Optical gain of the simulated PWFS relative to the model.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// Push-pull of m2c(:, modes) through wfs (its pupil, valid subapertures, reference and noise
/// options as set by the caller). c2p_true: N_pix x n_act OPD per m of command of the true M4 at
/// the simulated pupil angle and mis-registration, on wfs.pupil_grid(). background_opd_m: N_pix x F
/// OPD frames [m] the pushes are made about (pupil pixels in geometry::Map order, as c2p_true's rows; e.g. the
/// closed-loop residual of `srtc validate --dump-residuals`); no columns: about a flat wavefront.
/// Returns the IM with the noise variance of each entry (zero when the PWFS is noise-free). Throws
/// DimensionMismatch, InvalidArgument (modes out of range, a mode with no OPD in the pupil, a
/// non-finite background), ConfigError (options).
MeasuredIm measure_modal_im(wfs::PyramidWfs& wfs, const Eigen::SparseMatrix<double>& c2p_true,
                            const Eigen::MatrixXd& m2c, const std::vector<int>& modes,
                            const MeasurementOptions& options, std::mt19937_64& rng, const ProgressFn& progress = {},
                            const Eigen::MatrixXd& background_opd_m = Eigen::MatrixXd());

/// g_k = <measured(:, k), reference(:, k)> / |reference(:, k)|^2, the optical gain of each mode of
/// a measurement against a reference of the same modes (e.g. on residual turbulence against a flat
/// wavefront, both noise-free). Throws DimensionMismatch (shapes or mode lists differ) and
/// InvalidArgument (a reference column of zero norm).
Eigen::VectorXd modal_optical_gains(const MeasuredIm& measured, const MeasuredIm& reference);

}  // namespace srtc::misreg
