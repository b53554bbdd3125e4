#pragma once
// PNG figures for reports (PLplot's pngcairo device stays in src/io/plot.cpp). Writes are
// atomic ("<path>.tmp.<pid>" renamed when the figure is complete). IoError when the pngcairo
// device is missing (Debian package plplot-driver-cairo) or the file cannot be written.
// Not thread-safe with other PLplot users (calls are serialised by a mutex inside).
#include <Eigen/Core>
#include <string>
#include <vector>

namespace srtc::io {

/// One curve of a line plot.
struct PlotSeries {
  std::string label;      ///< Legend text (empty: no legend entry).
  std::vector<double> x;
  std::vector<double> y;  ///< Same length as x.
};

/// Map map(iy, ix) as a false-colour image, origin lower-left (row 0 at the bottom, x to the
/// right, as in the pupil frame), with a colour bar. log_scale shows log10 of the positive values.
void write_png_map(const std::string& path, const Eigen::ArrayXXd& map, const std::string& title, bool log_scale = false);

/// Line plot of one or more series with a legend; log_x / log_y use decades (non-positive
/// values are left out on a log axis).
void write_png_lines(const std::string& path, const std::vector<PlotSeries>& series, const std::string& title,
                     const std::string& xlabel, const std::string& ylabel, bool log_x = false, bool log_y = false);

}  // namespace srtc::io
