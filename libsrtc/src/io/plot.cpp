// PNG figures with PLplot's pngcairo device.
#include "srtc/io/plot.hpp"

#include <plplot.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <mutex>

#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"

namespace srtc::io {
namespace {

constexpr int kWidthPx = 800;   // figure size in pixels
constexpr int kHeightPx = 640;
constexpr int kDpi = 96;        // screen resolution: fonts at their nominal size
constexpr int kColourLevels = 256;

std::mutex& plplot_mutex() {
  static std::mutex m;
  return m;
}

/// IoError unless PLplot has the pngcairo device (it would otherwise exit the process).
void require_pngcairo() {
  static bool checked = false;
  if (checked) return;
  constexpr int kMaxDevices = 128;  // PLplot 5.15 ships about 30
  const char* menu_storage[kMaxDevices] = {};
  const char* name_storage[kMaxDevices] = {};
  const char** menus = menu_storage;
  const char** names = name_storage;
  int n = kMaxDevices;  // in: capacity of the arrays, out: number of devices
  plgDevs(&menus, &names, &n);
  bool found = false;
  for (int i = 0; i < n; ++i)
    if (names[i] && std::strcmp(names[i], "pngcairo") == 0) found = true;
  if (!found) throw IoError("PLplot has no pngcairo device (install the Debian package plplot-driver-cairo)");
  checked = true;
}

/// Begins a figure in its own PLplot stream writing to temp; end() finishes and renames.
class Figure {
 public:
  explicit Figure(const std::string& path) : atomic_(path) {
    const auto parent = std::filesystem::path(path).parent_path();
    if (!parent.empty() && !std::filesystem::is_directory(parent))
      throw IoError("cannot write " + path + ": folder " + parent.string() + " does not exist");
    require_pngcairo();
    PLINT stream = 0;
    plmkstrm(&stream);
    plsdev("pngcairo");
    plsfnam(atomic_.temp_path().c_str());
    plspage(kDpi, kDpi, kWidthPx, kHeightPx, 0, 0);
    plscolbg(255, 255, 255);  // white background (colour 0)
    plinit();
    plscol0(15, 0, 0, 0);     // colour 15 (white by default) is the ink of axes and text
    plcol0(15);
    open_ = true;
  }
  ~Figure() {
    if (open_) plend1();  // abandoned: the AtomicFile removes the partial PNG
  }
  void finish() {
    plend1();
    open_ = false;
    if (!std::filesystem::exists(atomic_.temp_path()) || std::filesystem::file_size(atomic_.temp_path()) == 0)
      throw IoError("PLplot did not write " + atomic_.temp_path());
    atomic_.commit();
  }

