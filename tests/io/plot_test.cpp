#include "srtc/io/plot.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "srtc/core/error.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;

bool is_png(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char sig[8] = {};
  in.read(sig, 8);
  return in && std::string(sig, 8) == std::string("\x89PNG\r\n\x1a\n", 8);
}

TEST(Plot, MapAndLinesArePngFiles) {
  TempDir dir;
  // A disc off-centre towards +x, +y: in the PNG it must appear upper right (origin lower-left).
  Eigen::ArrayXXd map(64, 64);
  for (int iy = 0; iy < 64; ++iy)
    for (int ix = 0; ix < 64; ++ix) map(iy, ix) = std::hypot(ix - 44.0, iy - 44.0) < 10 ? 1.0 : 0.1 * ix / 64.0;
  write_png_map(dir.file("map.png"), map, "disc at +x +y", false);
  write_png_map(dir.file("log.png"), map + 1e-6, "log", true);
  std::vector<PlotSeries> s = {{"a", {1, 10, 100}, {1, 0.1, 0.01}}, {"b", {1, 10, 100}, {2, 0.5, 0.0}}};
  write_png_lines(dir.file("lines.png"), s, "decay", "mode", "variance", true, true);
  for (const char* f : {"map.png", "log.png", "lines.png"}) {
    EXPECT_TRUE(is_png(dir.file(f))) << f;
    EXPECT_GT(std::filesystem::file_size(dir.file(f)), 1000u) << f;
  }
  EXPECT_EQ(dir.count(), 3) << "no temporary files left";
}

bool is_pdf(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char sig[5] = {};
  in.read(sig, 5);
  return in && std::string(sig, 5) == "%PDF-";
}

MapPanel disc_panel() {
  MapPanel m;
  m.map = Eigen::ArrayXXd::Zero(40, 40);
  for (int iy = 0; iy < 40; ++iy)
    for (int ix = 0; ix < 40; ++ix) m.map(iy, ix) = std::hypot(ix - 19.5, iy - 19.5) < 18 ? 10.0 + ix : 0.0;
  m.title = "rms map";
  m.xlabel = "x [m]";
  m.ylabel = "y [m]";
  m.colour_label = "nm";
  m.x_min = m.y_min = -20.0;
  m.x_max = m.y_max = 20.0;
  return m;
}

LinePanel curve_panel() {
  LinePanel l;
  l.series = {{"a", {0.0, 0.001, 0.002}, {1.0, -2.0, 3.0}}, {"b", {0.0, 0.002}, {0.5, 0.5}, true}};
  l.ref_lines = {{2.5, "gate"}, {-2.5, "gate"}, {1e6, "far away"}, {0.001, "vertical", true}};
  l.title = "curves";
  l.xlabel = "time [s]";
  l.ylabel = "piston [nm]";
  return l;
}

TEST(Plot, PanelsAndPagesArePngOrPdf) {
  TempDir dir;
  write_plot(dir.file("map.png"), disc_panel());
  MapPanel log = disc_panel();
  log.log_scale = true;
  log.z_min = 0.5;  // clamps the colour range
  write_plot(dir.file("log.png"), log);
  write_plot(dir.file("lines.png"), curve_panel());
  LinePanel loglog = curve_panel();
  loglog.log_x = loglog.log_y = true;  // drops the non-positive points and the negative gate
  write_plot(dir.file("loglog.png"), loglog);
  write_plot(dir.file("text.png"), TextPanel{"numbers", {"strehl 0.9", "tt 1.1 mas"}});
  const std::vector<Panel> page = {TextPanel{"KPP", {"a 1", "b 2"}}, disc_panel(), curve_panel()};
  write_page(dir.file("page.png"), page, 2, 2, "a page");
  write_page(dir.file("page.pdf"), page, 2, 2, "a page");
  for (const char* f : {"map.png", "log.png", "lines.png", "loglog.png", "text.png", "page.png"}) {
    EXPECT_TRUE(is_png(dir.file(f))) << f;
    EXPECT_GT(std::filesystem::file_size(dir.file(f)), 1000u) << f;
  }
  EXPECT_TRUE(is_pdf(dir.file("page.pdf")));
  EXPECT_GT(std::filesystem::file_size(dir.file("page.pdf")), 1000u);
  // The 2 x 2 page is twice the one-panel size in each direction: its PNG holds more.
  EXPECT_GT(std::filesystem::file_size(dir.file("page.png")), std::filesystem::file_size(dir.file("text.png")));
  EXPECT_EQ(dir.count(), 7) << "no temporary files left";
}

TEST(Plot, PageErrorsWriteNothing) {
  TempDir dir;
  const std::vector<Panel> five = {disc_panel(), disc_panel(), disc_panel(), disc_panel(), disc_panel()};
  EXPECT_THROW(write_page(dir.file("p.png"), five, 2, 2, "t"), InvalidArgument);
  EXPECT_THROW(write_page(dir.file("p.png"), {}, 2, 2, "t"), InvalidArgument);
  EXPECT_THROW(write_page(dir.file("p.png"), {disc_panel()}, 0, 1, "t"), InvalidArgument);
  MapPanel empty;
  EXPECT_THROW(write_page(dir.file("p.png"), {disc_panel(), empty}, 2, 1, "t"), InvalidArgument);
  LinePanel bad;
  bad.series = {{"bad", {1, 2, 3}, {1}}};
  EXPECT_THROW(write_page(dir.file("p.pdf"), {bad}, 1, 1, "t"), DimensionMismatch);
  EXPECT_THROW(write_plot(dir.file("none/p.pdf"), disc_panel()), IoError);
  EXPECT_EQ(dir.count(), 0);
}

TEST(Plot, Errors) {
  TempDir dir;
  EXPECT_THROW(write_png_map(dir.file("none/x.png"), Eigen::ArrayXXd::Ones(2, 2), "t"), IoError);
  EXPECT_THROW(write_png_map(dir.file("e.png"), Eigen::ArrayXXd(0, 0), "t"), InvalidArgument);
  EXPECT_THROW(write_png_lines(dir.file("l.png"), {{"bad", {1, 2}, {1}}}, "t", "x", "y"), DimensionMismatch);
  EXPECT_EQ(dir.count(), 0);
}

}  // namespace
}  // namespace srtc::io
