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

TEST(Plot, Errors) {
  TempDir dir;
  EXPECT_THROW(write_png_map(dir.file("none/x.png"), Eigen::ArrayXXd::Ones(2, 2), "t"), IoError);
  EXPECT_THROW(write_png_map(dir.file("e.png"), Eigen::ArrayXXd(0, 0), "t"), InvalidArgument);
  EXPECT_THROW(write_png_lines(dir.file("l.png"), {{"bad", {1, 2}, {1}}}, "t", "x", "y"), DimensionMismatch);
  EXPECT_EQ(dir.count(), 0);
}

}  // namespace
}  // namespace srtc::io
