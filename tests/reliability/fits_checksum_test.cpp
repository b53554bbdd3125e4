// Issue 11, failure 8 (FITS parts): every HDU srtc writes carries DATASUM/CHECKSUM, a changed bit
// is refused on read naming the file and the HDU, a file without checksums (older srtc, foreign)
// still reads, and a matrix must be float32/float64 (BITPIX -32/-64).
#include <fitsio.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <functional>
#include <fstream>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/io/fits.hpp"

namespace {

namespace fs = std::filesystem;
namespace io = srtc::io;
using srtc::IoError;

struct Folder {
  fs::path path;
  Folder() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path = fs::temp_directory_path() / ("srtc_relfits_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Folder() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

/// Byte offsets (header start, data start) of HDU hdu (1 = primary), read with cfitsio.
std::pair<long long, long long> hdu_address(const std::string& path, int hdu) {
  fitsfile* f = nullptr;
  int status = 0, type = 0;
  fits_open_diskfile(&f, path.c_str(), READONLY, &status);
  fits_movabs_hdu(f, hdu, &type, &status);
  LONGLONG head = 0, data = 0, end = 0;
  fits_get_hduaddrll(f, &head, &data, &end, &status);
  fits_close_file(f, &status);
  EXPECT_EQ(status, 0);
  return {head, data};
}

void flip_bit(const std::string& path, long long offset) {
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  f.seekg(offset);
  char c = 0;
  f.get(c);
  c = static_cast<char>(c ^ 0x01);
  f.seekp(offset);
  f.put(c);
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const IoError& e) {
    return e.what();
  }
  return "";
}

/// A CM-like file: float32 primary image plus an M2C extension, as srtc cm writes.
std::string write_cm_like(const fs::path& dir) {
  const std::string path = (dir / "cm.fits").string();
  io::FitsHeader h;
  h.set("CMKIND", "modal", "kind");
  io::FitsImageExtension e;
  e.extname = "M2C";
  e.data = Eigen::MatrixXd::Random(30, 12);
  io::write_fits_image(path, Eigen::MatrixXf(Eigen::MatrixXf::Random(12, 40)), h, {e});
  return path;
}

TEST(FitsChecksum, EveryHduIsWrittenWithValidSums) {
  Folder dir;
  const std::string cm = write_cm_like(dir.path);
  const std::string table = (dir.path / "t.fits").string();
  io::write_fits_table(table, "ACT", {{"x", "m", Eigen::VectorXd::Random(20)}}, io::FitsHeader{});
  const std::string cube = (dir.path / "c.fits").string();
  io::write_fits_cube(cube, {Eigen::ArrayXXd::Random(8, 8), Eigen::ArrayXXd::Random(8, 8)});
  for (const std::string& path : {cm, table, cube}) {
    fitsfile* f = nullptr;
    int status = 0, n = 0, type = 0;
    fits_open_diskfile(&f, path.c_str(), READONLY, &status);
    fits_get_num_hdus(f, &n, &status);
    for (int i = 1; i <= n; ++i) {
      fits_movabs_hdu(f, i, &type, &status);
      char value[FLEN_VALUE] = {};
      int st = 0;
      fits_read_keyword(f, "DATASUM", value, nullptr, &st);
      EXPECT_EQ(st, 0) << path << " HDU " << i - 1 << " has no DATASUM";
      int dataok = 0, hduok = 0;
      fits_verify_chksum(f, &dataok, &hduok, &status);
      EXPECT_EQ(dataok, 1) << path << " HDU " << i - 1;
      EXPECT_EQ(hduok, 1) << path << " HDU " << i - 1;
    }
    fits_close_file(f, &status);
    EXPECT_EQ(status, 0) << path;
  }
  // The sums are not part of the header srtc reports (they are layout, like BITPIX).
  EXPECT_FALSE(io::read_fits_image(cm).header.has("CHECKSUM"));
  EXPECT_NO_THROW(io::list_fits_hdus(cm));
}

TEST(FitsChecksum, AChangedBitInTheDataIsRefusedNamingTheFileAndHdu) {
  Folder dir;
  const std::string path = write_cm_like(dir.path);
  flip_bit(path, hdu_address(path, 1).second + 17);  // a pixel of the primary image
  const std::string m = error_of([&] { io::read_fits_image(path); });
  EXPECT_NE(m.find(path), std::string::npos) << m;
  EXPECT_NE(m.find("primary HDU DATASUM"), std::string::npos) << m;
  EXPECT_NE(error_of([&] { io::list_fits_hdus(path); }), "");  // srtc inspect reports it too
}

TEST(FitsChecksum, AChangedBitInAnExtensionIsRefusedNamingIt) {
  Folder dir;
  const std::string path = write_cm_like(dir.path);
  flip_bit(path, hdu_address(path, 2).second + 3);
  EXPECT_NO_THROW(io::read_fits_image(path));  // the primary is intact
  const std::string m = error_of([&] { io::read_fits_extension(path, "M2C"); });
  EXPECT_NE(m.find("HDU 1 (EXTNAME M2C) DATASUM"), std::string::npos) << m;
}

TEST(FitsChecksum, AChangedBitInTheHeaderIsRefused) {
  Folder dir;
  const std::string path = write_cm_like(dir.path);
  std::string text;
  {
    std::ifstream in(path, std::ios::binary);
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::size_t at = text.find("'modal");
  ASSERT_NE(at, std::string::npos);
  flip_bit(path, static_cast<long long>(at) + 1);  // 'modal' -> 'lodal'
  const std::string m = error_of([&] { io::read_fits_image(path); });
  EXPECT_NE(m.find("primary HDU CHECKSUM"), std::string::npos) << m;
}

/// A foreign FITS image written with the raw cfitsio API, without checksums.
std::string write_foreign(const fs::path& dir, int bitpix) {
  const std::string path = (dir / ("foreign" + std::to_string(bitpix) + ".fits")).string();
  fitsfile* f = nullptr;
  int status = 0;
  fits_create_diskfile(&f, path.c_str(), &status);
  long naxes[2] = {4, 3};
  fits_create_img(f, bitpix, 2, naxes, &status);
  double pixels[12];
  for (int i = 0; i < 12; ++i) pixels[i] = i;
  fits_write_img(f, TDOUBLE, 1, 12, pixels, &status);
  fits_close_file(f, &status);
  EXPECT_EQ(status, 0);
  return path;
}

TEST(FitsChecksum, AFileWithoutChecksumsStillReads) {
  Folder dir;
  const std::string path = write_foreign(dir.path, DOUBLE_IMG);
  const io::FitsImage img = io::read_fits_matrix(path);
  EXPECT_EQ(img.data(2, 3), 11.0);
}

TEST(FitsBitpix, AMatrixMustBeFloatingPoint) {
  Folder dir;
  EXPECT_NO_THROW(io::read_fits_matrix(write_foreign(dir.path, FLOAT_IMG)));
  for (const int bitpix : {BYTE_IMG, SHORT_IMG, LONG_IMG, LONGLONG_IMG}) {
    const std::string path = write_foreign(dir.path, bitpix);
    const std::string m = error_of([&] { io::read_fits_matrix(path); });
    EXPECT_NE(m.find(path), std::string::npos) << m;
    EXPECT_NE(m.find("BITPIX"), std::string::npos) << m;
    EXPECT_NE(m.find(std::to_string(bitpix)), std::string::npos) << m;
    EXPECT_NO_THROW(io::read_fits_image(path)) << "a map of another kind may be integer";
  }
}

}  // namespace
