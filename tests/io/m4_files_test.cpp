#include "srtc/io/m4_files.hpp"

#include <gtest/gtest.h>

#include "srtc/core/error.hpp"
#include "srtc/io/fits.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;

TEST(M4Files, PositionsWithUnits) {
  TempDir dir;
  Eigen::MatrixXd p(3, 2);
  p << 1, 2, 3, 4, 5, 6;
  write_fits_image(dir.file("p.fits"), p);
  EXPECT_EQ(Eigen::MatrixXd(read_m4_positions(dir.file("p.fits"))), p);
  write_fits_image(dir.file("mm.fits"), (1000 * p).eval(), FitsHeader{}.set("BUNIT", "mm"));
  EXPECT_TRUE(read_m4_positions(dir.file("mm.fits")).isApprox(p, 1e-15));
  write_fits_image(dir.file("t.fits"), Eigen::MatrixXd(p.transpose()));
  EXPECT_THROW(read_m4_positions(dir.file("t.fits")), IoError);  // 2 x 3: transposed
  write_fits_image(dir.file("u.fits"), p, FitsHeader{}.set("BUNIT", "inch"));
  EXPECT_THROW(read_m4_positions(dir.file("u.fits")), IoError);
}

TEST(M4Files, InfluenceCubeOrigin) {
  TempDir dir;
  const std::vector<Eigen::ArrayXXd> frames(2, Eigen::ArrayXXd::Zero(5, 7));
  write_fits_cube(dir.file("x0.fits"), frames, FitsHeader{}.set("PIXSIZE", 0.1).set("X0", -0.3).set("Y0", -0.2));
  const auto a = read_m4_influence(dir.file("x0.fits"));
  EXPECT_EQ(a.pixel_m, 0.1);
  EXPECT_EQ(a.origin_m, Eigen::Vector2d(-0.3, -0.2));
  EXPECT_EQ(a.maps.size(), 2u);
  // XCENTER/YCENTER: 1-based pixel of the centre; pixel 1 lies (1 - XCENTER) pixels from it.
  write_fits_cube(dir.file("xc.fits"), frames, FitsHeader{}.set("PIXSIZE", 0.1).set("XCENTER", 4.0).set("YCENTER", 3.0));
  const auto b = read_m4_influence(dir.file("xc.fits"));
  EXPECT_NEAR(b.origin_m.x(), -0.3, 1e-15);
  EXPECT_NEAR(b.origin_m.y(), -0.2, 1e-15);
  // Neither: the frame centre, the same numbers for this 7 x 5 frame.
  write_fits_cube(dir.file("c.fits"), frames, FitsHeader{}.set("PIXSIZE", 0.1));
  EXPECT_TRUE(read_m4_influence(dir.file("c.fits")).origin_m.isApprox(b.origin_m, 1e-15));
  write_fits_cube(dir.file("np.fits"), frames);
  EXPECT_THROW(read_m4_influence(dir.file("np.fits")), IoError);
}

TEST(M4Files, StiffnessUnitsAndSymmetry) {
  TempDir dir;
  Eigen::MatrixXd k(3, 3);
  k << 2, -1, 0, -1, 2, -1, 0, -1, 2;
  write_fits_image(dir.file("k.fits"), k, FitsHeader{}.set("BUNIT", "N/um"));
  const auto ks = read_m4_stiffness(dir.file("k.fits"));
  EXPECT_EQ(Eigen::MatrixXd(ks), 1e6 * k);
  EXPECT_EQ(ks.nonZeros(), 7);  // exact zeros dropped
  Eigen::MatrixXd bad = k;
  bad(0, 1) = -1.5;
  write_fits_image(dir.file("bad.fits"), bad);
  EXPECT_THROW(read_m4_stiffness(dir.file("bad.fits")), IoError);
  write_fits_image(dir.file("rect.fits"), Eigen::MatrixXd::Zero(3, 2).eval());
  EXPECT_THROW(read_m4_stiffness(dir.file("rect.fits")), IoError);
}

TEST(M4Files, CountsMustAgree) {
  TempDir dir;
  write_fits_image(dir.file("p.fits"), Eigen::MatrixXd::Zero(3, 2).eval());
  write_fits_image(dir.file("k.fits"), Eigen::MatrixXd::Identity(4, 4).eval());
  dm::M4Options o;
  o.positions_fits = "p.fits";
  o.stiffness_fits = "k.fits";
  EXPECT_THROW(load_m4(o, dir.path().string()), IoError);  // relative paths against base_dir
  o.positions_fits = dir.file("missing.fits");
  EXPECT_THROW(load_m4(o), IoError);
}

}  // namespace
}  // namespace srtc::io
