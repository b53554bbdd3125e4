#include "srtc/io/plot.hpp"

#include <gtest/gtest.h>

#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <vector>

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

// The pixels of an 8-bit RGB or RGBA PNG (what pngcairo writes), row by row, RGBA each; empty
// when the file is not such a PNG. Enough of the format to look at what a map panel draws.
struct Png {
  int width = 0, height = 0;
  std::vector<std::uint32_t> rgba;
};
Png decode_png(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  const std::vector<unsigned char> f((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  Png png;
  if (f.size() < 8) return png;
  const auto be32 = [&](std::size_t i) {
    return (std::uint32_t(f[i]) << 24) | (std::uint32_t(f[i + 1]) << 16) | (std::uint32_t(f[i + 2]) << 8) | f[i + 3];
  };
  std::vector<unsigned char> idat;
  int channels = 0;
  for (std::size_t i = 8; i + 8 <= f.size();) {
    const std::size_t n = be32(i);
    const std::string type(f.begin() + std::ptrdiff_t(i + 4), f.begin() + std::ptrdiff_t(i + 8));
    if (i + 12 + n > f.size()) return {};
    if (type == "IHDR") {
      png.width = int(be32(i + 8));
      png.height = int(be32(i + 12));
      if (f[i + 16] != 8 || f[i + 20] != 0) return {};  // 8 bits, no interlace
      channels = f[i + 17] == 6 ? 4 : f[i + 17] == 2 ? 3 : 0;
    } else if (type == "IDAT") {
      idat.insert(idat.end(), f.begin() + std::ptrdiff_t(i + 8), f.begin() + std::ptrdiff_t(i + 8 + n));
    }
    i += 12 + n;
  }
  if (channels == 0 || png.width <= 0 || png.height <= 0) return {};
  const std::size_t stride = std::size_t(png.width) * channels;
  std::vector<unsigned char> raw((stride + 1) * png.height);
  uLongf raw_size = raw.size();
  if (uncompress(raw.data(), &raw_size, idat.data(), idat.size()) != Z_OK || raw_size != raw.size()) return {};
  std::vector<unsigned char> prev(stride, 0), cur(stride);
  png.rgba.resize(std::size_t(png.width) * png.height);
  for (int y = 0; y < png.height; ++y) {
    const unsigned char* r = raw.data() + y * (stride + 1);
    for (std::size_t x = 0; x < stride; ++x) {
      const int a = x >= std::size_t(channels) ? cur[x - channels] : 0, b = prev[x],
                c = x >= std::size_t(channels) ? prev[x - channels] : 0;
      int p = r[1 + x];
      switch (r[0]) {
        case 1: p += a; break;
        case 2: p += b; break;
        case 3: p += (a + b) / 2; break;
        case 4: {
          const int q = a + b - c, pa = std::abs(q - a), pb = std::abs(q - b), pc = std::abs(q - c);
          p += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
          break;
        }
        default: break;
      }
      cur[x] = static_cast<unsigned char>(p);
    }
    for (int x = 0; x < png.width; ++x) {
      std::uint32_t v = 0;
      for (int k = 0; k < channels; ++k) v = (v << 8) | cur[std::size_t(x) * channels + k];
      png.rgba[std::size_t(y) * png.width + x] = v;
    }
    prev = cur;
  }
  return png;
}
int differing_pixels(const Png& a, const Png& b) {
  if (a.rgba.size() != b.rgba.size()) return -1;
  int n = 0;
  for (std::size_t i = 0; i < a.rgba.size(); ++i) n += a.rgba[i] != b.rgba[i];
  return n;
}

// Every pixel of a map covers its own square of the axes: the first and the last column (and row)
// of an 8 x 8 map are drawn with the same area. (PLplot's plimage stretches n cells over n - 1
// steps: the first column was drawn 8/7 wide and the last one not at all, a shift of half a pixel.)
TEST(Plot, EveryMapPixelIsDrawnWithTheSameArea) {
  TempDir dir;
  const auto render = [&](const std::string& name, const std::vector<std::pair<int, int>>& lit) {
    MapPanel p;
    p.map = Eigen::ArrayXXd::Zero(8, 8);
    for (const auto& [iy, ix] : lit) p.map(iy, ix) = 1.0;
    p.z_min = 0;
    p.z_max = 1;
    p.x_min = -4;
    p.x_max = 4;
    p.y_min = -4;
    p.y_max = 4;
    write_plot(dir.file(name), p);
    const Png png = decode_png(dir.file(name));
    EXPECT_GT(png.width, 0) << name << " is not an 8-bit PNG";
    return png;
  };
  // Every map holds a lit centre pixel, so that all have the same colour range and bar.
  const Png none = render("none.png", {{4, 4}});
  const Png first = render("first.png", {{4, 4}, {3, 0}});
  const Png both = render("both.png", {{4, 4}, {3, 0}, {3, 7}});
  const Png bottom = render("bottom.png", {{4, 4}, {0, 3}});
  const Png vertical = render("vertical.png", {{4, 4}, {0, 3}, {7, 3}});
  const int a_first = differing_pixels(none, first), a_last = differing_pixels(first, both);
  const int a_bottom = differing_pixels(none, bottom), a_top = differing_pixels(bottom, vertical);
  ASSERT_GT(a_first, 100) << "a lit pixel must show";
  EXPECT_NEAR(a_last, a_first, 0.05 * a_first) << "first column " << a_first << " px, last " << a_last;
  EXPECT_NEAR(a_top, a_bottom, 0.05 * a_bottom) << "bottom row " << a_bottom << " px, top " << a_top;
  EXPECT_NEAR(a_bottom, a_first, 0.05 * a_first) << "square pixels";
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
