// Plots of the validation summary sheet (io/plot.hpp: PLplot's cairo devices, atomic writes).
#include "io/summary_plots.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "srtc/core/units.hpp"
#include "srtc/io/plot.hpp"

namespace srtc::io {
namespace {

/// Dynamic range of the log-scale PSF image (decades below its peak).
constexpr double kPsfDecades = 6.0;
/// Half width of the PSF image in control radii (the whole array when the radius is unknown).
constexpr double kPsfHalfWidthControlRadii = 1.5;

std::string num(double v, int precision = 3) {
  std::ostringstream os;
  os.precision(precision);
  os << v;
  return os.str();
}

/// lambda/D [mas] of the science wavelength, 0 when D is unknown.
double lambda_over_d_mas(const sim::ValidationResult& r) {
  return r.lambda_over_d_diameter_m > 0 ? r.science_wavelength_m / r.lambda_over_d_diameter_m * units::kRadToMas : 0.0;
}

/// Time axis of the per-frame series [s] from the first measured frame (frame numbers when the
/// frame period is unknown); the label says which.
std::vector<double> time_axis(const sim::ValidationResult& r, std::size_t n, std::string& label) {
  std::vector<double> t(n);
  const bool seconds = r.frame_period_s > 0;
  for (std::size_t i = 0; i < n; ++i)
    t[i] = seconds ? (r.warmup_frames + static_cast<double>(i)) * r.frame_period_s : r.warmup_frames + static_cast<double>(i);
  label = seconds ? "time since the loop started [s]" : "frame";
  return t;
}

std::optional<MapPanel> psf_panel(const sim::ValidationResult& r) {
  const Eigen::ArrayXXd& psf = r.metrics.long_exposure_psf;
  if (psf.size() == 0 || r.metrics.psf_pixel_mas <= 0) return std::nullopt;
  const int n = static_cast<int>(psf.cols()), c = n / 2;  // zero frequency at (n/2, n/2)
  int half = c;
  const double lod = lambda_over_d_mas(r);
  if (lod > 0 && r.control_radius_lambda_d > 0)
    half = std::min(c, static_cast<int>(std::ceil(kPsfHalfWidthControlRadii * r.control_radius_lambda_d * lod /
                                                  r.metrics.psf_pixel_mas)));
  const int side = std::min(2 * half + 1, n - (c - half));
  MapPanel p;
  p.map = psf.block(c - half, c - half, side, side);
  const double top = std::log10(std::max(p.map.maxCoeff(), 1e-300));
  p.log_scale = true;
  p.z_min = top - kPsfDecades;
  p.z_max = top;
  const double px = r.metrics.psf_pixel_mas;
  p.x_min = p.y_min = (-half - 0.5) * px;
  p.x_max = p.y_max = (side - half - 0.5) * px;
  p.title = "Long-exposure PSF at " + num(r.science_wavelength_m * 1e6) + " #gmm (peak = Strehl " +
            num(r.metrics.strehl_peak) + ")";
  p.xlabel = "x [mas]";
  p.ylabel = "y [mas]";
  p.colour_label = "I / I#dperfect peak#u";
  return p;
}

/// A pupil map [nm] with axes in metres (pixel edges), 0 outside the pupil.
MapPanel pupil_map_panel(const sim::ValidationResult& r, const Eigen::ArrayXXd& map_nm, bool symmetric) {
  MapPanel p;
  p.map = map_nm;
  const int n = static_cast<int>(map_nm.cols());
  if (r.pupil_pixel_m > 0) {
    p.x_min = p.y_min = -0.5 * n * r.pupil_pixel_m;
    p.x_max = p.y_max = 0.5 * n * r.pupil_pixel_m;
    p.xlabel = "x [m]";
    p.ylabel = "y [m]";
  }
  p.colour_label = "nm";
  // Colour range up to the 99th percentile of |value| over the pupil: a few partly transmitting
  // pixels at the spiders and the rim would otherwise take the whole scale (the bar says so).
  std::vector<double> v;
  for (Eigen::Index i = 0; i < map_nm.size(); ++i)
    if (r.pupil.size() == map_nm.size() ? r.pupil(i) > 0 : map_nm(i) != 0) v.push_back(std::abs(map_nm(i)));
  double top = std::max(1e-3, map_nm.abs().maxCoeff());
  if (v.size() > 100) {
    const std::size_t k = static_cast<std::size_t>(0.99 * static_cast<double>(v.size() - 1));
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
    if (v[k] > 0 && v[k] < top) {
      top = v[k];
      p.colour_label = "nm (99th pct)";
    }
  }
  p.z_min = symmetric ? -top : 0.0;
  p.z_max = top;
  return p;
}

std::optional<MapPanel> residual_rms_panel(const sim::ValidationResult& r) {
  if (r.metrics.rms_residual_nm.size() == 0) return std::nullopt;
  MapPanel p = pupil_map_panel(r, r.metrics.rms_residual_nm, false);
  p.title = "Residual wavefront rms over time (piston removed), mean " + num(r.metrics.wavefront_rms_nm) + " nm";
  return p;
}

std::optional<MapPanel> residual_mean_panel(const sim::ValidationResult& r) {
  if (r.metrics.mean_residual_nm.size() == 0) return std::nullopt;
  MapPanel p = pupil_map_panel(r, r.metrics.mean_residual_nm, true);
  p.title = "Residual wavefront, mean over time (static part)";
  return p;
}

std::optional<LinePanel> strehl_panel(const sim::ValidationResult& r) {
  if (r.strehl_t.empty()) return std::nullopt;
  LinePanel p;
  std::string tl;
  p.series = {{"exp(-#gs#u2#d) per frame", time_axis(r, r.strehl_t.size(), tl), r.strehl_t}};
  p.ref_lines.push_back({r.metrics.strehl_peak, "strehl_peak " + num(r.metrics.strehl_peak) + " (long exp.)"});
  if (r.thresholds.min_strehl > 0)
    p.ref_lines.push_back({r.thresholds.min_strehl, "gate min_strehl " + num(r.thresholds.min_strehl)});
  p.title = "Strehl at " + num(r.science_wavelength_m * 1e6) + " #gmm";
  p.xlabel = tl;
  p.ylabel = "Strehl";
  return p;
}

std::optional<LinePanel> tiptilt_panel(const sim::ValidationResult& r) {
  if (r.tip_mas_t.empty()) return std::nullopt;
  LinePanel p;
  std::string tl;
  const auto t = time_axis(r, r.tip_mas_t.size(), tl);
  p.series = {{"tip (x)", t, r.tip_mas_t}, {"tilt (y)", t, r.tilt_mas_t}};
  if (r.thresholds.max_tt_jitter_mas > 0) {
    const std::string l = "#[0x00b1]" + num(r.thresholds.max_tt_jitter_mas) + " mas: gate on the rms";
    p.ref_lines.push_back({r.thresholds.max_tt_jitter_mas, l});
    p.ref_lines.push_back({-r.thresholds.max_tt_jitter_mas, l});
  }
  p.title = "Wavefront tip-tilt (plane fit), jitter " + num(r.metrics.tt_jitter_wf_mas) + " mas rms";
  p.xlabel = tl;
  p.ylabel = "angle [mas]";
  return p;
}

std::optional<LinePanel> petal_panel(const sim::ValidationResult& r) {
  // The gated series: tip-tilt removed (sim/validation.hpp).
  const auto& series = r.petal_piston_tt_removed_nm_t;
  if (series.empty() || series.front().empty()) return std::nullopt;
  LinePanel p;
  std::string tl;
  const auto t = time_axis(r, series.front().size(), tl);
  for (std::size_t k = 0; k < series.size(); ++k) p.series.push_back({"petal " + std::to_string(k + 1), t, series[k]});
  if (r.thresholds.max_petal_piston_nm > 0) {
    const std::string l = "#[0x00b1]" + num(r.thresholds.max_petal_piston_nm) + " nm: gate on the rms";
    p.ref_lines.push_back({r.thresholds.max_petal_piston_nm, l});
    p.ref_lines.push_back({-r.thresholds.max_petal_piston_nm, l});
  }
  p.title = "Petal piston, TT removed (petals.fits), worst rms " + num(r.max_petal_piston_rms_nm()) + " nm";
  p.xlabel = tl;
  p.ylabel = "piston [nm]";
  return p;
}

std::optional<LinePanel> modal_panel(const sim::ValidationResult& r) {
  if (r.modal_variance_nm2.size() == 0) return std::nullopt;
  LinePanel p;
  PlotSeries s{"", {}, {}};
  for (Eigen::Index i = 0; i < r.modal_variance_nm2.size(); ++i) {
    s.x.push_back(static_cast<double>(i + 1));
    s.y.push_back(r.modal_variance_nm2[i]);
  }
  p.series = {s};
  p.log_x = p.log_y = true;
  p.title = "Residual variance per mode (modal basis of the CM)";
  p.xlabel = "mode number (petals, tip/tilt, KL)";
  p.ylabel = "variance [nm#u2#d]";
  return p;
}

std::optional<LinePanel> tvc_panel(const sim::ValidationResult& r) {
  const auto& tvc = r.metrics.tvc;
  if (tvc.separation_arcsec.empty()) return std::nullopt;
  const double lod_arcsec = lambda_over_d_mas(r) * 1e-3;
  std::vector<double> x = tvc.separation_arcsec;
  if (lod_arcsec > 0)
    for (double& v : x) v /= lod_arcsec;
  LinePanel p;
  p.series = {{"5#gs TVC nocor, mean", x, tvc.nocor_mean},
              {"5#gs TVC nocor, max", x, tvc.nocor_max},
              {"5#gs TVC icor, mean", x, tvc.icor_mean},
              {"raw contrast (PSF)", x, tvc.raw_contrast}};
  if (lod_arcsec > 0 && r.control_radius_lambda_d > 0)
    p.ref_lines.push_back({r.control_radius_lambda_d, "control radius " + num(r.control_radius_lambda_d) + " #gl/D", true});
  p.log_y = true;
  p.title = "TVC: temporal variance contrast (icor: ideal coronagraph)";
  p.xlabel = lod_arcsec > 0 ? "separation [#gl/D]" : "separation [arcsec]";
  p.ylabel = "contrast";
  return p;
}

std::optional<LinePanel> zernike_panel(const sim::ValidationResult& r) {
  const auto& rms = r.metrics.zernike_rms_nm;
  const auto& mean = r.metrics.zernike_mean_nm;
  if (rms.empty()) return std::nullopt;
  std::vector<double> j(rms.size());
  for (std::size_t i = 0; i < j.size(); ++i) j[i] = static_cast<double>(i + 1);
  LinePanel p;
  p.series = {{"rms over time", j, rms, true}, {"mean over time", j, mean, true}};
  p.title = "Zernike residual (Noll j; 2 = tip x, 3 = tilt y, 4 = defocus)";
  p.xlabel = "Noll index j";
  p.ylabel = "coefficient [nm rms]";
  return p;
}

/// Per-fragment piston (nm) or tip/tilt (mas) against the petal number.
std::optional<LinePanel> fragment_panel(const sim::ValidationResult& r, bool piston) {
  const auto frags = sheet_fragments(r);
  if (frags.empty()) return std::nullopt;
  const bool petals = frags.front().petal > 0;
  std::vector<double> x;
  PlotSeries a, b, c, d;
  for (std::size_t k = 0; k < frags.size(); ++k) {
    const auto& f = r.metrics.fragments[static_cast<std::size_t>(frags[k].index)];
    x.push_back(petals ? frags[k].petal : frags[k].index + 1);
    a.y.push_back(piston ? f.piston_rms_nm : f.tip_rms_mas);
    b.y.push_back(piston ? f.piston_mean_nm : f.tilt_rms_mas);
    c.y.push_back(f.tip_mean_mas);
    d.y.push_back(f.tilt_mean_mas);
  }
  a.x = b.x = c.x = d.x = x;
  a.markers = b.markers = c.markers = d.markers = true;
  LinePanel p;
  p.xlabel = petals ? "petal (petals.fits label)" : "fragment (raster order)";
  if (piston) {
    a.label = "piston std over time (AOSAT frg)";
    b.label = "piston mean over time";
    p.series = {a, b};
    if (r.thresholds.max_petal_piston_nm > 0)
      p.ref_lines.push_back({r.thresholds.max_petal_piston_nm,
                             num(r.thresholds.max_petal_piston_nm) + " nm: petal gate (petal rms)"});
    p.title = "Fragment piston";
    p.ylabel = "piston [nm]";
  } else {
    a.label = "tip (x) rms";
    b.label = "tilt (y) rms";
    c.label = "tip (x) mean";
    d.label = "tilt (y) mean";
    p.series = {a, b, c, d};
    p.title = "Fragment tip and tilt (plane fit per fragment)";
    p.ylabel = "angle [mas]";
  }
  return p;
}

/// The KPPs, the thresholds and the CCS counters as text lines.
TextPanel kpp_panel(const sim::ValidationResult& r, bool verdict) {
  TextPanel p;
  p.title = verdict ? std::string("Verdict: ") + (r.passed ? "PASSED" : "FAILED") : "KPPs (no thresholds applied)";
  auto row = [](const std::string& key, const std::string& value) {
    std::string s = key;
    s.resize(std::max<std::size_t>(s.size() + 1, 30), ' ');
    return s + value;
  };
  auto gate_of = [](double v) { return v > 0 ? num(v) : std::string("off"); };
  // Without a verdict (srtc analyze) no gate is shown.
  auto gate = [&](double v) { return verdict ? gate_of(v) : std::string("-"); };
  const auto& t = r.thresholds;
  const auto& m = r.metrics;
  p.lines = {
      row("science wavelength", num(r.science_wavelength_m * 1e6) + " um, pupil " + num(r.rotation_deg) + " deg"),
      row("frames (after warm-up)", std::to_string(r.n_frames - r.warmup_frames) + " (" +
                                        (r.frame_period_s > 0 ? num((r.n_frames - r.warmup_frames) * r.frame_period_s) + " s)"
                                                              : std::string("? s)"))),
      row("strehl_peak (long exp.)", num(m.strehl_peak) + "   gate >= " + gate(t.min_strehl)),
      row("strehl_wavefront", num(m.strehl_wavefront)),
      row("wavefront_rms_nm", num(m.wavefront_rms_nm) + "   gate <= " + gate(t.max_wavefront_rms_nm)),
      row("open_loop_rms_nm", verdict ? num(r.open_loop_rms_nm) : std::string("-")),
      row("tt_jitter_wf_mas (plane)", num(m.tt_jitter_wf_mas) + "   gate <= " + gate(t.max_tt_jitter_mas)),
      row("tt_jitter_psf_mas (centroid)", num(m.tt_jitter_psf_mas) + "   (not gated)"),
      row("max_petal_piston_rms_nm", num(r.max_petal_piston_rms_nm()) + "   gate <= " + gate(t.max_petal_piston_nm)),
  };
  if (!verdict) {
    // srtc analyze: the wavefront metrics only (no loop, no CCS, no gates).
    for (auto& l : p.lines) {
      const auto at = l.find("   gate");
      if (at != std::string::npos) l.erase(at);
    }
    return p;
  }
  const std::vector<std::string> loop_lines = {
      row("warm-up residual/turbulence", num(r.warmup_max_residual_ratio) + "   gate <= " + gate(t.max_warmup_residual_ratio)),
      "",
      "CCS (after warm-up)",
      row("frames / scaled / cut", std::to_string(r.ccs.frames) + " / " + std::to_string(r.ccs.scaled_frames) + " / " +
                                       std::to_string(r.ccs.cut_frames)),
      row("dropped / force-scaled", std::to_string(r.ccs.dropped_frames) + " / " + std::to_string(r.ccs.force_scaled_frames) +
                                        "   gate <= " + (t.max_dropped_fraction < 0 ? std::string("off") : num(t.max_dropped_fraction)) +
                                        " of frames"),
      row("max modes cut", std::to_string(r.ccs.max_modes_cut)),
      row("max force applied/requested", num(r.ccs.max_force_n) + " / " + num(r.ccs.max_requested_force_n) + " N"),
      row("max gap / speed", num(r.ccs.max_gap_m * 1e6) + " um / " + num(r.ccs.max_speed_m_per_s) + " m/s"),
  };
  p.lines.insert(p.lines.end(), loop_lines.begin(), loop_lines.end());
  for (const auto& f : r.failures) p.lines.push_back("FAIL: " + f);
  return p;
}

}  // namespace

std::vector<SheetFragment> sheet_fragments(const sim::ValidationResult& r) {
  std::vector<SheetFragment> out;
  const std::size_t n = r.metrics.fragments.size();
  const bool petals = r.fragment_petal.size() == n && n > 0 &&
                      std::all_of(r.fragment_petal.begin(), r.fragment_petal.end(), [](int p) { return p > 0; });
  for (std::size_t i = 0; i < n; ++i) {
    SheetFragment f;
    f.index = static_cast<int>(i);
    f.petal = petals ? r.fragment_petal[i] : 0;
    f.name = petals ? "petal " + std::to_string(f.petal) : "fragment " + std::to_string(i + 1);
    out.push_back(f);
  }
  std::stable_sort(out.begin(), out.end(), [](const SheetFragment& a, const SheetFragment& b) { return a.petal < b.petal; });
  // Two fragments of one petal (a petal cut in two): "petal P.1", "petal P.2".
  for (std::size_t i = 0; i < out.size(); ++i) {
    if (out[i].petal == 0) continue;
    std::size_t e = i;
    while (e + 1 < out.size() && out[e + 1].petal == out[i].petal) ++e;
    if (e > i)
      for (std::size_t k = i; k <= e; ++k) {
        out[k].name.push_back('.');
        out[k].name.append(std::to_string(k - i + 1));
      }
    i = e;
  }
  return out;
}

std::vector<std::string> write_summary_plots(const std::string& dir, const sim::ValidationResult& r,
                                             const std::string& title, bool verdict) {
  namespace fs = std::filesystem;
  std::vector<std::string> out;
  auto one = [&](const char* name, const auto& panel) {
    if (!panel) return;
    const std::string path = (fs::path(dir) / name).string();
    write_plot(path, *panel);
    out.push_back(path);
  };
  const auto psf = psf_panel(r);
  const auto rms = residual_rms_panel(r);
  const auto strehl = strehl_panel(r);
  const auto tt = tiptilt_panel(r);
  const auto petal = petal_panel(r);
  const auto tvc = tvc_panel(r);
  const auto zernike = zernike_panel(r);
  const auto frag_piston = fragment_panel(r, true);
  const auto frag_tt = fragment_panel(r, false);
  one("psf.png", psf);
  one("residual_map.png", rms);
  one("residual_mean_map.png", residual_mean_panel(r));
  one("strehl.png", strehl);
  one("tiptilt.png", tt);
  one("petal_piston.png", petal);
  one("modal_variance.png", modal_panel(r));
  one("tvc.png", tvc);
  one("zernike.png", zernike);
  if (frag_piston && frag_tt) {
    const std::string path = (fs::path(dir) / "fragments.png").string();
    write_page(path, {*frag_piston, *frag_tt}, 2, 1, "Fragments: piston, tip and tilt (AOSAT frg)");
    out.push_back(path);
  }
  // The one-page sheet: the KPPs and the CCS counters with the main curves and maps.
  std::vector<Panel> page = {kpp_panel(r, verdict)};
  for (const auto* p : {&psf, &rms}) if (*p) page.push_back(**p);
  for (const auto* p : {&strehl, &tt, &petal, &tvc, &zernike, &frag_piston}) if (*p) page.push_back(**p);
  const int rows = static_cast<int>((page.size() + 2) / 3);
  for (const char* name : {"sheet.png", "sheet.pdf"}) {
    const std::string path = (fs::path(dir) / name).string();
    write_page(path, page, 3, rows, title);
    out.push_back(path);
  }
  return out;
}

}  // namespace srtc::io
