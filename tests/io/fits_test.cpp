#include "srtc/io/fits.hpp"

#include <fitsio.h>
#include <gtest/gtest.h>

#include <limits>

#include <filesystem>
#include <fstream>

#include "srtc/core/error.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;
using testing::io_error;

TEST(Fits, ImageRoundTripWithKeywords) {
  TempDir dir;
  const std::string path = dir.file("map.fits");
  const Eigen::MatrixXd m = Eigen::MatrixXd::Random(5, 8);
  FitsHeader h;
  h.set("PIXSIZE", 0.25, "pixel size [m]")
      .set("NACT", std::int64_t{5352})
      .set("VALID", true)
      .set("UNIT", "m")
      .set("LONGTEXT", std::string(150, 'x') + "end", "longer than one card")
      .set("HIERARCH SRTC ROTATION", 1.0 / 3.0)
      .set("QUOTE", "it's");
  write_fits_image(path, m, h);
  EXPECT_EQ(dir.count(), 1);
  const FitsImage img = read_fits_image(path);
  EXPECT_EQ(img.bitpix, -64);
  EXPECT_EQ(img.data, m);  // bit-exact, not transposed
  EXPECT_EQ(img.header.get_double("PIXSIZE"), 0.25);
  EXPECT_EQ(img.header.find("pixsize")->comment, "pixel size [m]");
  EXPECT_EQ(img.header.get_int("NACT"), 5352);
  EXPECT_TRUE(img.header.get_bool("VALID"));
  EXPECT_EQ(img.header.get_string("UNIT"), "m");
  EXPECT_EQ(img.header.get_string("LONGTEXT"), std::string(150, 'x') + "end");
  EXPECT_EQ(img.header.get_double("SRTC ROTATION"), 1.0 / 3.0);  // 17 digits: exact
  EXPECT_EQ(img.header.get_string("QUOTE"), "it's");
  EXPECT_THROW(img.header.get_string("PIXSIZE"), IoError);
  EXPECT_THROW(img.header.get_double("NOPE"), IoError);
}

TEST(Fits, AxisOrderIsNaxis1Columns) {
  // Read back with raw cfitsio: NAXIS1 = columns, NAXIS2 = rows, pixel (x=2, y=1) == M(0, 1).
  TempDir dir;
  const std::string path = dir.file("axes.fits");
  Eigen::MatrixXf m(2, 3);
  m << 1, 2, 3, 4, 5, 6;
  write_fits_image(path, m);
  fitsfile* f = nullptr;
  int status = 0;
  fits_open_diskfile(&f, path.c_str(), READONLY, &status);
  ASSERT_EQ(status, 0);
  int bitpix = 0, naxis = 0;
  long naxes[3] = {};
  fits_get_img_param(f, 3, &bitpix, &naxis, naxes, &status);
  EXPECT_EQ(bitpix, FLOAT_IMG);
  EXPECT_EQ(naxis, 2);
  EXPECT_EQ(naxes[0], 3);  // NAXIS1 = columns
  EXPECT_EQ(naxes[1], 2);  // NAXIS2 = rows
  long fpixel[2] = {2, 1};  // FITS 1-based (x, y)
  float v = 0;
  int anynul = 0;
  fits_read_pix(f, TFLOAT, fpixel, 1, nullptr, &v, &anynul, &status);
  EXPECT_EQ(v, m(0, 1));
  fpixel[0] = 1, fpixel[1] = 2;
  fits_read_pix(f, TFLOAT, fpixel, 1, nullptr, &v, &anynul, &status);
  EXPECT_EQ(v, m(1, 0));
  fits_close_file(f, &status);
  EXPECT_EQ(status, 0);
  EXPECT_EQ(read_fits_image(path).bitpix, -32);
  EXPECT_EQ(read_fits_image(path).data, m.cast<double>());
}

