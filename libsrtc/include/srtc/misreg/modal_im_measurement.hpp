#pragma once
// A simulated measurement of the modal interaction matrix of M4 modes, push-pull through the
// physical PWFS model of the true system (libsrtc/doc/misregistration.md):
//   a_k      = opd_rms_m / rms_w(c2p_true m2c(:, k))       amplitude of mode k [mode units]
//   M(:, k)  = mean over n_average of (s(+G a_k B_k) - s(-G a_k B_k)) / (2 a_k),  B_k = c2p_true m2c(:, k)
// (G = optical_gain: a PWFS whose small-signal response is G times the model's, e.g. on residual
// turbulence, simulated by pushing G a_k; the noise stays that of the frames)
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
/// the simulated pupil angle and mis-registration, on wfs.pupil_grid(). Returns the IM with the
/// noise variance of each entry (zero when the PWFS is noise-free). Throws DimensionMismatch,
/// InvalidArgument (modes out of range, a mode with no OPD in the pupil), ConfigError (options).
MeasuredIm measure_modal_im(wfs::PyramidWfs& wfs, const Eigen::SparseMatrix<double>& c2p_true,
                            const Eigen::MatrixXd& m2c, const std::vector<int>& modes,
                            const MeasurementOptions& options, std::mt19937_64& rng, const ProgressFn& progress = {});

}  // namespace srtc::misreg
