#pragma once
// AOSAT parity block (issue 12): the metrics of AOSAT's analyzers (mfeldt/AOSAT, master 23b8835:
// src/aosat/analyze.py setup(), analyzers_/psf, phs, tvc, frg, zrn, util.basis_expand) computed
// from their definitions (../shared/reference/aosat.md), frame by frame, with AOSAT's own key
// names, and beside them unbiased variants of the tip-tilt. srtc's own code; no AOSAT code.
// Every definition, its AOSAT source file and each deliberate difference: libsrtc/doc/metrics.md
// ("AOSAT parity block").
//
// Conventions (AOSAT's): the pupil is zero-padded centrally into an sdim x sdim array (sdim =
// psf_size, or the pupil grid's n when psf_size is 0); "over the pupil" = the pixels with
// transmission != 0, unweighted; phase phi = 2 pi W / lambda [rad] with the unweighted pupil mean
// removed every frame; AOSAT's x runs along array rows (srtc y, FITS NAXIS2) and AOSAT's y along
// columns (srtc x, NAXIS1); statistics over time are population statistics.
#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/geometry/grid.hpp"

namespace srtc::metrics {

struct AosatOptions {
  /// an_lambda [m].
  double wavelength_m = 3.7e-6;
  /// embed_frame (sdim) [px]: even, >= 32 (the Gaussian-fit crop) and >= the pupil grid's n;
  /// 0 = the pupil grid itself (no embedding; then n must be even and >= 32).
  int psf_size = 512;
  /// zterms: Noll j = 1 .. zterms (AOSAT index k = j - 1); 0 = no ZRN.
  int zterms = 21;
  /// loopfreq [Hz]: frame rate of the residuals, for estim_corr_time_ms.
  double loop_hz = 1000.0;
  /// ntracks: pupil pixels whose phase history gives the correlation time.
  int ntracks = 6;

  void validate(Problems& problems, const std::string& path) const;
};

/// FRG of one fragment (AOSAT frg_analyzer, per fragment over time: not master's indexing bug).
struct AosatFragment {
  double pist_mean_nm = 0, pist_std_nm = 0;
  double ttx_mean_mas = 0, ttx_std_mas = 0;  ///< Along axis0 (rows, srtc y).
  double tty_mean_mas = 0, tty_std_mas = 0;  ///< Along axis1 (columns, srtc x).
  int n_pixels = 0;
};

/// TVC of one coronagraph type (AOSAT tvc_analyzer make_report), at sepvec_arcsec = k aspp,
/// k = 0..49. NaN (null in JSON) where AOSAT's trailing window has no value.
struct AosatTvc {
  std::vector<double> sepvec_arcsec;
  std::vector<double> tvc_ctrstmean, tvc_ctrstmin, tvc_ctrstmax;
  std::vector<double> raw_ctrstmean, raw_ctrstmin, raw_ctrstmax;
  double estim_corr_time_ms = 0;
};

/// Unbiased tip-tilt variants (not AOSAT's; same statistics: rms of the per-frame magnitude
/// without mean subtraction, q90 = sorted[int(0.9 N)]).
struct AosatUnbiased {
  /// |gradient| of the least-squares plane (AOSAT's fit) instead of its peak-to-valley.
  double ttjit_wf_grad_mas = 0, ttq90_wf_grad_mas = 0;
  /// Petal-piston-free: least squares of phi = common tilt + one free piston per fragment over
  /// the pupil pixels; |tilt| (a pure tilt gives it exactly, a petal step gives 0).
  double ttjit_wf_pistfree_mas = 0, ttq90_wf_pistfree_mas = 0;
  /// Circular first moment of the PSF: arg(sum_u I(u) exp(2 pi i u / sdim)) sdim / (2 pi) per axis;
  /// exact for a pure tilt (it is the phase of the field's lag-1 autocorrelation).
  double ttjit_psf_circ_mas = 0, ttq90_psf_circ_mas = 0;
};

struct AosatSummary {
  long n_frames = 0;
  int sdim = 0, pupildiam_px = 0;
  double aspp_arcsec = 0;  ///< PSF pixel [arcsec].
  double s_psf = 0, s_wf = 0;
  double ttjit_psf_mas = 0, ttq90_psf_mas = 0;
  double ttjit_wf_mas = 0, ttq90_wf_mas = 0;
  double std_wf_nm = 0;
  std::vector<AosatFragment> frg;
  std::vector<double> modes_mean_nm, modes_std_nm;  ///< zrn, index k = Noll j - 1.
  AosatTvc tvc_nocor, tvc_icor;
  AosatUnbiased unbiased;
  int gauss_fit_failures = 0;  ///< Frames whose Levenberg-Marquardt fit did not converge (info < 1 or > 4).
};

class AosatAccumulator {
 public:
  /// transmission: the pupil (n x n) on `grid` (AOSAT's tel_mirror before embedding).
  AosatAccumulator(const AosatOptions& options, const geometry::SquareGrid& grid, const geometry::Map& transmission);
  ~AosatAccumulator();
  AosatAccumulator(AosatAccumulator&&) noexcept;
  AosatAccumulator& operator=(AosatAccumulator&&) noexcept;

  /// One residual OPD map [m] (n x n; values outside the pupil are ignored). Allocates (the
  /// per-frame series and the Gaussian fit): not for the real-time path.
  void add(const geometry::Map& residual_m);
  long n_frames() const;
  AosatSummary summary() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// numpy.interp(x, xp, fp) for non-decreasing xp, NaN-aware as numpy's: at a tie x == xp[j] the
/// value of the last equal xp; out of range the end values.
double numpy_interp(double x, const std::vector<double>& xp, const std::vector<double>& fp);

}  // namespace srtc::metrics