TEST(Fits, CubeRoundTrip) {
  TempDir dir;
  const std::string path = dir.file("cube.fits");
  std::vector<Eigen::ArrayXXd> frames;
  for (int k = 0; k < 4; ++k) frames.push_back(Eigen::ArrayXXd::Random(6, 3) + k);
  write_fits_cube(path, frames, FitsHeader{}.set("PIXSIZE", 0.1));
  const FitsCube cube = read_fits_cube(path);
  ASSERT_EQ(cube.frames.size(), 4u);
  for (int k = 0; k < 4; ++k) EXPECT_TRUE((cube.frames[k] == frames[k]).all()) << k;
  EXPECT_EQ(cube.header.get_double("PIXSIZE"), 0.1);
  const auto hdus = list_fits_hdus(path);
  ASSERT_EQ(hdus.size(), 1u);
  EXPECT_EQ(hdus[0].naxes, (std::vector<std::int64_t>{3, 6, 4}));

  write_fits_cube(dir.file("c32.fits"), frames, {}, FitsPixel::kFloat32);
  const FitsCube c32 = read_fits_cube(dir.file("c32.fits"));
  EXPECT_EQ(c32.bitpix, -32);
  EXPECT_TRUE((c32.frames[2] == frames[2].cast<float>().cast<double>()).all());

  frames[1] = Eigen::ArrayXXd::Zero(5, 3);
  EXPECT_THROW(write_fits_cube(dir.file("bad.fits"), frames), DimensionMismatch);
  EXPECT_FALSE(std::filesystem::exists(dir.file("bad.fits")));
}

// The streaming reader of `srtc analyze`: frame k equals read_fits_cube's, in any order.
TEST(Fits, CubeReaderReadsFrameByFrame) {
  TempDir dir;
  std::vector<Eigen::ArrayXXd> frames;
  for (int k = 0; k < 5; ++k) frames.push_back(Eigen::ArrayXXd::Random(4, 7) + k);
  write_fits_cube(dir.file("cube.fits"), frames, {}, FitsPixel::kFloat32);
  FitsCubeReader reader(dir.file("cube.fits"));
  ASSERT_EQ(reader.n_frames(), 5);
  EXPECT_EQ(reader.rows(), 4);
  EXPECT_EQ(reader.cols(), 7);
  Eigen::ArrayXXd f;
  for (int k : {3, 0, 4, 1, 2}) {
    reader.read(k, f);
    EXPECT_TRUE((f == frames[k].cast<float>().cast<double>()).all()) << k;
  }
  EXPECT_THROW(reader.read(5, f), InvalidArgument);
  write_fits_image(dir.file("image.fits"), Eigen::MatrixXd(Eigen::MatrixXd::Ones(3, 3)));
  EXPECT_THROW(FitsCubeReader(dir.file("image.fits")), IoError);
  EXPECT_THROW(FitsCubeReader(dir.file("missing.fits")), IoError);
}

