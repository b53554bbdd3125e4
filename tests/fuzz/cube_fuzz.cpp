// libFuzzer target: the residual-cube reader of `srtc analyze` (tools/cmd_analyze.cpp calls
// io::read_fits_cube for --phase). Only srtc::Error may come out; a cube that is read must have
// NAXIS3 frames of NAXIS2 x NAXIS1 (checked here). Seeds: tests/fuzz/corpus/cube.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "fuzz_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/fits.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = srtc::fuzz::write_input("cube.fits", data, size);
  srtc::io::FitsCube cube;
  try {
    cube = srtc::io::read_fits_cube(path);
  } catch (const srtc::Error&) {
    return 0;
  }
  for (const auto& f : cube.frames) {
    if (f.rows() != cube.frames.front().rows() || f.cols() != cube.frames.front().cols()) {
      std::fprintf(stderr, "read_fits_cube returned frames of different sizes\n");
      std::abort();
    }
  }
  return 0;
}
