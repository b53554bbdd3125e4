// Figures with PLplot's pngcairo / pdfcairo devices.
#include "srtc/io/plot.hpp"

#include <plplot.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>

#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"

namespace srtc::io {
namespace {

constexpr int kWidthPx = 900;   // one-panel figure size in pixels
constexpr int kHeightPx = 640;
constexpr int kDpi = 96;        // screen resolution: fonts at their nominal size
constexpr double kPointsPerPixel = 72.0 / kDpi;  // PDF pages are sized in points
constexpr int kColourLevels = 256;
constexpr PLINT kInk = 15;      // colour index of axes and text (set to black)

std::mutex& plplot_mutex() {
  static std::mutex m;
  return m;
}

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

/// IoError unless PLplot has the device (it would otherwise exit the process).
void require_device(const char* device) {
  constexpr int kMaxDevices = 128;  // PLplot 5.15 ships about 30
  const char* menu_storage[kMaxDevices] = {};
  const char* name_storage[kMaxDevices] = {};
  const char** menus = menu_storage;
  const char** names = name_storage;
  int n = kMaxDevices;  // in: capacity of the arrays, out: number of devices
  plgDevs(&menus, &names, &n);
  for (int i = 0; i < n; ++i)
    if (names[i] && std::strcmp(names[i], device) == 0) return;
  throw IoError(std::string("PLplot has no ") + device + " device (install the Debian package plplot-driver-cairo)");
}

/// Below this much free space a cut-short plot is reported as a full disk (PLplot gives no errno).
constexpr double kFullDiskBytes = 4.0 * 1024 * 1024;

/// True when path is a whole PNG (ends with its IEND chunk) or PDF (ends with %%EOF).
bool complete_file(const std::string& path, bool pdf) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return false;
  const std::streamoff size = in.tellg();
  constexpr std::streamoff kTail = 32;
  if (size < kTail) return false;
  std::string tail(static_cast<std::size_t>(kTail), '\0');
  in.seekg(size - kTail);
  if (!in.read(tail.data(), kTail)) return false;
  if (pdf) return tail.find("%%EOF") != std::string::npos;
  static const char kIend[] = {'I', 'E', 'N', 'D', '\xae', 'B', '`', '\x82'};
  return tail.compare(tail.size() - 8, 8, std::string(kIend, 8)) == 0;
}

/// A figure in its own PLplot stream writing to AtomicFile's temporary file; finish() ends the
/// stream, checks that PLplot wrote a non-empty file and commits it.
class Figure {
 public:
  Figure(const std::string& path, int width_px, int height_px) : atomic_(path) {
    const auto parent = std::filesystem::path(path).parent_path();
    if (!parent.empty() && !std::filesystem::is_directory(parent))
      throw IoError("cannot write " + path + ": folder " + parent.string() + " does not exist");
    const bool pdf = ends_with(path, ".pdf");
    const char* device = pdf ? "pdfcairo" : "pngcairo";
    require_device(device);
    PLINT stream = 0;
    plmkstrm(&stream);
    plsdev(device);
    plsfnam(atomic_.temp_path().c_str());
    if (pdf)
      plspage(72, 72, static_cast<PLINT>(width_px * kPointsPerPixel), static_cast<PLINT>(height_px * kPointsPerPixel), 0, 0);
    else
      plspage(kDpi, kDpi, width_px, height_px, 0, 0);
    plscolbg(255, 255, 255);  // white background (colour 0)
    plinit();
    plscol0(kInk, 0, 0, 0);   // colour 15 (white by default) is the ink of axes and text
    plcol0(kInk);
    plsxax(6, 0);  // up to 6 digits before PLplot factors out a power of ten ("x10^3")
    plsyax(6, 0);
    pladv(0);
    open_ = true;
  }
  ~Figure() {
    if (open_) plend1();  // abandoned: the AtomicFile removes the partial file
  }
  void finish() {
    plend1();
    open_ = false;
    // PLplot reports no write error: the file must end as its format ends (PNG: the IEND
    // chunk; PDF: %%EOF), else it was cut short (a full disk) and is not committed.
    if (!complete_file(atomic_.temp_path(), ends_with(atomic_.path(), ".pdf"))) {
      std::string cause = "the plotting library wrote an incomplete file";
      struct statvfs fs_info {};
      const std::string folder = std::filesystem::path(atomic_.temp_path()).parent_path().string();
      if (::statvfs(folder.empty() ? "." : folder.c_str(), &fs_info) == 0 &&
          static_cast<double>(fs_info.f_bavail) * fs_info.f_frsize < kFullDiskBytes)
        cause = std::strerror(ENOSPC);
      throw IoError("cannot write " + atomic_.path() + ": PLplot: " + cause + " (" + atomic_.path() + " is unchanged)");
    }
    atomic_.commit();
  }