TEST(Fits, BinaryTableHasTtypeTunitAndTheValuesForCfitsio) {
  TempDir dir;
  const std::string path = dir.file("table.fits");
  const Eigen::VectorXd a = Eigen::VectorXd::Random(7), b = Eigen::VectorXd::Random(7) * 1e-7;
  FitsHeader h = provenance_header(make_provenance("0123456789abcdef"));
  write_fits_table(path, "ACTUATORS", {{"FORCE_RMS", "N", a}, {"POS_RMS", "m", b}}, h);
  fitsfile* f = nullptr;
  int status = 0, hdutype = 0;
  ASSERT_EQ(fits_open_file(&f, path.c_str(), READONLY, &status), 0);
  char text[FLEN_VALUE] = {0};
  fits_read_key(f, TSTRING, "CFGHASH", text, nullptr, &status);  // provenance on the primary HDU
  EXPECT_EQ(std::string(text), "0123456789abcdef");
  fits_movabs_hdu(f, 2, &hdutype, &status);
  EXPECT_EQ(hdutype, BINARY_TBL);
  fits_read_key(f, TSTRING, "EXTNAME", text, nullptr, &status);
  EXPECT_EQ(std::string(text), "ACTUATORS");
  fits_read_key(f, TSTRING, "TTYPE1", text, nullptr, &status);
  EXPECT_EQ(std::string(text), "FORCE_RMS");
  fits_read_key(f, TSTRING, "TUNIT1", text, nullptr, &status);
  EXPECT_EQ(std::string(text), "N");
  fits_read_key(f, TSTRING, "TTYPE2", text, nullptr, &status);
  EXPECT_EQ(std::string(text), "POS_RMS");
  fits_read_key(f, TSTRING, "TUNIT2", text, nullptr, &status);
  EXPECT_EQ(std::string(text), "m");
  fits_read_key(f, TSTRING, "CFGHASH", text, nullptr, &status);  // and on the table
  EXPECT_EQ(std::string(text), "0123456789abcdef");
  long rows = 0;
  fits_get_num_rows(f, &rows, &status);
  EXPECT_EQ(rows, 7);
  Eigen::VectorXd back(7);
  fits_read_col(f, TDOUBLE, 2, 1, 1, 7, nullptr, back.data(), nullptr, &status);
  EXPECT_EQ(back, b);  // float64 columns: exact
  EXPECT_EQ(status, 0);
  fits_close_file(f, &status);
  EXPECT_THROW(write_fits_table(dir.file("bad.fits"), "T", {{"A", "m", a}, {"B", "m", Eigen::VectorXd(3)}}),
               DimensionMismatch);
  EXPECT_THROW(write_fits_table(dir.file("bad.fits"), "", {{"A", "m", a}}), InvalidArgument);
}

TEST(Fits, ImageExtensionsAreNamedAndReadBack) {
  TempDir dir;
  const std::string path = dir.file("multi.fits");
  const Eigen::MatrixXf primary = Eigen::MatrixXf::Random(3, 4);
  FitsImageExtension e{"MASK", Eigen::MatrixXd::Identity(5, 5), FitsPixel::kFloat64, {}};
  e.header.set("BUNIT", "1");
  write_fits_image(path, primary, FitsHeader{}, {e});
  EXPECT_EQ(read_fits_image(path).data.cast<float>(), primary);
  const FitsImage back = read_fits_extension(path, "MASK");
  EXPECT_EQ(back.data, e.data);
  EXPECT_EQ(back.header.get_string("BUNIT"), "1");
  EXPECT_THROW(read_fits_extension(path, "OTHER"), IoError);
  EXPECT_THROW(write_fits_image(dir.file("dup.fits"), primary, FitsHeader{}, {e, e}), InvalidArgument);
}

TEST(Fits, DimensionalityMismatch) {
  TempDir dir;
  write_fits_cube(dir.file("c.fits"), {Eigen::ArrayXXd::Zero(2, 2)});
  write_fits_image(dir.file("i.fits"), Eigen::MatrixXd::Zero(2, 2).eval());
  EXPECT_NE(io_error([&] { read_fits_image(dir.file("c.fits")); }).find("expected a 2-D image, got NAXIS = 3"),
            std::string::npos);
  EXPECT_NE(io_error([&] { read_fits_cube(dir.file("i.fits")); }).find("expected a 3-D cube"), std::string::npos);
}

TEST(Fits, MissingNotFitsAndTruncatedFilesAreRefused) {
  TempDir dir;
  EXPECT_NE(io_error([&] { read_fits_image(dir.file("none.fits")); }).find("file not found"), std::string::npos);
  std::ofstream(dir.file("text.fits")) << "hello";
  EXPECT_NE(io_error([&] { read_fits_image(dir.file("text.fits")); }).find("not a FITS file"), std::string::npos);

  const std::string path = dir.file("full.fits");
  write_fits_image(path, Eigen::MatrixXd::Random(100, 100).eval());
  const auto size = std::filesystem::file_size(path);
  std::string bytes(size, '\0');
  std::ifstream(path, std::ios::binary).read(bytes.data(), static_cast<std::streamsize>(size));
  const std::string cut = dir.file("cut.fits");
  std::ofstream(cut, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(size / 2));
  const std::string msg = io_error([&] { read_fits_image(cut); });
  EXPECT_NE(msg.find("truncated or corrupt"), std::string::npos) << msg;
}

