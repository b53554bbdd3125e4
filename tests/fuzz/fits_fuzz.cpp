// libFuzzer target: the FITS readers (io/fits.hpp): read_fits_image (pupils, maps), the named
// image extensions of a FITS CM (VALIDSUB, REFSIG), list_fits_hdus (`srtc inspect`) and read_cm
// of a FITS CM (with its _m2c.fits absent: an srtc::Error). Only srtc::Error may come out.
// Seeds: tests/fuzz/corpus/fits (made by srtc_fuzz_seeds).
#include <cstdint>
#include <string>

#include "fuzz_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/fits.hpp"

namespace {
template <class F>
void expect_srtc_error_or_return(F&& f) {
  try {
    f();
  } catch (const srtc::Error&) {
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = srtc::fuzz::write_input("input.fits", data, size);
  expect_srtc_error_or_return([&] { (void)srtc::io::read_fits_image(path); });
  expect_srtc_error_or_return([&] { (void)srtc::io::read_fits_extension(path, "VALIDSUB"); });
  expect_srtc_error_or_return([&] { (void)srtc::io::list_fits_hdus(path); });
  expect_srtc_error_or_return([&] { (void)srtc::io::read_cm(path); });
  return 0;
}