 private:
  AtomicFile atomic_;
  bool open_ = false;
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

}  // namespace

void write_png_map(const std::string& path, const Eigen::ArrayXXd& map_in, const std::string& title, bool log_scale) {
  if (map_in.size() == 0) throw InvalidArgument("write_png_map " + path + ": empty map");
  std::lock_guard<std::mutex> lock(plplot_mutex());
  const int ny = static_cast<int>(map_in.rows()), nx = static_cast<int>(map_in.cols());
  Eigen::ArrayXXd map = map_in;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (Eigen::Index i = 0; i < map.size(); ++i) {
    double& v = map.data()[i];
    if (log_scale) v = v > 0 ? std::log10(v) : std::numeric_limits<double>::quiet_NaN();
    if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
  }
  if (!std::isfinite(lo)) lo = 0, hi = 1;  // nothing to show: a uniform image
  if (hi <= lo) hi = lo + 1;               // constant map: give the colour bar a range
  for (Eigen::Index i = 0; i < map.size(); ++i)
    if (!std::isfinite(map.data()[i])) map.data()[i] = lo;

  Figure fig(path);
  set_colour_map();
  pladv(0);
  plvpor(0.11, 0.80, 0.10, 0.90);
  plwind(-0.5, nx - 0.5, -0.5, ny - 0.5);
  plcol0(15);
  // PLplot images are indexed [ix][iy] with iy = 0 at the bottom: origin lower-left.
  std::vector<PLFLT> storage(static_cast<std::size_t>(nx) * ny);
  std::vector<PLFLT*> columns(static_cast<std::size_t>(nx));
  for (int ix = 0; ix < nx; ++ix) {
    columns[ix] = storage.data() + static_cast<std::size_t>(ix) * ny;
    for (int iy = 0; iy < ny; ++iy) columns[ix][iy] = map(iy, ix);
  }
  plimage(const_cast<const PLFLT* const*>(columns.data()), nx, ny, -0.5, nx - 0.5, -0.5, ny - 0.5, lo, hi, -0.5,
          nx - 0.5, -0.5, ny - 0.5);
  plcol0(15);
  plbox("bcnst", 0.0, 0, "bcnstv", 0.0, 0);
  pllab("x [pixel]", "y [pixel]", title.c_str());

  // Colour bar on the right of the image.
  PLFLT bar_w = 0, bar_h = 0;
  const char* axis_opts[] = {"bcvtm"};
  PLFLT ticks[] = {0.0};
  PLINT sub_ticks[] = {0};
  PLINT n_values[] = {2};
  PLFLT range[] = {lo, hi};
  const PLFLT* values[] = {range};
  PLINT label_opts[] = {PL_COLORBAR_LABEL_BOTTOM};
  const char* labels[] = {log_scale ? "log10" : ""};
  plcolorbar(&bar_w, &bar_h, PL_COLORBAR_GRADIENT | PL_COLORBAR_SHADE_LABEL, PL_POSITION_RIGHT | PL_POSITION_OUTSIDE | PL_POSITION_VIEWPORT,
             0.03, 0.0, 0.04, 0.8, 0, 15, 1, 0.0, 0.0, 0, 0.0, 1, label_opts, labels, 1, axis_opts, ticks, sub_ticks,
             n_values, values);
  fig.finish();
}

void write_png_lines(const std::string& path, const std::vector<PlotSeries>& series, const std::string& title,
                     const std::string& xlabel, const std::string& ylabel, bool log_x, bool log_y) {
  for (const auto& s : series)
    if (s.x.size() != s.y.size())
      throw DimensionMismatch(expected_got("write_png_lines " + path + ": series '" + s.label + "'",
                                           std::to_string(s.x.size()) + " y values", std::to_string(s.y.size())));
  std::lock_guard<std::mutex> lock(plplot_mutex());
  // Transform to the plotted coordinates and drop what a log axis cannot show.
  std::vector<std::vector<PLFLT>> xs(series.size()), ys(series.size());
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
  for (std::size_t k = 0; k < series.size(); ++k) {
    for (std::size_t i = 0; i < series[k].x.size(); ++i) {
      double x = series[k].x[i], y = series[k].y[i];
      if ((log_x && !(x > 0)) || (log_y && !(y > 0)) || !std::isfinite(x) || !std::isfinite(y)) continue;
      if (log_x) x = std::log10(x);
      if (log_y) y = std::log10(y);
      xs[k].push_back(x);
      ys[k].push_back(y);
      xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y), yhi = std::max(yhi, y);
    }
  }
  if (!std::isfinite(xlo)) xlo = 0, xhi = 1, ylo = 0, yhi = 1;
  if (xhi <= xlo) xlo -= 0.5, xhi += 0.5;
  if (yhi <= ylo) ylo -= 0.5, yhi += 0.5;
  constexpr double kMargin = 0.05;  // 5 % of the range around the data
  const double ym = kMargin * (yhi - ylo);

  Figure fig(path);
  pladv(0);
  plvpor(0.12, 0.95, 0.12, 0.90);
  plwind(xlo, xhi, ylo - ym, yhi + ym);
  plcol0(15);
  plbox(log_x ? "bcnstl" : "bcnst", 0.0, 0, log_y ? "bcnstvl" : "bcnstv", 0.0, 0);
  pllab(xlabel.c_str(), ylabel.c_str(), title.c_str());
  // cmap0 colours that read well on white: red, blue, green, magenta, brown, cyan, salmon, violet.
  static const PLINT kColours[] = {1, 9, 3, 13, 8, 11, 14, 10};
  constexpr int kNColours = sizeof(kColours) / sizeof(kColours[0]);
  std::vector<PLINT> opts, colours, styles;
  std::vector<PLFLT> widths;
  std::vector<const char*> texts;
  for (std::size_t k = 0; k < series.size(); ++k) {
    const PLINT colour = kColours[k % kNColours];
    plcol0(colour);
    plwidth(2.0);
    if (xs[k].size() > 1) plline(static_cast<PLINT>(xs[k].size()), xs[k].data(), ys[k].data());
    if (xs[k].size() == 1) plpoin(1, xs[k].data(), ys[k].data(), 17);  // a single point: a dot
    if (series[k].label.empty()) continue;
    opts.push_back(PL_LEGEND_LINE);
    colours.push_back(colour);
    styles.push_back(1);
    widths.push_back(2.0);
    texts.push_back(series[k].label.c_str());
  }
  plwidth(1.0);
  if (!texts.empty()) {
    std::vector<PLINT> text_colours(texts.size(), 15);
    PLFLT lw = 0, lh = 0;
    pllegend(&lw, &lh, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX, PL_POSITION_TOP | PL_POSITION_RIGHT | PL_POSITION_INSIDE,
             0.02, 0.02, 0.08, 0, 15, 1, 0, 0, static_cast<PLINT>(texts.size()), opts.data(), 1.0, 0.8, 2.0, 1.0,
             text_colours.data(), texts.data(), nullptr, nullptr, nullptr, nullptr, colours.data(), styles.data(),
             widths.data(), nullptr, nullptr, nullptr, nullptr);
  }
  fig.finish();
}

}  // namespace srtc::io
