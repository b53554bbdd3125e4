// Regression tests of the findings of the fuzz targets (tests/fuzz, issue 11): inputs that made a
// reader end otherwise than with an srtc::Error (an allocation of the size a corrupt header
// declares, a loop it drives). Each builds its file by hand, as the fuzzer's input was.
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/io/fits.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;
using testing::io_error;

/// A FITS file of one primary HDU: the header cards (padded to 80 characters, END added, the
/// header padded to 2880 bytes) followed by data_bytes zero bytes.
void write_raw_fits(const std::string& path, const std::vector<std::string>& cards, std::size_t data_bytes) {
  std::string header;
  for (const auto& c : cards) header += c + std::string(80 - c.size(), ' ');
  header += "END" + std::string(77, ' ');
  header += std::string((2880 - header.size() % 2880) % 2880, ' ');
  std::ofstream out(path, std::ios::binary);
  out << header << std::string(data_bytes, '\0');
}

std::string card(const std::string& key, const std::string& value) {
  std::string k = key + std::string(8 - key.size(), ' ');
  return k + "= " + std::string(20 - value.size(), ' ') + value;
}

TEST(ReaderLimits, AFitsImageDeclaringMoreDataThanTheFileIsRefusedBeforeAllocating) {
  // Before: read_fits_image allocated NAXIS1 x NAXIS2 doubles (8 TB here) and ended in
  // std::bad_alloc (exit 70, "internal error"), or in an allocation the size of the header's claim.
  TempDir dir;
  const std::string path = dir.file("huge.fits");
  write_raw_fits(path, {card("SIMPLE", "T"), card("BITPIX", "-64"), card("NAXIS", "2"), card("NAXIS1", "1000000"),
                        card("NAXIS2", "1000000")},
                 2880);
  const std::string msg = io_error([&] { (void)read_fits_image(path); });
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find("1000000 x 1000000"), std::string::npos) << msg;
  EXPECT_NE(msg.find("truncated"), std::string::npos) << msg;
  const std::string cube = dir.file("huge_cube.fits");
  write_raw_fits(cube, {card("SIMPLE", "T"), card("BITPIX", "-32"), card("NAXIS", "3"), card("NAXIS1", "64"),
                        card("NAXIS2", "64"), card("NAXIS3", "100000000")},
                 2880);
  EXPECT_NE(io_error([&] { (void)read_fits_cube(cube); }).find("truncated"), std::string::npos);
  // The same header with its data is read.
  write_raw_fits(path, {card("SIMPLE", "T"), card("BITPIX", "-64"), card("NAXIS", "2"), card("NAXIS1", "3"),
                        card("NAXIS2", "2")},
                 2880);
  EXPECT_EQ(read_fits_image(path).data.size(), 6);
}

TEST(ReaderLimits, ACubeOfEmptyFramesIsRefused) {
  // Before: NAXIS1 = 0 declares no data, so any NAXIS3 passed and read_fits_cube reserved and
  // appended NAXIS3 empty frames (std::length_error / std::bad_alloc for 10^18, minutes for 10^9).
  TempDir dir;
  const std::string path = dir.file("empty_frames.fits");
  write_raw_fits(path, {card("SIMPLE", "T"), card("BITPIX", "-64"), card("NAXIS", "3"), card("NAXIS1", "0"),
                        card("NAXIS2", "4"), card("NAXIS3", "1000000000000000000")},
                 0);
  const std::string msg = io_error([&] { (void)read_fits_cube(path); });
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find("at least one pixel"), std::string::npos) << msg;
}

TEST(ReaderLimits, CorruptNumericCardsKeepTheirTextInsteadOfThrowing) {
  // Before: read_header parsed any card cfitsio calls numeric with std::stoll / std::stod, so
  // "BUNIT = ~m" (a flipped quote) ended in std::invalid_argument and "1E999" in
  // std::out_of_range: exit 70, and a crash of the fuzz targets. Since the card checks of
  // fits.cpp (Fits.MalformedTableKeywordsAreRefusedNotACrash) the flipped quote, which breaks the
  // FITS value syntax, is refused by name; a number beyond double keeps its text.
  TempDir dir;
  const std::string flipped = dir.file("flipped.fits");
  write_raw_fits(flipped, {card("SIMPLE", "T"), card("BITPIX", "-64"), card("NAXIS", "2"), card("NAXIS1", "2"),
                           card("NAXIS2", "1"), "BUNIT   = ~m       '"},
                 2880);
  const std::string msg = io_error([&] { (void)read_fits_image(flipped); });
  EXPECT_NE(msg.find("(BUNIT): its value '~m"), std::string::npos) << msg;
  const std::string path = dir.file("cards.fits");
  write_raw_fits(path, {card("SIMPLE", "T"), card("BITPIX", "-64"), card("NAXIS", "2"), card("NAXIS1", "2"),
                        card("NAXIS2", "1"), card("BIG", "1E999"), card("GOOD", "2.5D0"), card("NINT", "42")},
                 2880);
  FitsImage img;
  ASSERT_NO_THROW(img = read_fits_image(path));
  EXPECT_EQ(img.data.size(), 2);
  EXPECT_TRUE(img.header.find_string("BIG"));
  EXPECT_THROW((void)img.header.get_double("BIG"), IoError);  // not a number srtc can use
  EXPECT_EQ(img.header.get_double("GOOD"), 2.5);
  EXPECT_EQ(img.header.get_int("NINT"), 42);
  EXPECT_THROW((void)read_fits_cube(path), IoError);
}

}  // namespace
}  // namespace srtc::io