 private:
  AtomicFile atomic_;
  bool open_ = false;
};

/// Character scale of the figure being drawn: PLplot's cairo devices scale text with the page
/// size, so a page of C x R panels draws at 1 / max(C, R) to keep about the one-panel text size.
double g_char_scale = 1.0;

void set_char_scale(double factor) {
  plschr(0.0, g_char_scale * factor);
  plssym(0.0, g_char_scale * factor);
}

/// A region of the page in normalised device coordinates.
struct Box {
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  /// Viewport at the fractions (fx0..fx1, fy0..fy1) of the box.
  void viewport(double fx0, double fx1, double fy0, double fy1) const {
    plvpor(x0 + fx0 * (x1 - x0), x0 + fx1 * (x1 - x0), y0 + fy0 * (y1 - y0), y0 + fy1 * (y1 - y0));
  }
};

/// A perceptually ordered blue-green-yellow map (viridis-like) on cmap1.
void set_colour_map() {
  PLFLT pos[] = {0.0, 0.25, 0.5, 0.75, 1.0};
  PLFLT r[] = {0.267, 0.231, 0.128, 0.369, 0.993};
  PLFLT g[] = {0.005, 0.322, 0.567, 0.789, 0.906};
  PLFLT b[] = {0.329, 0.546, 0.551, 0.383, 0.144};
  plscmap1n(kColourLevels);
  plscmap1l(1, 5, pos, r, g, b, nullptr);
}

void check_panel(const std::string& path, const Panel& panel) {
  if (const auto* m = std::get_if<MapPanel>(&panel)) {
    if (m->map.size() == 0) throw InvalidArgument("plot " + path + ": map '" + m->title + "' is empty");
  } else if (const auto* l = std::get_if<LinePanel>(&panel)) {
    for (const auto& s : l->series)
      if (s.x.size() != s.y.size())
        throw DimensionMismatch(expected_got("plot " + path + ": series '" + s.label + "' of '" + l->title + "'",
                                             std::to_string(s.x.size()) + " y values (as x)", std::to_string(s.y.size())));
  }
}

void draw_map(const Box& box, const MapPanel& p) {
  const int ny = static_cast<int>(p.map.rows()), nx = static_cast<int>(p.map.cols());
  Eigen::ArrayXXd map = p.map;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (Eigen::Index i = 0; i < map.size(); ++i) {
    double& v = map.data()[i];
    if (p.log_scale) v = v > 0 ? std::log10(v) : std::numeric_limits<double>::quiet_NaN();
    if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
  }
  if (std::isfinite(p.z_min)) lo = p.z_min;
  if (std::isfinite(p.z_max)) hi = p.z_max;
  if (!std::isfinite(lo) || !std::isfinite(hi)) lo = 0, hi = 1;  // nothing to show: a uniform image
  if (hi <= lo) hi = lo + 1;                                     // constant map: give the colour bar a range
  for (Eigen::Index i = 0; i < map.size(); ++i) {
    double& v = map.data()[i];
    v = std::isfinite(v) ? std::clamp(v, lo, hi) : lo;
  }
  const bool pixels = p.x_min == 0 && p.x_max == 0 && p.y_min == 0 && p.y_max == 0;
  const double xa = pixels ? -0.5 : p.x_min, xb = pixels ? nx - 0.5 : p.x_max;
  const double ya = pixels ? -0.5 : p.y_min, yb = pixels ? ny - 0.5 : p.y_max;

  set_colour_map();
  // Square data units: the largest viewport of the aspect inside the left 75 % of the box.
  plvpas(box.x0 + 0.12 * (box.x1 - box.x0), box.x0 + 0.78 * (box.x1 - box.x0), box.y0 + 0.11 * (box.y1 - box.y0),
         box.y0 + 0.90 * (box.y1 - box.y0), (yb - ya) / (xb - xa));
  plwind(xa, xb, ya, yb);
  // PLplot images are indexed [ix][iy] with iy = 0 at the bottom: origin lower-left. plimage
  // draws cell i of an n-cell image over [xmin + i dx, xmin + (i + 1) dx] with dx = (xmax - xmin) /
  // (n - 1), so n cells over [xa, xb] would be stretched by n / (n - 1) and the last one clipped
  // (half a pixel of shift at the centre: a 40-pixel map was drawn 0.5 pixel up and right). One
  // padding column and row (copies of the last ones) give dx = (xb - xa) / nx exactly, and the
  // padding cell falls outside [xa, xb], where the clip range removes it.
  std::vector<PLFLT> storage(static_cast<std::size_t>(nx + 1) * (ny + 1));
  std::vector<PLFLT*> columns(static_cast<std::size_t>(nx + 1));
  for (int ix = 0; ix <= nx; ++ix) {
    columns[ix] = storage.data() + static_cast<std::size_t>(ix) * (ny + 1);
    for (int iy = 0; iy <= ny; ++iy) columns[ix][iy] = map(std::min(iy, ny - 1), std::min(ix, nx - 1));
  }
  plimage(const_cast<const PLFLT* const*>(columns.data()), nx + 1, ny + 1, xa, xb, ya, yb, lo, hi, xa, xb, ya, yb);
  plcol0(kInk);
  plbox("bcnst", 0.0, 0, "bcnstv", 0.0, 0);
  pllab(p.xlabel.c_str(), p.ylabel.c_str(), p.title.c_str());

  // Colour bar right of the image, its unit on top.
  PLFLT bar_w = 0, bar_h = 0;
  const char* axis_opts[] = {"bcvtm"};
  PLFLT ticks[] = {0.0};
  PLINT sub_ticks[] = {0};
  PLINT n_values[] = {2};
  PLFLT range[] = {lo, hi};
  const PLFLT* values[] = {range};
  PLINT label_opts[] = {PL_COLORBAR_LABEL_TOP};
  const std::string label = p.log_scale ? "log#d10#u " + p.colour_label : p.colour_label;
  const char* labels[] = {label.c_str()};
  plcolorbar(&bar_w, &bar_h, PL_COLORBAR_GRADIENT | PL_COLORBAR_SHADE_LABEL,
             PL_POSITION_RIGHT | PL_POSITION_OUTSIDE | PL_POSITION_VIEWPORT, 0.03, 0.0, 0.04, 0.8, 0, kInk, 1, 0.0, 0.0,
             0, 0.0, 1, label_opts, labels, 1, axis_opts, ticks, sub_ticks, n_values, values);
}

/// The legend text of a reference line outside the plotted range (its label carries the value).
std::string off_scale_label(const std::string& label) { return label + " (off scale)"; }

void draw_lines(const Box& box, const LinePanel& p) {
  // Transform to the plotted coordinates and drop what a log axis cannot show.
  const std::size_t ns = p.series.size();
  std::vector<std::vector<PLFLT>> xs(ns), ys(ns);
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
  auto tx = [&](double x) { return p.log_x ? std::log10(x) : x; };
  auto ty = [&](double y) { return p.log_y ? std::log10(y) : y; };
  auto shows_x = [&](double x) { return std::isfinite(x) && (!p.log_x || x > 0); };
  auto shows_y = [&](double y) { return std::isfinite(y) && (!p.log_y || y > 0); };
  for (std::size_t k = 0; k < ns; ++k)
    for (std::size_t i = 0; i < p.series[k].x.size(); ++i) {
      const double x = p.series[k].x[i], y = p.series[k].y[i];
      if (!shows_x(x) || !shows_y(y)) continue;
      xs[k].push_back(tx(x));
      ys[k].push_back(ty(y));
      xlo = std::min(xlo, xs[k].back()), xhi = std::max(xhi, xs[k].back());
      ylo = std::min(ylo, ys[k].back()), yhi = std::max(yhi, ys[k].back());
    }
  if (!std::isfinite(xlo)) xlo = 0, xhi = 1, ylo = 0, yhi = 1;
  // A reference line widens the range when that at most triples it; otherwise it is named off scale.
  std::vector<std::string> ref_labels(p.ref_lines.size());
  std::vector<bool> ref_shown(p.ref_lines.size(), false);
  for (std::size_t k = 0; k < p.ref_lines.size(); ++k) {
    const RefLine& r = p.ref_lines[k];
    ref_labels[k] = r.label;
    if (r.vertical ? !shows_x(r.value) : !shows_y(r.value)) {
      if (!r.label.empty()) ref_labels[k] = off_scale_label(r.label);
      continue;
    }
    const double v = r.vertical ? tx(r.value) : ty(r.value);
    double& lo = r.vertical ? xlo : ylo;
    double& hi = r.vertical ? xhi : yhi;
    const double span = std::max(hi - lo, 1e-300), nlo = std::min(lo, v), nhi = std::max(hi, v);
    if (nhi - nlo <= 3.0 * span || hi <= lo) {
      lo = nlo, hi = nhi;
      ref_shown[k] = true;
    } else if (!r.label.empty()) {
      ref_labels[k] = off_scale_label(r.label);
    }
  }
  if (xhi <= xlo) xlo -= 0.5, xhi += 0.5;
  if (yhi <= ylo) ylo -= 0.5, yhi += 0.5;
  constexpr double kMargin = 0.05;  // 5 % of the range around the data
  const double ym = kMargin * (yhi - ylo);

  // Legend entries: the curves, then one per distinct reference-line label.
  static const PLINT kColours[] = {1, 9, 3, 13, 8, 11, 14, 10};  // red, blue, green, magenta, brown, cyan, salmon, violet
  constexpr int kNColours = sizeof(kColours) / sizeof(kColours[0]);
  constexpr PLINT kRefColour = 7;  // grey
  std::vector<PLINT> opts, colours, styles, symbol_colours, symbol_numbers;
  std::vector<PLFLT> widths, symbol_scales;
  std::vector<const char*> texts, symbols;
  for (std::size_t k = 0; k < ns; ++k) {
    if (p.series[k].label.empty()) continue;
    opts.push_back(PL_LEGEND_LINE | (p.series[k].markers ? PL_LEGEND_SYMBOL : 0));
    colours.push_back(kColours[k % kNColours]);
    styles.push_back(1);
    widths.push_back(2.0);
    texts.push_back(p.series[k].label.c_str());
  }
  for (std::size_t k = 0; k < p.ref_lines.size(); ++k) {
    if (ref_labels[k].empty()) continue;
    bool seen = false;
    for (std::size_t j = 0; j < k; ++j) seen = seen || ref_labels[j] == ref_labels[k];
    if (seen) continue;
    opts.push_back(PL_LEGEND_LINE);
    colours.push_back(kRefColour);
    styles.push_back(2);
    widths.push_back(1.5);
    texts.push_back(ref_labels[k].c_str());
  }
  symbol_colours = colours;
  symbol_numbers.assign(texts.size(), 1);
  symbol_scales.assign(texts.size(), g_char_scale);
  symbols.assign(texts.size(), "#(728)");  // a star

  box.viewport(0.11, texts.empty() ? 0.96 : 0.63, 0.12, 0.90);
  plwind(xlo, xhi, ylo - ym, yhi + ym);
  plcol0(kInk);
  plbox(p.log_x ? "bcnstl" : "bcnst", 0.0, 0, p.log_y ? "bcnstvl" : "bcnstv", 0.0, 0);
  pllab(p.xlabel.c_str(), p.ylabel.c_str(), p.title.c_str());
  for (std::size_t k = 0; k < ns; ++k) {
    plcol0(kColours[k % kNColours]);
    plwidth(2.0);
    if (xs[k].size() > 1) plline(static_cast<PLINT>(xs[k].size()), xs[k].data(), ys[k].data());
    if (p.series[k].markers || xs[k].size() == 1)
      plstring(static_cast<PLINT>(xs[k].size()), xs[k].data(), ys[k].data(), "#(728)");
  }
  plcol0(kRefColour);
  plwidth(1.5);
  pllsty(2);
  for (std::size_t k = 0; k < p.ref_lines.size(); ++k) {
    if (!ref_shown[k]) continue;
    const RefLine& r = p.ref_lines[k];
    PLFLT lx[2], ly[2];
    if (r.vertical) lx[0] = lx[1] = tx(r.value), ly[0] = ylo - ym, ly[1] = yhi + ym;
    else ly[0] = ly[1] = ty(r.value), lx[0] = xlo, lx[1] = xhi;
    plline(2, lx, ly);
  }
  pllsty(1);
  plwidth(1.0);
  plcol0(kInk);
  if (!texts.empty()) {
    std::vector<PLINT> text_colours(texts.size(), kInk);
    PLFLT lw = 0, lh = 0;
    pllegend(&lw, &lh, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX,
             PL_POSITION_RIGHT | PL_POSITION_OUTSIDE | PL_POSITION_VIEWPORT, 0.02, 0.0, 0.06, 0, kInk,
             1, 0, 0, static_cast<PLINT>(texts.size()), opts.data(), 0.8, 0.75 * g_char_scale, 2.0, 0.0, text_colours.data(),
             texts.data(), nullptr, nullptr, nullptr, nullptr, colours.data(), styles.data(), widths.data(),
             symbol_colours.data(), symbol_scales.data(), symbol_numbers.data(), symbols.data());
  }
}

void draw_text(const Box& box, const TextPanel& p) {
  box.viewport(0.03, 0.97, 0.03, 0.92);
  plwind(0, 1, 0, 1);
  plcol0(kInk);
  plmtex("t", 1.5, 0.5, 0.5, p.title.c_str());
  if (p.lines.empty()) return;
  // Character height so that the lines fit the viewport (1.5 line heights per line) and the
  // longest line fits its width (a monospaced character is about 0.65 of its height wide).
  PLFLT def_mm = 0, ht_mm = 0, x0 = 0, x1 = 0, y0 = 0, y1 = 0;
  plgchr(&def_mm, &ht_mm);
  plgspa(&x0, &x1, &y0, &y1);  // subpage (the page) in mm
  std::size_t longest = 1;
  for (const auto& l : p.lines) longest = std::max(longest, l.size());
  const double width_mm = (x1 - x0) * (box.x1 - box.x0) * 0.94, height_mm = (y1 - y0) * (box.y1 - box.y0) * 0.89;
  const double ht = std::min({ht_mm, height_mm / (1.5 * static_cast<double>(p.lines.size())),
                              width_mm / (0.65 * static_cast<double>(longest))});
  set_char_scale(ht / std::max(ht_mm, 1e-9));  // ht_mm: the height at the figure's scale
  plsfont(PL_FCI_MONO, -1, -1);
  for (std::size_t i = 0; i < p.lines.size(); ++i) {
    const double y = 1.0 - (static_cast<double>(i) + 1.0) / (static_cast<double>(p.lines.size()) + 0.5);
    plptex(0.0, y, 1.0, 0.0, 0.0, p.lines[i].c_str());
  }
  plsfont(PL_FCI_SANS, -1, -1);
  set_char_scale(1.0);
}

void draw(const Box& box, const Panel& panel) {
  if (const auto* m = std::get_if<MapPanel>(&panel)) draw_map(box, *m);
  else if (const auto* l = std::get_if<LinePanel>(&panel)) draw_lines(box, *l);
  else draw_text(box, std::get<TextPanel>(panel));
  plcol0(kInk);
}

}  // namespace