// Found by tests/fuzz/fits_fuzz.cpp: a binary table whose TTYPE2 card held 71 unquoted
// characters made cfitsio (ffgtbp, on moving to the table HDU) overflow its 70-byte column name
// (`*** buffer overflow detected ***`, an abort). The headers are now checked card by card before
// cfitsio parses them; each broken rule is refused naming the HDU, the card and the keyword.
TEST(Fits, MalformedTableKeywordsAreRefusedNotACrash) {
  TempDir dir;
  const std::string good = dir.file("table.fits");
  const Eigen::VectorXd a = Eigen::VectorXd::LinSpaced(3, 0.9, 0.85), b = Eigen::VectorXd::Constant(3, 1e-8);
  write_fits_table(good, "METRICS", {{"strehl", "", a}, {"rms", "m", b}});
  const auto size = std::filesystem::file_size(good);
  std::string bytes(size, '\0');
  std::ifstream(good, std::ios::binary).read(bytes.data(), static_cast<std::streamsize>(size));
  ASSERT_EQ(list_fits_hdus(good).size(), 2u);  // the untouched file passes the card checks

  auto card_of = [&](const std::string& key) {
    for (std::size_t at = 0; at + 80 <= bytes.size(); at += 80)
      if (bytes.compare(at, key.size(), key) == 0) return at;
    ADD_FAILURE() << key << " not found";
    return std::size_t{0};
  };
  auto pad = [](std::string card) {
    card.resize(80, ' ');
    return card;
  };
  struct Case {
    std::string key, card, rule;
    bool names_key = true;  ///< the message names the keyword as "(KEY)"
  };
  const std::vector<Case> cases = {
      {"TTYPE2  ", pad("TTYPE2  =" + std::string(71, 'n')), "'=' in column 9 is not followed by a blank"},
      {"TTYPE2  ", pad("TTYPE2  = " + std::string(70, '7')), "must be a quoted string"},
      {"TTYPE2  ", pad("TTYPE2  = nnnnnnnnnnnnnnnnnnnn"), "is not a quoted string, a logical"},
      {"TTYPE2  ", pad("TTYPE2  = 'rms" + std::string(60, ' ')), "no closing quote"},
      {"TFORM2  ", pad("TFORM2  = '1PE(1234567)'"), "longer than 9 characters"},
      {"TUNIT2  ", pad("TUNIT2  = 'm'  x"), "text after its closing quote"},
      {"TUNIT2  ", pad(std::string("TUNIT2  = 'm\x01'")), "byte 0x01 at column 13"},
      // Under ASan this aborted in cfitsio's calloc of 9.4e13 column structures (CI fuzz, stop 20).
      {"TFIELDS ", pad("TFIELDS =       94332277810341"), "is not an integer in 0-999"},
      {"TFIELDS ", pad("TFIELDS = 1000"), "is not an integer in 0-999"},
      {"TFIELDS ", pad("TFIELDS = 2.0"), "is not an integer in 0-999"},
      {"TFIELDS ", pad("tfields =       94332277810341"), "keyword name 'tfields' holds 't' at column 1", false},
  };
  for (const Case& c : cases) {
    std::string bad = bytes;
    bad.replace(card_of(c.key), 80, c.card);
    const std::string path = dir.file("bad.fits");
    std::ofstream(path, std::ios::binary | std::ios::trunc).write(bad.data(), static_cast<std::streamsize>(bad.size()));
    const std::string key = c.key.substr(0, c.key.find(' '));
    for (const std::string& msg : {io_error([&] { read_fits_image(path); }), io_error([&] { list_fits_hdus(path); }),
                                   io_error([&] { read_fits_extension(path, "VALIDSUB"); })}) {
      EXPECT_NE(msg.find("HDU 1, header card"), std::string::npos) << msg;
      if (c.names_key) {
        EXPECT_NE(msg.find("(" + key + ")"), std::string::npos) << msg;
      }
      EXPECT_NE(msg.find(c.rule), std::string::npos) << c.card << "\n" << msg;
    }
  }
}

