// `srtc analyze`'s set-up and report (srtc/io/analysis.hpp).
#include "srtc/io/analysis.hpp"

#include <algorithm>
#include <cmath>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/io/aosat_json.hpp"

namespace srtc::io {
namespace {

Json curves(const std::vector<double>& mean, const std::vector<double>& mn, const std::vector<double>& mx) {
  Json j = Json::object();
  j["mean"] = Json(mean);
  j["min"] = Json(mn);
  j["max"] = Json(mx);
  return j;
}

void require_positive(const char* flag, double value) {
  if (!(value > 0.0) || !std::isfinite(value))
    throw InvalidArgument(expected_got(flag, "a finite number > 0", value_text(value)));
}

}  // namespace

double metres_per_unit(const std::string& unit, double wavelength_m) {
  if (unit == "m") return 1.0;
  if (unit == "um") return units::kMicrometre;
  if (unit == "nm") return units::kNanometre;
  if (unit == "rad") return wavelength_m / (2.0 * units::kPi);
  throw InvalidArgument(expected_got("--unit", "m, um, nm or rad", unit));
}

metrics::MetricsAccumulator make_analysis(const AnalysisOptions& a, const Eigen::MatrixXd& pupil,
                                          const std::string& pupil_what) {
  require_positive("--pixel-scale-m", a.pixel_scale_m);
  require_positive("--wavelength-m", a.wavelength_m);
  require_positive("--loop-hz", a.loop_hz);
  metres_per_unit(a.unit, a.wavelength_m);  // the unit is checked before anything is set up
  if (pupil.rows() != pupil.cols())
    throw IoError(expected_got(pupil_what, "a square map (NAXIS1 = NAXIS2)",
                               std::to_string(pupil.cols()) + " x " + std::to_string(pupil.rows())));
  // Bounded before the cube is read: a fit of J Zernike polynomials needs J pupil samples, and
  // its basis is J x pixels values (--n-zernike 100000 ran for ever).
  const long n_lit = static_cast<long>((pupil.array() > 0.0).count());
  const long most = std::min<long>(metrics::kMaxZernike, n_lit);
  if (a.n_zernike < 0 || a.n_zernike > most)
    throw InvalidArgument(expected_got("--n-zernike", "at most " + std::to_string(most) + " (the smaller of " +
                                           std::to_string(metrics::kMaxZernike) + " and the " + std::to_string(n_lit) +
                                           " transmitting pixels of " + pupil_what +
                                           ": a fit of J polynomials needs J samples)",
                                       std::to_string(a.n_zernike)));
  if (a.psf_size < 0 || a.psf_size > metrics::kMaxPsfSize)
    throw InvalidArgument(expected_got("--psf-size", "at most " + std::to_string(metrics::kMaxPsfSize), std::to_string(a.psf_size)));
  metrics::MetricsOptions o;
  o.wavelength_m = a.wavelength_m;
  o.psf_size = a.psf_size;
  o.n_zernike = a.n_zernike;
  o.aosat = true;
  o.loop_hz = a.loop_hz;
  // Two cores per frame: the AOSAT block (double FFT, Gaussian fit) on a second thread while the
  // rest of the metrics (float FFT) runs here, each FFT single-threaded (bit-identical results).
  o.aosat_concurrent = true;
  o.fft_threads = 1;
  const int n = static_cast<int>(pupil.rows());
  return metrics::MetricsAccumulator(o, geometry::SquareGrid{n, a.pixel_scale_m}, pupil.array());
}

Json analysis_json(const metrics::MetricsSummary& s, const AnalysisOptions& a) {
  Json j = Json::object();
  j["n_frames"] = Json(s.n_frames);
  j["wavelength_m"] = Json(s.wavelength_m);
  j["pixel_scale_m"] = Json(a.pixel_scale_m);
  j["loop_hz"] = Json(a.loop_hz);
  j["duration_s"] = Json(static_cast<double>(s.n_frames) / a.loop_hz);
  j["psf_pixel_mas"] = Json(s.psf_pixel_mas);
  j["strehl_peak"] = Json(s.strehl_peak);
  j["strehl_wavefront"] = Json(s.strehl_wavefront);
  j["tt_jitter_psf_mas"] = Json(s.tt_jitter_psf_mas);
  j["tt_q90_psf_mas"] = Json(s.tt_q90_psf_mas);
  j["tt_jitter_wf_mas"] = Json(s.tt_jitter_wf_mas);
  j["tt_q90_wf_mas"] = Json(s.tt_q90_wf_mas);
  j["wavefront_rms_nm"] = Json(s.wavefront_rms_nm);
  Json frags = Json::array();
  for (const auto& f : s.fragments) {
    Json o = Json::object();
    o["piston_mean_nm"] = Json(f.piston_mean_nm);
    o["piston_rms_nm"] = Json(f.piston_rms_nm);
    o["tip_mean_mas"] = Json(f.tip_mean_mas);
    o["tip_rms_mas"] = Json(f.tip_rms_mas);
    o["tilt_mean_mas"] = Json(f.tilt_mean_mas);
    o["tilt_rms_mas"] = Json(f.tilt_rms_mas);
    o["n_pixels"] = Json(f.n_pixels);
    frags.push_back(std::move(o));
  }
  j["fragments"] = std::move(frags);
  j["zernike_mean_nm"] = Json(s.zernike_mean_nm);
  j["zernike_rms_nm"] = Json(s.zernike_rms_nm);
  Json tvc = Json::object();
  tvc["separation_arcsec"] = Json(s.tvc.separation_arcsec);
  tvc["nocor"] = curves(s.tvc.nocor_mean, s.tvc.nocor_min, s.tvc.nocor_max);
  tvc["icor"] = curves(s.tvc.icor_mean, s.tvc.icor_min, s.tvc.icor_max);
  tvc["raw_contrast"] = Json(s.tvc.raw_contrast);
  tvc["raw_contrast_icor"] = Json(s.tvc.raw_contrast_icor);
  j["tvc"] = std::move(tvc);
  if (s.has_aosat) {
    j["aosat"] = aosat_json(s.aosat);
    j["unbiased"] = aosat_unbiased_json(s.aosat);
  }
  return j;
}

}  // namespace srtc::io
