#include "fuzz_common.hpp"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace srtc::fuzz {
namespace {
std::string make_scratch_dir() {
  const char* tmp = std::getenv("TMPDIR");
  const std::filesystem::path base = tmp && *tmp ? std::filesystem::path(tmp) : std::filesystem::path("/tmp");
  const std::filesystem::path dir = base / ("srtc_fuzz_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

struct Scratch {
  std::string dir = make_scratch_dir();
  ~Scratch() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
};
}  // namespace

const std::string& scratch_dir() {
  static const Scratch scratch;
  return scratch.dir;
}

std::string write_input(const std::string& name, const std::uint8_t* data, std::size_t size) {
  const std::string path = scratch_dir() + "/" + name;
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  out.close();
  // A scratch file that cannot be written is a problem of the fuzzing machine, not a finding.
  if (!out) {
    std::fprintf(stderr, "srtc fuzz: cannot write %s\n", path.c_str());
    std::abort();
  }
  return path;
}

}  // namespace srtc::fuzz

namespace srtc::fuzz {

cm::Calibration tiny_calibration() {
  cm::Calibration c;
  c.pupil_grid = geometry::SquareGrid{4, 0.5};
  c.s2v.resize(3, 6);
  for (Eigen::Index i = 0; i < c.s2v.rows(); ++i)
    for (Eigen::Index j = 0; j < c.s2v.cols(); ++j) c.s2v(i, j) = 0.25 * static_cast<double>(i + 1) - 0.125 * static_cast<double>(j);
  c.m2c.resize(4, 2);
  c.m2c << 0.5, 0.5, 0.5, -0.5, -0.5, 0.5, -0.5, -0.5;
  c.lambda = Eigen::Vector2d(2.0, 0.5);
  std::vector<Eigen::Triplet<double>> t;
  for (int k = 0; k < 3; ++k) {
    t.emplace_back(5 * k, k, 1.0);
    t.emplace_back(5 * k + 1, k, 0.5);
  }
  c.v2p.resize(16, 3);
  c.v2p.setFromTriplets(t.begin(), t.end());
  c.fitting.q = c.m2c.transpose().cast<float>();
  c.fitting.penalty = Eigen::Vector2d(0.05, 0.2);
  c.fitting.alpha_f = 0.1;
  c.fitting.scale_s = 1.0;
  c.fitting.rcond = 0.5;
  c.alpha = 0.1;
  c.config_hash = "00112233aabbccdd";
  return c;
}

io::CalibrationExtras tiny_extras() {
  io::CalibrationExtras e;
  Eigen::MatrixXd v2s(6, 3);
  for (Eigen::Index i = 0; i < 6; ++i)
    for (Eigen::Index j = 0; j < 3; ++j) v2s(i, j) = (i % 3 == j) ? (i < 3 ? 1.0 : -1.0) : 0.0;
  e.v2s = v2s;
  e.vdm_kept = std::vector<int>{0, 1, 3};
  Eigen::MatrixXd valid = Eigen::MatrixXd::Zero(2, 2);
  valid(0, 0) = valid(0, 1) = valid(1, 0) = 1.0;
  e.valid_subapertures = valid;
  e.reference = Eigen::VectorXd::LinSpaced(6, -0.01, 0.01);
  return e;
}

cm::CommandMatrix tiny_cm() {
  cm::CommandMatrix m;
  m.data.resize(2, 6);
  for (Eigen::Index i = 0; i < 2; ++i)
    for (Eigen::Index j = 0; j < 6; ++j) m.data(i, j) = static_cast<float>(0.5 * static_cast<double>(i) - 0.1 * static_cast<double>(j));
  m.rotation_deg = 12.5;
  m.misregistration = {0.02, -0.01, 0.25, 1.01, 0.99};
  m.alpha = 0.1;
  m.alpha_f = 0.1;
  m.n_modes = 2;
  m.config_hash = tiny_calibration().config_hash;
  m.srtc_version = "0.1.0";
  return m;
}

io::CmFileContents tiny_cm_contents() {
  io::CmFileContents c;
  c.valid_subapertures = tiny_extras().valid_subapertures;
  c.reference = tiny_extras().reference;
  c.n_petals = 1;
  return c;
}

}  // namespace srtc::fuzz
