#include "srtc/io/summary.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "srtc/io/aosat_json.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/fits.hpp"
#include "io/summary_plots.hpp"

namespace srtc::io {
namespace {

/// A string member of the run object ("" when absent or not a string).
std::string string_field(const Json& run, const std::string& key) {
  if (!run.is_object()) return "";
  const auto it = run.find(key);
  return it != run.end() && it->is_string() ? it->get<std::string>() : std::string();
}

Json vec(const std::vector<double>& v) { return Json(v); }
Json vec(const Eigen::VectorXd& v) {
  Json a = Json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(Json(v[i]));
  return a;
}

/// Why the two tip-tilt jitters of the sheet differ (metrics.md, "Tip-tilt jitter").
constexpr const char* kTipTiltNote =
    "tip-tilt: tt_*_wf is the least-squares plane (Z-tilt) of the residual over the whole pupil, the\n"
    "  quantity validation.thresholds.max_tt_jitter_mas gates; tt_*_psf is the centroid of the\n"
    "  short-exposure PSF, i.e. the mean phase gradient inside the pupil fragments (G-tilt). Petal\n"
    "  pistons and steps at the spiders have no gradient inside a fragment, so they do not move the\n"
    "  centroid, but they project onto the plane fit; high-order residual near the pupil edge weighs\n"
    "  more in the plane fit too. tt_*_wf > tt_*_psf is therefore expected when petal/edge residuals\n"
    "  dominate the low orders (e.g. 2.80 vs 1.08 mas on metis-lite; on a metis-lite cube the mean\n"
    "  gradient inside the fragments gave 0.204 mas for a centroid jitter of 0.198 and a plane fit of\n"
    "  0.336 mas; libsrtc/doc/metrics.md); compare petal_piston.png and fragments.png.\n";

std::string line(const std::string& key, double value, int precision = 5) {
  std::ostringstream os;
  os.precision(precision);
  os << key;
  for (std::size_t i = key.size(); i < 34; ++i) os << ' ';
  os << value << "\n";
  return os.str();
}

/// Median of a vector (0 for an empty one).
double median(Eigen::VectorXd v) {
  if (v.size() == 0) return 0.0;
  std::sort(v.data(), v.data() + v.size());
  return v[v.size() / 2];
}

/// Statistics over the M4 actuators of the per-actuator rms and peaks (empty result: none).
struct ActuatorSummary {
  double position_rms_um_median = 0, position_rms_um_max = 0, position_max_um = 0;
  double force_rms_n_median = 0, force_rms_n_max = 0, force_max_n = 0;
  long force_max_actuator = 0;
};
ActuatorSummary summarise_actuators(const sim::ValidationResult& r) {
  ActuatorSummary a;
  Eigen::Index imax = 0;
  a.force_max_n = r.actuator_force_max_n.maxCoeff(&imax);
  a.force_max_actuator = static_cast<long>(imax);
  a.position_rms_um_median = 1e6 * median(r.actuator_position_rms_m);
  a.position_rms_um_max = 1e6 * r.actuator_position_rms_m.maxCoeff();
  a.position_max_um = 1e6 * r.actuator_position_max_m.maxCoeff();
  a.force_rms_n_median = median(r.actuator_force_rms_n);
  a.force_rms_n_max = r.actuator_force_rms_n.maxCoeff();
  return a;
}

Json actuator_json(const sim::ValidationResult& r) {
  Json j = Json::object();
  if (r.actuator_force_rms_n.size() == 0) return j;
  const ActuatorSummary a = summarise_actuators(r);
  j["position_rms_um_median"] = a.position_rms_um_median;
  j["position_rms_um_max"] = a.position_rms_um_max;
  j["position_max_um"] = a.position_max_um;
  j["force_rms_n_median"] = a.force_rms_n_median;
  j["force_rms_n_max"] = a.force_rms_n_max;
  j["force_max_n"] = a.force_max_n;
  j["force_max_actuator"] = a.force_max_actuator;
  return j;
}

}  // namespace

Json summary_json(const sim::ValidationResult& r, const Json& run) {
  Json j = Json::object();
  j["passed"] = r.passed;
  Json failures = Json::array();
  for (const auto& f : r.failures) failures.push_back(Json(f));
  j["failures"] = failures;
  j["run"] = run;
  Json th = Json::object();
  th["min_strehl"] = r.thresholds.min_strehl;
  th["max_petal_piston_nm"] = r.thresholds.max_petal_piston_nm;
  th["max_wavefront_rms_nm"] = r.thresholds.max_wavefront_rms_nm;
  th["max_tt_jitter_mas"] = r.thresholds.max_tt_jitter_mas;
  th["max_dropped_fraction"] = r.thresholds.max_dropped_fraction;
  th["max_warmup_residual_ratio"] = r.thresholds.max_warmup_residual_ratio;
  j["thresholds"] = th;
  j["warmup_max_residual_ratio"] = r.warmup_max_residual_ratio;
  j["warmup_worst_frame"] = r.warmup_worst_frame;
  j["n_frames"] = r.n_frames;
  j["warmup_frames"] = r.warmup_frames;
  j["science_wavelength_m"] = r.science_wavelength_m;
  j["rotation_deg"] = r.rotation_deg;
  j["frames_per_second"] = r.frames_per_second;
  j["frame_period_s"] = r.frame_period_s;
  j["pupil_pixel_m"] = r.pupil_pixel_m;
  j["lambda_over_d_diameter_m"] = r.lambda_over_d_diameter_m;
  j["control_radius_lambda_d"] = r.control_radius_lambda_d;
  j["strehl_peak"] = r.metrics.strehl_peak;
  j["strehl_wavefront"] = r.metrics.strehl_wavefront;
  j["tt_jitter_psf_mas"] = r.metrics.tt_jitter_psf_mas;
  j["tt_q90_psf_mas"] = r.metrics.tt_q90_psf_mas;
  j["tt_jitter_wf_mas"] = r.metrics.tt_jitter_wf_mas;
  j["tt_q90_wf_mas"] = r.metrics.tt_q90_wf_mas;
  j["wavefront_rms_nm"] = r.metrics.wavefront_rms_nm;
  j["open_loop_rms_nm"] = r.open_loop_rms_nm;
  j["max_petal_piston_rms_nm"] = r.max_petal_piston_rms_nm();
  j["petal_piston_rms_nm"] = vec(r.petal_piston_rms_nm());  // the gated quantity per petal (TT removed)
  j["petal_piston_with_tt_rms_nm"] = vec(r.petal_piston_with_tt_rms_nm());  // the global tip-tilt left in
  // Petal pistons at the start (the injected initial petal error) and the end (sim/validation.hpp).
  j["initial_petal_piston_nm"] = vec(r.initial_petal_piston_nm);
  j["final_petal_piston_nm"] = vec(r.final_petal_piston_nm);
  j["driven_petal"] = r.driven_petal;
  j["driven_petal_initial_nm"] = r.driven_petal_initial_nm;
  j["driven_petal_final_nm"] = r.driven_petal_final_nm;
  // Fragments in sheet order (by petal label, as petals.fits and time_series.petal_piston_nm);
  // "fragment" is the metrics' own 1-based raster-order number (AOSAT's).
  Json frg = Json::array();
  for (const auto& sf : sheet_fragments(r)) {
    const auto& f = r.metrics.fragments[static_cast<std::size_t>(sf.index)];
    Json o = Json::object();
    o["name"] = sf.name;
    o["petal"] = sf.petal;
    o["fragment"] = sf.index + 1;
    o["piston_mean_nm"] = f.piston_mean_nm;
    o["piston_rms_nm"] = f.piston_rms_nm;
    o["tip_mean_mas"] = f.tip_mean_mas;
    o["tip_rms_mas"] = f.tip_rms_mas;
    o["tilt_mean_mas"] = f.tilt_mean_mas;
    o["tilt_rms_mas"] = f.tilt_rms_mas;
    o["n_pixels"] = f.n_pixels;
    o["centroid_x_m"] = f.centroid_x_m;
    o["centroid_y_m"] = f.centroid_y_m;
    frg.push_back(o);
  }
  j["fragments"] = frg;
  j["zernike_mean_nm"] = vec(r.metrics.zernike_mean_nm);
  j["zernike_rms_nm"] = vec(r.metrics.zernike_rms_nm);
  Json tvc = Json::object();
  tvc["separation_arcsec"] = vec(r.metrics.tvc.separation_arcsec);
  Json nocor = Json::object(), icor = Json::object();
  nocor["mean"] = vec(r.metrics.tvc.nocor_mean);
  nocor["min"] = vec(r.metrics.tvc.nocor_min);
  nocor["max"] = vec(r.metrics.tvc.nocor_max);
  icor["mean"] = vec(r.metrics.tvc.icor_mean);
  icor["min"] = vec(r.metrics.tvc.icor_min);
  icor["max"] = vec(r.metrics.tvc.icor_max);
  tvc["nocor"] = nocor;
  tvc["icor"] = icor;
  tvc["raw_contrast"] = vec(r.metrics.tvc.raw_contrast);
  j["tvc"] = tvc;
  if (r.metrics.has_aosat) {
    j["aosat"] = aosat_json(r.metrics.aosat);
    j["unbiased"] = aosat_unbiased_json(r.metrics.aosat);
  }
  j["modal_variance_nm2"] = vec(r.modal_variance_nm2);
  Json ccs = Json::object();
  ccs["frames"] = r.ccs.frames;
  ccs["scaled_frames"] = r.ccs.scaled_frames;
  ccs["cut_frames"] = r.ccs.cut_frames;
  ccs["dropped_frames"] = r.ccs.dropped_frames;
  ccs["max_modes_cut"] = r.ccs.max_modes_cut;
  ccs["force_scaled_frames"] = r.ccs.force_scaled_frames;
  ccs["max_force_n"] = r.ccs.max_force_n;
  ccs["max_requested_force_n"] = r.ccs.max_requested_force_n;
  ccs["max_gap_m"] = r.ccs.max_gap_m;
  ccs["max_speed_m_per_s"] = r.ccs.max_speed_m_per_s;
  j["ccs"] = ccs;
  j["actuators"] = actuator_json(r);
  Json prof = Json::object();
  const double nf = std::max<long>(1, r.profile.frames);
  prof["atmosphere_ms"] = 1e3 * r.profile.atmosphere_s / nf;
  prof["mirror_ms"] = 1e3 * r.profile.mirror_s / nf;
  prof["wfs_ms"] = 1e3 * r.profile.wfs_s / nf;
  prof["cm_ms"] = 1e3 * r.profile.cm_s / nf;
  prof["control_ms"] = 1e3 * r.profile.control_s / nf;
  prof["ccs_ms"] = 1e3 * r.profile.ccs_s / nf;
  prof["modal_ms"] = 1e3 * r.profile.modal_s / nf;
  prof["metrics_ms"] = 1e3 * r.profile.observers_s / nf;
  j["profile_per_frame"] = prof;
  Json ts = Json::object();
  ts["strehl"] = vec(r.strehl_t);
  ts["tip_mas"] = vec(r.tip_mas_t);
  ts["tilt_mas"] = vec(r.tilt_mas_t);
  Json pp = Json::array();
  for (const auto& p : r.petal_piston_nm_t) pp.push_back(vec(p));
  ts["petal_piston_nm"] = pp;
  Json ppt = Json::array();
  for (const auto& p : r.petal_piston_tt_removed_nm_t) ppt.push_back(vec(p));
  ts["petal_piston_tt_removed_nm"] = ppt;
  ts["ccs_modes_cut"] = vec(r.ccs_modes_cut_t);
  ts["ccs_requested_force_n"] = vec(r.ccs_requested_force_n_t);
  j["time_series"] = ts;
  return j;
}

std::string summary_text(const sim::ValidationResult& r, const Json& run) {
  std::ostringstream os;
  os << "srtc validation summary\n";
  if (run.is_object() && run.contains("foreign_inputs") && !run["foreign_inputs"].empty())
    os << "WARNING: inputs of another configuration were used (--force-foreign): " << json_text(run["foreign_inputs"]) << "\n";
  if (run.is_object() && !run.empty()) os << "run: " << json_text(run) << "\n";
  // The gate this sheet applied (0 = that check disabled), so a PASSED sheet says against what.
  const sim::ThresholdOptions& t = r.thresholds;
  auto off = [](double v, double disabled_below) {
    std::ostringstream o;
    if (v <= disabled_below) o << "off";
    else o << v;
    return o.str();
  };
  os << "thresholds applied (validation.thresholds): min_strehl " << off(t.min_strehl, 0) << ", max_petal_piston_nm "
     << off(t.max_petal_piston_nm, 0) << ", max_wavefront_rms_nm " << off(t.max_wavefront_rms_nm, 0)
     << ", max_tt_jitter_mas " << off(t.max_tt_jitter_mas, 0) << ", max_dropped_fraction "
     << (t.max_dropped_fraction < 0 ? std::string("off") : off(t.max_dropped_fraction, -1)) << ", max_warmup_residual_ratio "
     << off(t.max_warmup_residual_ratio, 0) << "\n";
  os << line("warmup_max_residual_ratio", r.warmup_max_residual_ratio)
     << line("warmup_worst_frame", r.warmup_worst_frame);
  os << line("frames (warm-up excluded)", r.n_frames - r.warmup_frames) << line("warmup_frames", r.warmup_frames)
     << line("science_wavelength_um", r.science_wavelength_m * 1e6) << line("pupil_rotation_deg", r.rotation_deg)
     << line("frames_per_second", r.frames_per_second, 4) << "\n"
     << line("strehl_peak", r.metrics.strehl_peak) << line("strehl_wavefront", r.metrics.strehl_wavefront)
     << line("wavefront_rms_nm", r.metrics.wavefront_rms_nm) << line("open_loop_rms_nm", r.open_loop_rms_nm)
     << line("tt_jitter_psf_mas", r.metrics.tt_jitter_psf_mas) << line("tt_q90_psf_mas", r.metrics.tt_q90_psf_mas)
     << line("tt_jitter_wf_mas", r.metrics.tt_jitter_wf_mas) << line("tt_q90_wf_mas", r.metrics.tt_q90_wf_mas)
     << line("max_petal_piston_rms_nm", r.max_petal_piston_rms_nm());
  {
    std::ostringstream k;
    k << "petal_piston_rms_nm (petal 1..)";
    os << k.str();
    for (std::size_t c = k.str().size(); c < 34; ++c) os << ' ';
    for (double v : r.petal_piston_rms_nm()) os << v << ' ';
    os << "\n";
    std::ostringstream k2;
    k2 << "petal_piston_with_tt_rms_nm";
    os << k2.str();
    for (std::size_t c = k2.str().size(); c < 34; ++c) os << ' ';
    for (double v : r.petal_piston_with_tt_rms_nm()) os << v << ' ';
    os << "\n";
  }
  os << "\n"
     << kTipTiltNote << "\n";
  if (!r.metrics.fragments.empty())
    os << "fragments by petal (petals.fits labels; fragment = AOSAT's raster-order number)\n";
  for (const auto& sf : sheet_fragments(r)) {
    const auto& f = r.metrics.fragments[static_cast<std::size_t>(sf.index)];
    std::ostringstream k;
    k << sf.name << " piston mean/std nm";
    os << k.str();
    for (std::size_t c = k.str().size(); c < 34; ++c) os << ' ';
    os << f.piston_mean_nm << " / " << f.piston_rms_nm << "  (tip rms " << f.tip_rms_mas << " mas, tilt rms "
       << f.tilt_rms_mas << " mas, " << f.n_pixels << " px, fragment " << sf.index + 1 << ")\n";
  }
  if (!r.metrics.zernike_rms_nm.empty()) {
    os << "zernike rms nm (Noll 1..)         ";
    for (double z : r.metrics.zernike_rms_nm) os << z << " ";
    os << "\n";
  }
  if (!r.metrics.tvc.separation_arcsec.empty()) {
    // TVC at a few separations (nearest sample).
    for (double sep : {0.1, 0.2, 0.5}) {
      std::size_t best = 0;
      for (std::size_t i = 0; i < r.metrics.tvc.separation_arcsec.size(); ++i)
        if (std::abs(r.metrics.tvc.separation_arcsec[i] - sep) < std::abs(r.metrics.tvc.separation_arcsec[best] - sep)) best = i;
      std::ostringstream k;
      k << "tvc nocor/icor at " << r.metrics.tvc.separation_arcsec[best] << "\"";
      os << k.str();
      for (std::size_t c = k.str().size(); c < 34; ++c) os << ' ';
      os << (best < r.metrics.tvc.nocor_mean.size() ? r.metrics.tvc.nocor_mean[best] : NAN) << " / "
         << (best < r.metrics.tvc.icor_mean.size() ? r.metrics.tvc.icor_mean[best] : NAN) << "\n";
    }
  }
  if (r.metrics.has_aosat) {  // AOSAT's definitions (summary.json `aosat`, `unbiased`; doc/metrics.md)
    const auto& a = r.metrics.aosat;
    os << "\nAOSAT definitions (summary.json aosat / unbiased)\n"
       << line("s_psf", a.s_psf) << line("s_wf", a.s_wf) << line("std_wf_nm", a.std_wf_nm)
       << line("ttjit_psf_mas (Gaussian fit)", a.ttjit_psf_mas) << line("ttq90_psf_mas", a.ttq90_psf_mas)
       << line("ttjit_wf_mas (plane P-V)", a.ttjit_wf_mas) << line("ttq90_wf_mas", a.ttq90_wf_mas)
       << line("ttjit_wf_grad_mas", a.unbiased.ttjit_wf_grad_mas)
       << line("ttjit_wf_pistfree_mas", a.unbiased.ttjit_wf_pistfree_mas)
       << line("ttjit_psf_circ_mas", a.unbiased.ttjit_psf_circ_mas)
       << line("estim_corr_time_ms", a.tvc_nocor.estim_corr_time_ms);
  }
  os << "\nCCS\n"
     << line("frames", r.ccs.frames) << line("scaled_frames", r.ccs.scaled_frames) << line("cut_frames", r.ccs.cut_frames)
     << line("dropped_frames", r.ccs.dropped_frames) << line("force_scaled_frames", r.ccs.force_scaled_frames)
     << line("max_modes_cut", r.ccs.max_modes_cut)
     << line("max_force_n", r.ccs.max_force_n) << line("max_requested_force_n", r.ccs.max_requested_force_n)
     << line("max_gap_um", r.ccs.max_gap_m * 1e6) << line("max_speed_m_per_s", r.ccs.max_speed_m_per_s) << "\n";
  if (r.actuator_force_rms_n.size() > 0) {
    const ActuatorSummary a = summarise_actuators(r);
    os << "M4 actuators (applied commands)\n" << line("position_rms_um median", a.position_rms_um_median)
       << line("position_rms_um max", a.position_rms_um_max) << line("force_rms_n median", a.force_rms_n_median)
       << line("force_rms_n max", a.force_rms_n_max)
       << line("force_max_n (actuator " + std::to_string(a.force_max_actuator) + ")", a.force_max_n) << "\n";
  }
  os << "verdict: " << (r.passed ? "PASSED" : "FAILED") << "\n";
  for (const auto& f : r.failures) os << "  " << f << "\n";
  return os.str();
}

std::vector<std::string> write_summary(const std::string& dir, const sim::ValidationResult& r, const Json& run) {
  create_directories(dir);
  std::vector<std::string> written;
  const std::filesystem::path d(dir);
  write_text_file((d / "summary.txt").string(), summary_text(r, run));
  written.push_back((d / "summary.txt").string());
  write_text_file((d / "summary.json").string(), json_text(summary_json(r, run), 2) + "\n");
  written.push_back((d / "summary.json").string());
  if (r.actuator_force_rms_n.size() > 0) {
    // A binary table (extension ACTUATORS), one row per M4 actuator in the order of m2c's rows:
    // rms and max |position| [m of surface], rms and max |force| [N] after the warm-up; the
    // provenance of the run on both HDUs.
    const Eigen::Index n_act = r.actuator_force_rms_n.size();
    FitsHeader h = provenance_header(make_provenance(string_field(run, "config_hash"),
                                                     {{"config", string_field(run, "config")},
                                                      {"cm", string_field(run, "cm")}}));
    h.set("NACT", static_cast<std::int64_t>(n_act), "M4 actuators (rows)");
    h.set("WARMUP", static_cast<std::int64_t>(r.warmup_frames), "frames excluded from the statistics");
    std::vector<FitsColumn> columns = {
        {"ACTUATOR", "", Eigen::VectorXd::LinSpaced(n_act, 0.0, static_cast<double>(n_act - 1))},
        {"POS_RMS", "m", r.actuator_position_rms_m},
        {"POS_MAX", "m", r.actuator_position_max_m},
        {"FORCE_RMS", "N", r.actuator_force_rms_n},
        {"FORCE_MAX", "N", r.actuator_force_max_n}};
    write_fits_table((d / "actuators.fits").string(), "ACTUATORS", columns, h);
    written.push_back((d / "actuators.fits").string());
  }
  if (r.petal_labels.size() > 0) {
    // The petal labels of the simulated pupil: the numbering of the fragments and petals on the sheet.
    FitsHeader h = provenance_header(make_provenance(string_field(run, "config_hash"),
                                                     {{"config", string_field(run, "config")},
                                                      {"cm", string_field(run, "cm")}}));
    h.set("BUNIT", std::string(""), "petal label: 0 outside the pupil, 1..n as on the sheet");
    if (r.pupil_pixel_m > 0) h.set("PIXSIZE", r.pupil_pixel_m, "pixel size [m in the pupil]");
    h.set("ROTDEG", r.rotation_deg, "[deg] simulated pupil angle");
    write_fits_image((d / "petals.fits").string(), Eigen::MatrixXd(r.petal_labels.cast<double>().matrix()), h);
    written.push_back((d / "petals.fits").string());
  }
  std::string title = "srtc validation";
  if (!string_field(run, "config").empty()) title += " of " + std::filesystem::path(string_field(run, "config")).filename().string();
  if (!string_field(run, "cm").empty()) title += ", CM " + std::filesystem::path(string_field(run, "cm")).filename().string();
  title += r.passed ? ": PASSED" : ": FAILED";
  for (auto& p : write_summary_plots(dir, r, title)) written.push_back(std::move(p));
  return written;
}

std::vector<std::string> write_analysis_plots(const std::string& dir, const sim::ValidationResult& r,
                                              const std::string& title) {
  create_directories(dir);
  return write_summary_plots(dir, r, title, false);
}

}  // namespace srtc::io