void write_plot(const std::string& path, const Panel& panel) {
  check_panel(path, panel);
  std::lock_guard<std::mutex> lock(plplot_mutex());
  Figure fig(path, kWidthPx, kHeightPx);
  g_char_scale = 1.0;
  set_char_scale(1.0);
  draw(Box{}, panel);
  fig.finish();
}

void write_page(const std::string& path, const std::vector<Panel>& panels, int columns, int rows,
                const std::string& title) {
  if (panels.empty() || columns < 1 || rows < 1 || static_cast<long>(panels.size()) > static_cast<long>(columns) * rows)
    throw InvalidArgument("write_page " + path + ": " + std::to_string(panels.size()) + " panels on a grid of " +
                          std::to_string(columns) + " x " + std::to_string(rows) + " (at least one, at most the grid)");
  for (const auto& p : panels) check_panel(path, p);
  std::lock_guard<std::mutex> lock(plplot_mutex());
  Figure fig(path, columns * kWidthPx, rows * kHeightPx);
  const double kTitleBand = 0.12 / rows;  // top of the page kept for the title
  g_char_scale = 1.0 / std::max(rows, columns);
  plvpor(0, 1, 1 - kTitleBand, 1);
  plwind(0, 1, 0, 1);
  set_char_scale(1.6);
  plptex(0.5, 0.4, 1.0, 0.0, 0.5, title.c_str());
  set_char_scale(1.0);
  const double w = 1.0 / columns, h = (1.0 - kTitleBand) / rows;
  for (std::size_t k = 0; k < panels.size(); ++k) {
    const int c = static_cast<int>(k) % columns, r = static_cast<int>(k) / columns;
    const Box box{c * w, (c + 1) * w, 1.0 - kTitleBand - (r + 1) * h, 1.0 - kTitleBand - r * h};
    draw(box, panels[k]);
  }
  fig.finish();
}

void write_png_map(const std::string& path, const Eigen::ArrayXXd& map, const std::string& title, bool log_scale) {
  if (map.size() == 0) throw InvalidArgument("write_png_map " + path + ": empty map");
  MapPanel p;
  p.map = map;
  p.title = title;
  p.log_scale = log_scale;
  write_plot(path, p);
}

void write_png_lines(const std::string& path, const std::vector<PlotSeries>& series, const std::string& title,
                     const std::string& xlabel, const std::string& ylabel, bool log_x, bool log_y) {
  LinePanel p;
  p.series = series;
  p.title = title;
  p.xlabel = xlabel;
  p.ylabel = ylabel;
  p.log_x = log_x;
  p.log_y = log_y;
  write_plot(path, p);
}

}  // namespace srtc::io
