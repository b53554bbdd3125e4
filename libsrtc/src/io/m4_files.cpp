#include "srtc/io/m4_files.hpp"

#include <cmath>
#include <filesystem>
#include <optional>

#include "srtc/core/error.hpp"
#include "srtc/core/shape.hpp"
#include "srtc/io/fits.hpp"

namespace srtc::io {
namespace {

constexpr double kMmToM = 1e-3;
constexpr double kNPerUmToNPerM = 1e6;
/// Largest |K - K^T| / max|K| accepted as rounding of a symmetric matrix (float32 FEM exports
/// carry about 6e-8 relative error per entry; 1e-6 leaves a margin of 16).
constexpr double kSymmetryTolerance = 1e-6;

std::string unit_of(const FitsHeader& h, const std::string& fallback) {
  if (auto u = h.find_string("BUNIT")) return *u;
  if (auto u = h.find_string("UNIT")) return *u;
  return fallback;
}

std::string resolve(const std::string& path, const std::string& base_dir) {
  if (path.empty() || base_dir.empty() || std::filesystem::path(path).is_absolute()) return path;
  return (std::filesystem::path(base_dir) / path).string();
}


}  // namespace

Eigen::MatrixX2d read_m4_positions(const std::string& path) {
  const FitsImage img = read_fits_image(path);
  if (img.data.cols() != 2)
    throw IoError(expected_got(path, "an n_act x 2 image (NAXIS1 = 2: x, y; NAXIS2 = n_act)", shape_text(img.data.rows(), img.data.cols()),
                               img.data.rows() == 2 ? "the file looks transposed" : ""));
  const std::string unit = unit_of(img.header, "m");
  double scale = 1.0;
  if (unit == "mm") scale = kMmToM;
  else if (unit != "m") throw IoError(expected_got(path + " BUNIT", "'m' or 'mm'", "'" + unit + "'"));
  return scale * img.data;
}

dm::InfluenceCube read_m4_influence(const std::string& path) {
  FitsCube c = read_fits_cube(path);
  if (c.frames.empty()) throw IoError(path + ": the influence cube has no frames");
  dm::InfluenceCube cube;
  if (!c.header.find_double("PIXSIZE")) throw IoError(path + ": keyword PIXSIZE (pixel size in metres on M1) is required");
  cube.pixel_m = c.header.get_double("PIXSIZE");
  if (!(cube.pixel_m > 0)) throw IoError(expected_got(path + " PIXSIZE", "> 0 [m]", std::to_string(cube.pixel_m)));
  const double nx = static_cast<double>(c.frames.front().cols()), ny = static_cast<double>(c.frames.front().rows());
  const auto x0 = c.header.find_double("X0"), y0 = c.header.find_double("Y0");
  const auto xc = c.header.find_double("XCENTER"), yc = c.header.find_double("YCENTER");
  if (x0 && y0) {
    cube.origin_m = {*x0, *y0};
  } else {
    // FITS pixel coordinates are 1-based: pixel (0, 0) of the map is FITS pixel (1, 1), at
    // (1 - XCENTER) * PIXSIZE from the M4 centre. Default: the centre of the frame.
    const double cx = xc ? *xc : 0.5 * (nx + 1.0), cy = yc ? *yc : 0.5 * (ny + 1.0);
    cube.origin_m = {(1.0 - cx) * cube.pixel_m, (1.0 - cy) * cube.pixel_m};
  }
  cube.maps = std::move(c.frames);
  return cube;
}

Eigen::SparseMatrix<double> read_m4_stiffness(const std::string& path) {
  const FitsImage img = read_fits_image(path);
  if (img.data.rows() != img.data.cols())
    throw IoError(expected_got(path, "a square n_act x n_act stiffness image", shape_text(img.data.rows(), img.data.cols())));
  const std::string unit = unit_of(img.header, "N/m");
  double scale = 1.0;
  if (unit == "N/um") scale = kNPerUmToNPerM;
  else if (unit != "N/m") throw IoError(expected_got(path + " BUNIT", "'N/m' or 'N/um'", "'" + unit + "'"));
  const Eigen::MatrixXd k = scale * img.data;
  const double peak = k.cwiseAbs().maxCoeff();
  const double asym = (k - k.transpose()).cwiseAbs().maxCoeff();
  if (asym > kSymmetryTolerance * peak)
    throw IoError(expected_got(path, "a symmetric stiffness matrix", "max |K - K^T| / max |K| = " + std::to_string(asym / peak)));
  const Eigen::MatrixXd sym = 0.5 * (k + k.transpose());
  return sym.sparseView(0.0, 0.0);  // keep every non-zero
}

dm::M4 load_m4(const dm::M4Options& options, const std::string& base_dir) {
  std::optional<Eigen::MatrixX2d> positions;
  std::optional<dm::InfluenceCube> cube;
  std::optional<Eigen::SparseMatrix<double>> stiffness;
  if (!options.positions_fits.empty()) positions = read_m4_positions(resolve(options.positions_fits, base_dir));
  if (!options.influence_fits.empty()) cube = read_m4_influence(resolve(options.influence_fits, base_dir));
  if (!options.stiffness_fits.empty()) stiffness = read_m4_stiffness(resolve(options.stiffness_fits, base_dir));
  if (!positions && !cube && !stiffness) return dm::M4(options);
  // Every part that is given must describe the same actuators.
  Eigen::Index n = -1;
  std::string first;
  const auto agree = [&](Eigen::Index count, const std::string& what) {
    if (n < 0) n = count, first = what;
    else if (count != n)
      throw IoError(expected_got("M4 files: " + what, std::to_string(n) + " actuators (as in " + first + ")", std::to_string(count)));
  };
  if (positions) agree(positions->rows(), options.positions_fits);
  if (cube) agree(static_cast<Eigen::Index>(cube->maps.size()), options.influence_fits);
  if (stiffness) agree(stiffness->rows(), options.stiffness_fits);
  return dm::M4(options, std::move(positions), std::move(cube), std::move(stiffness));
}

}  // namespace srtc::io
