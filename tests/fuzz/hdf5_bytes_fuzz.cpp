// libFuzzer target (manual, not in the CI gate): the raw bytes of an HDF5 file through the HDF5
// readers of calibrations and CMs (io/calibration_files.hpp):
// read_calibration of a folder holding the input as calibration.h5 (extras and provenance
// included), calibration_pupil_of, and read_cm of the same bytes as an .h5 CM; and
// Hdf5Reader::list_datasets (`srtc inspect`). Only srtc::Error may come out.
// Seeds: build-fuzz/seeds/hdf5 (a small calibration and a small CM, made by srtc_fuzz_seeds).
// Within a minute it crashes inside Debian 12's HDF5 1.10.8 (an invalid free in
// H5G__link_release_table under H5Lvisit on corrupt dense link storage, and leaks of headers that
// fail to decode): HDF5's binary parser is not robust against hostile files, which srtc cannot
// fix. The CI gate fuzzes srtc's side of the reader instead (hdf5_fuzz.cpp: valid HDF5 files of
// any content); see tests/fuzz/README.md.
#include <cstdint>
#include <filesystem>
#include <string>

#include "fuzz_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/hdf5.hpp"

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
  const std::string dir = srtc::fuzz::scratch_dir() + "/calibration";
  std::filesystem::create_directories(dir);
  const std::string path = srtc::fuzz::write_input(std::string("calibration/") + srtc::io::kCalibrationFile, data, size);
  expect_srtc_error_or_return([&] { (void)srtc::io::read_calibration(dir, srtc::io::CalibrationParts::kAll); });
  expect_srtc_error_or_return([&] { (void)srtc::io::calibration_pupil_of(dir); });
  expect_srtc_error_or_return([&] { (void)srtc::io::read_cm(path); });
  expect_srtc_error_or_return([&] { (void)srtc::io::Hdf5Reader(path).list_datasets(); });
  return 0;
}