TEST(Fits, PathsAreLiteralAndWritesAtomic) {
  TempDir dir;
  // cfitsio's extended syntax would read "[1]" as an HDU selector; srtc uses the name as is.
  const std::string path = dir.file("odd[1].fits");
  write_fits_image(path, Eigen::MatrixXd::Ones(2, 2).eval());
  EXPECT_TRUE(std::filesystem::exists(path));
  EXPECT_EQ(read_fits_image(path).data(1, 1), 1.0);
  EXPECT_EQ(dir.count(), 1);
  EXPECT_THROW(write_fits_image("/nonexistent-folder/x.fits", Eigen::MatrixXd::Ones(2, 2).eval()), IoError);
}

TEST(Fits, ProvenanceKeywords) {
  Provenance p = make_provenance("feedfacecafebeef", {{"alpha", "0.1"}, {"rotation_deg", "0.5"}});
  TempDir dir;
  write_fits_image(dir.file("cm.fits"), Eigen::MatrixXf::Zero(2, 3).eval(), provenance_header(p));
  const Provenance back = provenance_from_header(read_fits_image(dir.file("cm.fits")).header);
  EXPECT_EQ(back.srtc_version, p.srtc_version);
  EXPECT_EQ(back.git_revision, p.git_revision);
  EXPECT_EQ(back.created_utc, p.created_utc);
  EXPECT_EQ(back.config_hash, p.config_hash);
  EXPECT_EQ(back.options.size(), 2u);
  EXPECT_EQ(back.options.at("alpha"), "0.1");
}

// One NaN pixel gave NaN metrics with exit 0 (`srtc analyze`, `srtc wfs`): every image and cube
// read is finite or refused, naming the HDU and the pixel as numpy indexes it.
TEST(Fits, NonFinitePixelsAreRefusedNamingThePixel) {
  TempDir dir;
  Eigen::MatrixXd m = Eigen::MatrixXd::Ones(4, 6);
  m(2, 5) = std::numeric_limits<double>::quiet_NaN();
  const std::string image = dir.file("nan.fits");
  write_fits_image(image, m);
  const std::string e = io_error([&] { read_fits_image(image); });
  EXPECT_NE(e.find("NaN at [2, 5]"), std::string::npos) << e;
  EXPECT_NE(e.find("primary HDU"), std::string::npos) << e;
  std::vector<Eigen::ArrayXXd> frames(3, Eigen::ArrayXXd::Zero(4, 6));
  frames[2](1, 3) = std::numeric_limits<double>::infinity();
  const std::string cube = dir.file("inf_cube.fits");
  write_fits_cube(cube, frames);
  const std::string c = io_error([&] { read_fits_cube(cube); });
  EXPECT_NE(c.find("Inf at [2, 1, 3]"), std::string::npos) << c;
  {
    FitsCubeReader streamed(cube);  // srtc analyze's frame-by-frame reader checks the same
    Eigen::ArrayXXd f;
    streamed.read(1, f);
    const std::string s = io_error([&] { streamed.read(2, f); });
    EXPECT_NE(s.find("Inf at [2, 1, 3]"), std::string::npos) << s;
  }
  frames[2](1, 3) = 7.0;
  write_fits_cube(cube, frames);
  EXPECT_EQ(read_fits_cube(cube).frames[2](1, 3), 7.0);
}

}  // namespace
}  // namespace srtc::io
