#include "srtc/sim/scenarios.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <random>
#include <string>

#include "srtc/atmos/phase_screen.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/metrics/zernike.hpp"

namespace srtc::sim {
namespace {

constexpr double kMPerNm = 1e-9;
constexpr int kScreenSubharmonics = 3;

}  // namespace

std::vector<double> initial_petal_pistons_m(const SimOptions& o, int n_petals) {
  const bool pattern = o.initial_petal_pattern != "none" && o.initial_petal_amplitude_nm != 0.0;
  if (o.initial_petal_piston_nm.empty() && !pattern) return {};
  Problems p;
  if (o.initial_petal_piston_nm.size() > static_cast<std::size_t>(n_petals))
    p.add("validation.initial_petal_piston_nm", std::to_string(o.initial_petal_piston_nm.size()) + " values",
          "must hold at most one piston per petal of the pupil (" + std::to_string(n_petals) + ")");
  if (o.initial_petal_pattern == "single" && !(o.initial_petal >= 1 && o.initial_petal <= n_petals))
    p.add("validation.initial_petal", std::to_string(o.initial_petal),
          "must be a petal of the pupil, in [1, " + std::to_string(n_petals) + "] (petals.fits labels)");
  p.throw_if_any("validation");
  std::vector<double> out(static_cast<std::size_t>(n_petals), 0.0);
  for (std::size_t i = 0; i < o.initial_petal_piston_nm.size(); ++i) out[i] = o.initial_petal_piston_nm[i] * kMPerNm;
  if (o.initial_petal_pattern == "single") out[static_cast<std::size_t>(o.initial_petal - 1)] += o.initial_petal_amplitude_nm * kMPerNm;
  if (o.initial_petal_pattern == "vortex")
    for (int k = 1; k <= n_petals; ++k)
      out[static_cast<std::size_t>(k - 1)] += static_cast<double>(k) / n_petals * o.initial_petal_amplitude_nm * kMPerNm;
  return out;
}

std::vector<VibrationLine> vibration_lines(const SimOptions& o, double frame_rate_hz) {
  std::vector<VibrationLine> lines;
  Problems p;
  for (std::size_t i = 0; i < o.vibration_frequency_hz.size(); ++i) {
    VibrationLine l;
    l.frequency_hz = o.vibration_frequency_hz[i];
    l.amplitude_rad = i < o.vibration_amplitude_mas.size() ? o.vibration_amplitude_mas[i] / units::kRadToMas : 0.0;
    if (i < o.vibration_axis.size()) parse_vibration_axis(o.vibration_axis[i], l.axis);
    l.damping = i < o.vibration_damping.size() ? o.vibration_damping[i] : 0.0;
    if (frame_rate_hz > 0 && !(l.frequency_hz < 0.5 * frame_rate_hz))
      p.add("validation.vibration_frequency_hz[" + std::to_string(i) + "]", value_text(l.frequency_hz),
            "must be below the loop's Nyquist frequency wfs.frame_rate_hz / 2 = " + value_text(0.5 * frame_rate_hz) + " Hz");
    lines.push_back(l);
  }
  p.throw_if_any("validation");
  return lines;
}

geometry::Map zernike_opd_m(const std::vector<double>& coefficients_nm, const geometry::SquareGrid& grid,
                            double diameter_m) {
  geometry::Map opd = geometry::Map::Zero(grid.n, grid.n);
  for (int ix = 0; ix < grid.n; ++ix)
    for (int iy = 0; iy < grid.n; ++iy) {
      const double x = grid.x_m(ix) / (0.5 * diameter_m), y = grid.y_m(iy) / (0.5 * diameter_m);
      const double rho = std::hypot(x, y);
      if (rho > 1.0) continue;
      for (std::size_t j = 0; j < coefficients_nm.size(); ++j)
        opd(iy, ix) += coefficients_nm[j] * kMPerNm * metrics::zernike(static_cast<int>(j) + 1, rho, std::atan2(y, x));
    }
  return opd;
}

WaterVapourNcpa water_vapour_ncpa(const geometry::SquareGrid& grid, const geometry::Map& pupil, double diameter_m,
                                  double rms_m, int n_zernike, double L0_m, std::uint64_t seed) {
  if (pupil.rows() != grid.n || pupil.cols() != grid.n)
    throw InvalidArgument(expected_got("water-vapour NCPA pupil", std::to_string(grid.n) + " x " + std::to_string(grid.n),
                                       std::to_string(pupil.rows()) + " x " + std::to_string(pupil.cols())));
  if (!(rms_m > 0) || !std::isfinite(rms_m) || n_zernike < 1 || !(diameter_m > 0) || !(L0_m > 0))
    throw InvalidArgument("water-vapour NCPA: rms " + value_text(rms_m) + " m, " + std::to_string(n_zernike) +
                          " Zernikes, diameter " + value_text(diameter_m) + " m, L0 " + value_text(L0_m) +
                          " m (each must be > 0)");
  // The pupil pixels (w > 0) and their Zernikes.
  std::vector<Eigen::Index> pix;
  for (Eigen::Index i = 0; i < pupil.size(); ++i)
    if (pupil(i) > 0) pix.push_back(i);
  if (pix.empty()) throw InvalidArgument("water-vapour NCPA: the pupil has no pixel on the grid");
  const Eigen::Index np = static_cast<Eigen::Index>(pix.size());
  Eigen::MatrixXd z(np, n_zernike + 1);  // column 0: piston, fitted and then dropped
  Eigen::VectorXd w(np);
  const double radius = 0.5 * diameter_m;
  for (Eigen::Index k = 0; k < np; ++k) {
    const Eigen::Index i = pix[static_cast<std::size_t>(k)];
    const int iy = static_cast<int>(i % grid.n), ix = static_cast<int>(i / grid.n);
    const double x = grid.x_m(ix) / radius, y = grid.y_m(iy) / radius;
    const double rho = std::hypot(x, y), theta = std::atan2(y, x);
    for (int j = 0; j <= n_zernike; ++j) z(k, j) = metrics::zernike(j + 1, rho, theta);
    w[k] = pupil(i);
  }
  // The open-loop screen: a periodic FFT screen twice the grid (r0 = 1 m: the map is rescaled).
  std::mt19937_64 rng(seed);
  Eigen::ArrayXXd a, b;
  atmos::fft_phase_screen_pair(2 * grid.n, grid.pixel_m, 1.0, L0_m, kScreenSubharmonics, rng, a, b);
  Eigen::VectorXd s(np);
  for (Eigen::Index k = 0; k < np; ++k) {
    const Eigen::Index i = pix[static_cast<std::size_t>(k)];
    s[k] = a(i % grid.n, i / grid.n);
  }
  // Weighted least squares: (Z^T W Z) c = Z^T W s.
  const Eigen::MatrixXd wz = w.asDiagonal() * z;
  const Eigen::MatrixXd g = z.transpose() * wz;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(g);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive())
    throw NumericalError("water-vapour NCPA: the Zernike normal matrix of " + std::to_string(n_zernike) +
                         " modes is singular on this pupil (fewer Zernikes, or a finer grid)");
  const Eigen::VectorXd c_all = ldlt.solve(wz.transpose() * s);
  // The fit with its piston: the screen's own piston over the (obstructed) pupil would otherwise
  // leak into the radially symmetric Zernikes, which are not orthogonal to piston there.
  const Eigen::VectorXd residual = s - z * c_all;
  const Eigen::VectorXd c = c_all.tail(n_zernike);
  const Eigen::VectorXd fit = z.rightCols(n_zernike) * c;
  // Scale to the requested piston-removed rms over the pupil.
  const double sw = w.sum();
  const auto rms_of = [&](const Eigen::VectorXd& v) {
    const double mean = w.dot(v) / sw;
    return std::sqrt(std::max(0.0, (w.array() * (v.array() - mean).square()).sum() / sw));
  };
  const double r = rms_of(fit);
  if (!(r > 0)) throw NumericalError("water-vapour NCPA: the fitted screen is flat over the pupil");
  const double gain = rms_m / r;
  WaterVapourNcpa out;
  out.coefficients_m = c * gain;
  out.fit_residual_rms_m = rms_of(residual) * gain;
  out.opd_m = geometry::Map::Zero(grid.n, grid.n);
  for (Eigen::Index k = 0; k < np; ++k) out.opd_m(pix[static_cast<std::size_t>(k)]) = fit[k] * gain;
  return out;
}

