#pragma once
// Figures for reports (PLplot's cairo devices stay in src/io/plot.cpp): PNG (pngcairo) or, for a
// path ending in ".pdf", PDF (pdfcairo). Writes are atomic: PLplot writes AtomicFile's temporary
// file in the target folder, which must be non-empty when the figure is finished, and is then
// committed onto the path. IoError when the device is missing (Debian package
// plplot-driver-cairo), the folder does not exist or PLplot wrote nothing.
// Not thread-safe with other PLplot users (calls are serialised by a mutex inside).
//
// Labels and titles go through PLplot's text escapes: "#gl" is lambda, "#gs" sigma, "#u"/"#d"
// super/subscript; a literal '#' is "##".
#include <Eigen/Core>
#include <limits>
#include <string>
#include <variant>
#include <vector>

namespace srtc::io {

/// One curve of a line plot.
struct PlotSeries {
  std::string label;      ///< Legend text (empty: no legend entry).
  std::vector<double> x;
  std::vector<double> y;  ///< Same length as x.
  bool markers = false;   ///< Also draw a marker at every point (sparse data: Zernike, fragments).
};

/// A dashed reference line across a line plot (a threshold, the control radius), in the legend.
struct RefLine {
  double value = 0;       ///< y of a horizontal line, x of a vertical one (plot units, not log10).
  std::string label;      ///< Legend text (empty: no entry; lines with the same label share one).
  bool vertical = false;
};

/// A false-colour map map(iy, ix), origin lower-left (row 0 at the bottom, x to the right, as in
/// the pupil frame), with a colour bar carrying colour_label (the unit).
struct MapPanel {
  Eigen::ArrayXXd map;
  std::string title, xlabel = "x [pixel]", ylabel = "y [pixel]", colour_label;
  /// Coordinates of the outer edges of the first and last pixels; all 0: pixel indices.
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0;
  bool log_scale = false;  ///< Show log10 of the positive values (others at the bottom of the scale).
  /// Colour range (after log10 when log_scale); NaN: the data's minimum / maximum.
  double z_min = std::numeric_limits<double>::quiet_NaN(), z_max = std::numeric_limits<double>::quiet_NaN();
};

/// Line plot: curves and reference lines, legend outside the axes (right).
struct LinePanel {
  std::vector<PlotSeries> series;
  std::vector<RefLine> ref_lines;
  std::string title, xlabel, ylabel;
  bool log_x = false, log_y = false;  ///< Decades; non-positive values are left out on a log axis.
};

/// Lines of text (a table of figures), monospaced.
struct TextPanel {
  std::string title;
  std::vector<std::string> lines;
};

using Panel = std::variant<MapPanel, LinePanel, TextPanel>;

/// One figure with one panel. Throws InvalidArgument for an empty map, DimensionMismatch for a
/// series whose x and y differ in length, IoError as above.
void write_plot(const std::string& path, const Panel& panel);

/// A page of panels on a grid of `columns` x `rows` (filled row by row), with a title. Throws
/// InvalidArgument when the panels do not fit the grid (or there are none), and as write_plot.
void write_page(const std::string& path, const std::vector<Panel>& panels, int columns, int rows,
                const std::string& title);

/// Map with pixel axes and a colour bar (log_scale: log10 of the positive values).
void write_png_map(const std::string& path, const Eigen::ArrayXXd& map, const std::string& title, bool log_scale = false);

/// Line plot of one or more series with a legend; log_x / log_y use decades (non-positive
/// values are left out on a log axis).
void write_png_lines(const std::string& path, const std::vector<PlotSeries>& series, const std::string& title,
                     const std::string& xlabel, const std::string& ylabel, bool log_x = false, bool log_y = false);

}  // namespace srtc::io
