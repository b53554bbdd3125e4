// libFuzzer target: the HDF5 calibration and CM readers (io/calibration_files.hpp) on valid HDF5
// files of any content. The input drives a writer: starting from the tiny calibration and CM of
// fuzz_common (or from nothing), it drops, replaces or adds datasets (float64 / float32 / int,
// shapes up to 12 x 12, values including NaN, Inf, huge and negative ones), CSC groups with
// arbitrary data / indices / indptr / shape, and root attributes (numbers, integers, strings, or
// missing), then read_calibration (extras and provenance), calibration_pupil_of, read_cm and
// Hdf5Reader::list_datasets read the file. Only srtc::Error may come out.
//
// Why not raw bytes: HDF5 1.10.8 itself crashes on corrupt files (hdf5_bytes_fuzz.cpp, manual);
// what srtc owns is the validation of what a well-formed file holds (shapes, types, attributes,
// finiteness), and that is what this target exercises. No seeds are needed (an empty input
// writes the unmodified calibration and CM).
#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "fuzz_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/hdf5.hpp"

namespace {
using srtc::io::Hdf5Writer;

const std::vector<std::string> kDatasets = {"s2v", "m2c", "lambda", "v2p", "q", "penalty", "v2s", "vdm_kept",
                                            "valid_subapertures", "reference", "s2m", "s2c", "reference_signals",
                                            "table_angles_deg", "prior_inverse", "vdm_grid_indices"};
const std::vector<std::string> kAttributes = {
    "alpha", "alpha_f", "scale_s", "rcond_g", "calibration_pupil", "calibration_rotation_deg", "pupil_grid_n",
    "pupil_grid_pixel_m", "srtc_version", "config_hash", "kind", "rotation_deg", "shift_x_m", "shift_y_m",
    "misregistration_rotation_deg", "magnification_x", "magnification_y", "n_modes", "fitting_mode",
    "calibration_hash", "table_hash", "table_vdm_n_side", "table_signal", "table_period_deg", "table_mirror",
    "table_step_deg", "n_subapertures", "n_signals", "signal_order"};

double pick_value(FuzzedDataProvider& in) {
  switch (in.ConsumeIntegralInRange<int>(0, 7)) {
    case 0: return std::numeric_limits<double>::quiet_NaN();
    case 1: return std::numeric_limits<double>::infinity();
    case 2: return -std::numeric_limits<double>::infinity();
    case 3: return 1e308;
    case 4: return -1.0;
    case 5: return 0.0;
    case 6: return static_cast<double>(in.ConsumeIntegral<std::int32_t>());
    default: return in.ConsumeFloatingPoint<double>();
  }
}

Eigen::MatrixXd pick_matrix(FuzzedDataProvider& in, int rows, int cols) {
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = in.remaining_bytes() ? pick_value(in) : 0.5;
  return m;
}

void write_dataset(FuzzedDataProvider& in, Hdf5Writer& w, const std::string& name) {
  const int rows = in.ConsumeIntegralInRange<int>(0, 12), cols = in.ConsumeIntegralInRange<int>(0, 12);
  switch (in.ConsumeIntegralInRange<int>(0, 5)) {
    case 0: w.write(name, pick_matrix(in, rows, cols)); break;
    case 1: w.write(name, Eigen::MatrixXf(pick_matrix(in, rows, cols).cast<float>())); break;
    case 2: w.write(name, Eigen::VectorXd(pick_matrix(in, rows, 1))); break;
    case 3: w.write(name, Eigen::VectorXf(pick_matrix(in, rows, 1).cast<float>())); break;
    case 4: {
      std::vector<int> v(static_cast<std::size_t>(rows));
      for (auto& x : v) x = in.ConsumeIntegralInRange<int>(-3, 40);
      w.write(name, v);
      break;
    }
    default: {  // a CSC group; Hdf5Writer only writes valid ones, so vary the shape and entries
      Eigen::SparseMatrix<double> s(rows, cols);
      std::vector<Eigen::Triplet<double>> t;
      const int n = in.ConsumeIntegralInRange<int>(0, 8);
      for (int k = 0; k < n && rows > 0 && cols > 0; ++k)
        t.emplace_back(in.ConsumeIntegralInRange<int>(0, rows - 1), in.ConsumeIntegralInRange<int>(0, cols - 1),
                       pick_value(in));
      s.setFromTriplets(t.begin(), t.end());
      w.write(name, s);
    }
  }
}

void write_file(FuzzedDataProvider& in, const std::string& path) {
  // What the unmodified file holds: the tiny calibration, and the CM's datasets and attributes.
  const srtc::cm::Calibration c = srtc::fuzz::tiny_calibration();
  const srtc::io::CalibrationExtras e = srtc::fuzz::tiny_extras();
  const srtc::cm::CommandMatrix m = srtc::fuzz::tiny_cm();
  std::vector<bool> replaced(kDatasets.size(), false), dropped_attr(kAttributes.size(), false);
  Hdf5Writer w(path);
  // Replaced or added datasets first (the name is then taken).
  const int n_data = in.ConsumeIntegralInRange<int>(0, 4);
  for (int k = 0; k < n_data; ++k) {
    const std::size_t i = in.ConsumeIntegralInRange<std::size_t>(0, kDatasets.size() - 1);
    if (replaced[i]) continue;
    replaced[i] = true;
    if (in.ConsumeBool()) write_dataset(in, w, kDatasets[i]);  // else: the dataset is missing
  }
  const auto keep = [&](const char* name) {
    for (std::size_t i = 0; i < kDatasets.size(); ++i)
      if (kDatasets[i] == name) return !replaced[i];
    return true;
  };
  if (keep("s2v")) w.write("s2v", c.s2v);
  if (keep("m2c")) w.write("m2c", c.m2c);
  if (keep("lambda")) w.write("lambda", c.lambda);
  if (keep("v2p")) w.write("v2p", c.v2p);
  if (keep("q")) w.write("q", c.fitting.q);
  if (keep("penalty")) w.write("penalty", c.fitting.penalty);
  if (keep("v2s")) w.write("v2s", *e.v2s);
  if (keep("vdm_kept")) w.write("vdm_kept", *e.vdm_kept);
  if (keep("valid_subapertures")) w.write("valid_subapertures", *e.valid_subapertures);
  if (keep("reference")) w.write("reference", *e.reference);
  if (keep("s2m")) w.write("s2m", m.data);
  // Root attributes: changed or dropped ones first, then the rest with their usual values.
  const int n_attr = in.ConsumeIntegralInRange<int>(0, 6);
  for (int k = 0; k < n_attr; ++k) {
    const std::size_t i = in.ConsumeIntegralInRange<std::size_t>(0, kAttributes.size() - 1);
    if (dropped_attr[i]) continue;
    dropped_attr[i] = true;
    switch (in.ConsumeIntegralInRange<int>(0, 3)) {
      case 0: w.set_attribute("", kAttributes[i], pick_value(in)); break;
      case 1: w.set_attribute("", kAttributes[i], in.ConsumeIntegral<std::int64_t>()); break;
      case 2: w.set_attribute("", kAttributes[i], in.ConsumeRandomLengthString(24)); break;
      default: break;  // missing
    }
  }
  const auto attr = [&](const std::string& key, auto value) {
    for (std::size_t i = 0; i < kAttributes.size(); ++i)
      if (kAttributes[i] == key && dropped_attr[i]) return;
    w.set_attribute("", key, value);
  };
  attr("srtc_version", std::string("0.1.0"));
  attr("config_hash", c.config_hash);
  attr("calibration_hash", c.config_hash);
  attr("alpha", c.alpha);
  attr("alpha_f", c.fitting.alpha_f);
  attr("scale_s", c.fitting.scale_s);
  attr("rcond_g", c.fitting.rcond);
  attr("calibration_pupil", std::string("envelope"));
  attr("calibration_rotation_deg", 0.0);
  attr("pupil_grid_n", std::int64_t{c.pupil_grid.n});
  attr("pupil_grid_pixel_m", c.pupil_grid.pixel_m);
  attr("kind", std::string("modal"));
  attr("rotation_deg", m.rotation_deg);
  attr("shift_x_m", 0.0);
  attr("shift_y_m", 0.0);
  attr("misregistration_rotation_deg", 0.0);
  attr("magnification_x", 1.0);
  attr("magnification_y", 1.0);
  attr("n_modes", std::int64_t{m.n_modes});
  attr("fitting_mode", std::string("fast"));
  w.commit();
}

template <class F>
void expect_srtc_error_or_return(F&& f) {
  try {
    f();
  } catch (const srtc::Error&) {
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  const std::string dir = srtc::fuzz::scratch_dir() + "/calibration";
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/" + srtc::io::kCalibrationFile;
  std::filesystem::remove(path);
  try {
    write_file(in, path);
  } catch (const srtc::Error&) {
    return 0;  // the writer refused the content (a non-finite value, ...): nothing to read
  }
  expect_srtc_error_or_return([&] { (void)srtc::io::read_calibration(dir, srtc::io::CalibrationParts::kAll); });
  expect_srtc_error_or_return([&] { (void)srtc::io::calibration_pupil_of(dir); });
  expect_srtc_error_or_return([&] { (void)srtc::io::read_cm(path); });
  expect_srtc_error_or_return([&] { (void)srtc::io::Hdf5Reader(path).list_datasets(); });
  return 0;
}