void apply_scenarios(const SimOptions& o, LoopInputs& in) {
  {
    Problems p;
    o.validate_scenarios(p, "validation");
    p.throw_if_any("validation");
  }
  // The true system first, so that every scenario below sees the true (simulated) pupil.
  apply_true_system(o, in);
  const geometry::SquareGrid grid = geometry::WfsGrid(in.wfs.grid).pupil_grid();
  in.vibrations = vibration_lines(o, in.wfs.frame_rate_hz);
  in.vibration_seed = o.vibration_seed;
  in.initial_petal_piston_m = initial_petal_pistons_m(o, geometry::ElPupil(in.pupil).n_petals());
  const auto add_ncpa = [&](const geometry::Map& m) {
    in.ncpa_opd_m = in.ncpa_opd_m.size() > 0 ? geometry::Map(in.ncpa_opd_m + m) : m;
  };
  if (!o.ncpa_zernike_nm.empty()) add_ncpa(zernike_opd_m(o.ncpa_zernike_nm, grid, in.pupil.nominal_diameter_m));
  if (o.ncpa_water_vapour_rms_nm > 0)
    add_ncpa(water_vapour_ncpa(grid, simulated_pupil(in.pupil, in.rotation_deg, grid), in.pupil.nominal_diameter_m,
                               o.ncpa_water_vapour_rms_nm * kMPerNm, o.ncpa_water_vapour_n_zernike, in.atmosphere.L0_m,
                               static_cast<std::uint64_t>(o.ncpa_water_vapour_seed))
                 .opd_m);
  apply_lwe_and_windshake(o, in);
}

}  // namespace srtc::sim
