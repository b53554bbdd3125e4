// PNG plots of the validation summary sheet, drawn with PLplot's pngcairo driver.
#include "io/summary_plots.hpp"

#include <plplot/plplot.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

namespace srtc::io {
namespace {

/// Page size of every plot [pixels].
constexpr int kWidthPx = 900, kHeightPx = 650;
/// Dynamic range of the log-scale PSF image (decades below the peak).
constexpr double kPsfDecades = 6.0;
/// Floor of log-scale curves (values <= 0 are drawn at this).
constexpr double kLogFloor = 1e-12;

struct Series {
  std::vector<double> y;
  int colour = 2;  // cmap0 index
  std::string label;
};

void begin(const std::string& path) {
  plsdev("pngcairo");
  plsfnam(path.c_str());
  plspage(0, 0, kWidthPx, kHeightPx, 0, 0);
  plscolbg(255, 255, 255);
  plscol0(1, 0, 0, 0);       // axes, labels: black
  plscol0(2, 31, 119, 180);  // blue
  plscol0(3, 214, 39, 40);   // red
  plscol0(4, 44, 160, 44);   // green
  plscol0(5, 255, 127, 14);  // orange
  plscol0(6, 148, 103, 189); // purple
  plscol0(7, 140, 86, 75);   // brown
  plscol0(8, 127, 127, 127); // grey
  plinit();
  plcol0(1);
}

void line_plot(const std::string& path, const std::string& title, const std::string& xlabel, const std::string& ylabel,
               const std::vector<double>& x, const std::vector<Series>& series, bool log_y) {
  if (x.empty() || series.empty()) return;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  auto tr = [&](double v) { return log_y ? std::log10(std::max(v, kLogFloor)) : v; };
  for (const auto& s : series)
    for (double v : s.y)
      if (std::isfinite(v)) lo = std::min(lo, tr(v)), hi = std::max(hi, tr(v));
  if (!std::isfinite(lo)) return;
  if (hi - lo < 1e-12 * std::max(1.0, std::abs(hi))) lo -= 0.5, hi += 0.5;
  const double pad = 0.05 * (hi - lo);
  begin(path);
  plenv(x.front(), x.back() > x.front() ? x.back() : x.front() + 1, lo - pad, hi + pad, 0, log_y ? 20 : 0);
  pllab(xlabel.c_str(), ylabel.c_str(), title.c_str());
  double ly = hi + pad;
  for (const auto& s : series) {
    std::vector<double> xx, yy;
    for (std::size_t i = 0; i < std::min(x.size(), s.y.size()); ++i)
      if (std::isfinite(s.y[i])) xx.push_back(x[i]), yy.push_back(tr(s.y[i]));
    plcol0(s.colour);
    if (!xx.empty()) plline(static_cast<PLINT>(xx.size()), xx.data(), yy.data());
    if (!s.label.empty()) {
      ly -= 0.06 * (hi - lo + 2 * pad);
      plptex(x.front() + 0.02 * (x.back() - x.front()), ly, 1, 0, 0, s.label.c_str());
    }
  }
  plend();
}

void image_plot(const std::string& path, const std::string& title, const std::string& xlabel, const std::string& ylabel,
                const Eigen::ArrayXXd& img, double half_x, double half_y, double zmin, double zmax) {
  if (img.size() == 0) return;
  const int ny = static_cast<int>(img.rows()), nx = static_cast<int>(img.cols());
  std::vector<PLFLT> storage(static_cast<std::size_t>(nx) * ny);
  std::vector<PLFLT*> rows(nx);
  for (int ix = 0; ix < nx; ++ix) {
    rows[ix] = storage.data() + static_cast<std::size_t>(ix) * ny;
    for (int iy = 0; iy < ny; ++iy) rows[ix][iy] = std::clamp(img(iy, ix), zmin, zmax);
  }
  begin(path);
  plenv(-half_x, half_x, -half_y, half_y, 1, 0);
  pllab(xlabel.c_str(), ylabel.c_str(), title.c_str());
  // cmap1: dark blue -> white -> yellow/red.
  PLFLT pos[3] = {0.0, 0.5, 1.0}, red[3] = {0.0, 1.0, 0.9}, green[3] = {0.0, 1.0, 0.2}, blue[3] = {0.4, 1.0, 0.0};
  plscmap1n(256);
  plscmap1l(1, 3, pos, red, green, blue, nullptr);
  plimage(rows.data(), nx, ny, -half_x, half_x, -half_y, half_y, zmin, zmax, -half_x, half_x, -half_y, half_y);
  plcol0(1);
  plbox("bcnst", 0, 0, "bcnstv", 0, 0);
  plend();
}

std::vector<double> frames_axis(std::size_t n, int first) {
  std::vector<double> x(n);
  for (std::size_t i = 0; i < n; ++i) x[i] = first + static_cast<double>(i);
  return x;
}

}  // namespace

std::vector<std::string> write_summary_plots(const std::string& dir, const sim::ValidationResult& r) {
  namespace fs = std::filesystem;
  std::vector<std::string> out;
  auto file = [&](const char* name) { return (fs::path(dir) / name).string(); };
  auto done = [&](const std::string& p) {
    if (fs::exists(p)) out.push_back(p);
  };

  // Long-exposure PSF, log scale, in mas.
  if (r.metrics.long_exposure_psf.size() > 0) {
    Eigen::ArrayXXd l = r.metrics.long_exposure_psf.max(kLogFloor).log10();
    const double top = l.maxCoeff();
    const double half = 0.5 * r.metrics.long_exposure_psf.cols() * r.metrics.psf_pixel_mas;
    const std::string p = file("psf.png");
    image_plot(p, "Long-exposure PSF (log10, peak = Strehl)", "x [mas]", "y [mas]", l, half, half, top - kPsfDecades, top);
    done(p);
  }
  // Mean residual wavefront map [nm].
  if (r.metrics.mean_residual_nm.size() > 0) {
    const double a = std::max(1e-3, r.metrics.mean_residual_nm.abs().maxCoeff());
    const double half = 0.5 * r.metrics.mean_residual_nm.cols();
    const std::string p = file("residual_map.png");
    image_plot(p, "Mean residual wavefront [nm]", "x [pixels]", "y [pixels]", r.metrics.mean_residual_nm, half, half, -a, a);
    done(p);
  }
  const std::vector<double> t = frames_axis(r.strehl_t.size(), r.warmup_frames);
  {
    const std::string p = file("strehl.png");
    line_plot(p, "Strehl (exp(-sigma^2)) vs frame", "frame", "Strehl", t, {{r.strehl_t, 2, ""}}, false);
    done(p);
  }
  {
    const std::string p = file("tiptilt.png");
    line_plot(p, "Residual tip-tilt vs frame", "frame", "[mas]", t,
              {{r.tip_mas_t, 2, "tip (x)"}, {r.tilt_mas_t, 3, "tilt (y)"}}, false);
    done(p);
  }
  if (!r.petal_piston_nm_t.empty()) {
    std::vector<Series> s;
    for (std::size_t k = 0; k < r.petal_piston_nm_t.size(); ++k)
      s.push_back({r.petal_piston_nm_t[k], 2 + static_cast<int>(k % 7), "petal " + std::to_string(k + 1)});
    const std::string p = file("petal_piston.png");
    line_plot(p, "Petal piston vs frame", "frame", "[nm]", t, s, false);
    done(p);
  }
  if (r.modal_variance_nm2.size() > 0) {
    std::vector<double> idx = frames_axis(static_cast<std::size_t>(r.modal_variance_nm2.size()), 0);
    std::vector<double> v(r.modal_variance_nm2.data(), r.modal_variance_nm2.data() + r.modal_variance_nm2.size());
    const std::string p = file("modal_variance.png");
    line_plot(p, "Residual modal variance", "mode index", "[nm^2]", idx, {{v, 2, ""}}, true);
    done(p);
  }
  if (!r.metrics.tvc.separation_arcsec.empty()) {
    const std::string p = file("tvc.png");
    line_plot(p, "Temporal variance contrast", "separation [arcsec]", "5 sigma contrast", r.metrics.tvc.separation_arcsec,
              {{r.metrics.tvc.nocor_mean, 2, "no coronagraph (mean)"},
               {r.metrics.tvc.nocor_max, 8, "no coronagraph (max)"},
               {r.metrics.tvc.icor_mean, 3, "ideal coronagraph (mean)"},
               {r.metrics.tvc.raw_contrast, 4, "raw PSF contrast"}},
              true);
    done(p);
  }
  return out;
}

}  // namespace srtc::io
