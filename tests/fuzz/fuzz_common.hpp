#pragma once
// Shared by the libFuzzer targets of tests/fuzz (one LLVMFuzzerTestOneInput per *_fuzz.cpp).
//
// The srtc readers take paths, so each input is written to a file in a private scratch folder
// of the fuzzing process ($TMPDIR or /tmp, "srtc_fuzz_<pid>", removed at exit) and read back
// from there. Contract of a target: for any input, the reader returns or throws an srtc::Error;
// any other exception escapes LLVMFuzzerTestOneInput and libFuzzer reports it as a crash
// ("uncaught exception"), like a signal, a sanitizer report, a timeout or an RSS over the limit.
#include <cstddef>
#include <cstdint>
#include <string>

namespace srtc::fuzz {

/// The scratch folder of this process (created on first use, removed at exit).
const std::string& scratch_dir();

/// Writes data[0, size) to scratch_dir()/name (replacing it) and returns its path.
std::string write_input(const std::string& name, const std::uint8_t* data, std::size_t size);

}  // namespace srtc::fuzz

#include "srtc/cm/command_matrix.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/io/calibration_files.hpp"

namespace srtc::fuzz {

/// A consistent calibration small enough for a seed (4 x 4 pupil grid, 3 VDM actuators,
/// 6 signals, 4 M4 actuators, 2 modes), with deterministic values.
cm::Calibration tiny_calibration();
/// Extras of tiny_calibration (IM, kept VDM actuators, valid map, reference).
io::CalibrationExtras tiny_extras();
/// A modal CM of tiny_calibration (2 x 6, deterministic) and its file contents.
cm::CommandMatrix tiny_cm();
io::CmFileContents tiny_cm_contents();

}  // namespace srtc::fuzz
