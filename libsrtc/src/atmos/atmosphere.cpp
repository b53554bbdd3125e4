#include "srtc/atmos/atmosphere.hpp"

#include <algorithm>
#include <cmath>
#include <random>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"

namespace srtc::atmos {
namespace {
// Largest zenith angle accepted [deg]: beyond it the plane-parallel cos(z) scaling fails.
constexpr double kMaxZenith_deg = 80.0;

int effective_layers(int n_layers) { return std::clamp(n_layers, 1, kEsoLayers); }

void check_per_layer(Problems& p, const std::string& path, const std::vector<double>& v, int n) {
  if (!(v.empty() || v.size() == 1 || static_cast<int>(v.size()) == n))
    p.add(path, std::to_string(v.size()) + " values", "must hold 0, 1 or n_layers (" + std::to_string(n) + ") values");
}

std::uint64_t layer_seed(int seed, int layer) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(layer), 0x5eedu};
  std::uint32_t w[2];
  seq.generate(w, w + 2);
  return (static_cast<std::uint64_t>(w[0]) << 32) | w[1];
}
}  // namespace

void AtmosphereOptions::validate(Problems& p, const std::string& path) const {
  check_min(p, join_path(path, "r0_m"), r0_m, 0.0);
  check_greater(p, join_path(path, "L0_m"), L0_m, 0.0);
  check_range(p, join_path(path, "zenith_deg"), zenith_deg, 0.0, kMaxZenith_deg);
  check_range(p, join_path(path, "n_layers"), n_layers, 1, kEsoLayers);
  const int n = effective_layers(n_layers);
  check_per_layer(p, join_path(path, "wind_directions_deg"), wind_directions_deg, n);
  check_per_layer(p, join_path(path, "wind_speeds_m_s"), wind_speeds_m_s, n);
  for (double v : wind_speeds_m_s) check_min(p, join_path(path, "wind_speeds_m_s"), v, 0.0);
  check_range(p, join_path(path, "stencil_full_rows"), stencil_full_rows, 1, 64);
  check_range(p, join_path(path, "stencil_depth_m"), stencil_depth_m, 0.0, geometry::kMaxSizeM);
  check_range(p, join_path(path, "r0_m"), r0_m, 0.0, 100.0);
  if (!(L0_m <= 1e5)) p.add(join_path(path, "L0_m"), value_text(L0_m), "must be <= 100000 m");
}

double AtmosphereOptions::r0_zenith_m() const { return r0_m > 0.0 ? r0_m : eso_r0_m(profile); }

std::vector<Layer> AtmosphereOptions::layers() const {
  Problems p;
  validate(p, "atmosphere");
  if (!p.empty()) throw InvalidArgument("invalid atmosphere options:\n" + p.to_string());
  auto l = at_zenith_angle(compress_layers(eso_layers(profile, scale_wind), effective_layers(n_layers)), zenith_deg);
  for (std::size_t i = 0; i < l.size(); ++i) {
    if (!wind_directions_deg.empty()) l[i].wind_direction_deg = wind_directions_deg[wind_directions_deg.size() == 1 ? 0 : i];
    if (!wind_speeds_m_s.empty()) l[i].wind_speed_m_s = wind_speeds_m_s[wind_speeds_m_s.size() == 1 ? 0 : i];
  }
  return l;
}

Atmosphere::Atmosphere(const AtmosphereOptions& options, const geometry::SquareGrid& grid, double frame_period_s)
    : options_(options), grid_(grid), dt_s_(frame_period_s) {
  if (grid.n < 2 || !(grid.pixel_m > 0.0))
    throw InvalidArgument(expected_got("Atmosphere grid", "n >= 2 and pixel_m > 0",
                                       std::to_string(grid.n) + ", " + std::to_string(grid.pixel_m)));
  if (!(frame_period_s >= 0.0))
    throw InvalidArgument(expected_got("Atmosphere frame_period_s", ">= 0", std::to_string(frame_period_s)));
  layers_ = options.layers();
  r0_m_ = r0_at_zenith(options.r0_zenith_m(), options.zenith_deg);
  // Every direction fits a strip of half-width R = (n-1)/2 sqrt(2) pixels (the grid's corners).
  const double r_px = 0.5 * (grid.n - 1) * std::sqrt(2.0);
  const int half = static_cast<int>(std::ceil(r_px));
  const int width = 2 * half + 3;  // + interpolation neighbour and margin
  const int depth_px = static_cast<int>(std::ceil(options.stencil_depth_m / grid.pixel_m));
  model_ = std::make_shared<ScreenExtension>(width, grid.pixel_m, options.L0_m, options.stencil_full_rows, depth_px);
  const int n_rows = std::max(model_->depth() + 1, 2 * half + 5) + 1;
  const double k_off = half + 1.0;  // u0 >= 1 at t = 0
  const double c_off = 0.5 * (width - 1);
  const Eigen::Index np = grid.size();
  for (std::size_t i = 0; i < layers_.size(); ++i) {
    const Layer& L = layers_[i];
    if (!(L.cn2_fraction > 0.0)) continue;
    LayerState s;
    const double r0_i = r0_m_ * std::pow(L.cn2_fraction, -3.0 / 5.0);  // r0^(-5/3) = sum_i r0_i^(-5/3)
    s.screen = std::make_unique<InfinitePhaseScreen>(model_, n_rows, r0_i, layer_seed(options.seed, static_cast<int>(i)));
    s.opd_per_rad = units::kR0ReferenceWavelength_m / (2.0 * units::kPi);
    s.shift_px_per_s = L.wind_speed_m_s / grid.pixel_m;
    const double th = units::deg_to_rad(L.wind_direction_deg), c = std::cos(th), sn = std::sin(th);
    s.u0.resize(np);
    s.col.resize(np);
    s.col_frac.resize(np);
    for (int ix = 0; ix < grid.n; ++ix)
      for (int iy = 0; iy < grid.n; ++iy) {
        const double x = grid.x_m(ix) / grid.pixel_m, y = grid.y_m(iy) / grid.pixel_m;
        const Eigen::Index p = grid.index(ix, iy);
        s.u0[p] = x * c + y * sn + k_off;
        const double w = -x * sn + y * c + c_off;
        const double f = std::floor(w);
        s.col[p] = static_cast<int>(f);
        s.col_frac[p] = w - f;
      }
    s.u_min = s.u0.minCoeff();
    s.rows.resize(static_cast<std::size_t>(n_rows));
    states_.push_back(std::move(s));
  }
}

void Atmosphere::ensure_rows(LayerState& l) noexcept {
  const double s = l.shift_px_per_s * time_s();
  const long need = static_cast<long>(std::floor(l.u_min - s));
  while (l.screen->first_row() > need) l.screen->add_row();
}

void Atmosphere::advance() noexcept {
  ++frame_;
  for (auto& l : states_) ensure_rows(l);
}

void Atmosphere::resolve_rows(const LayerState& l) const noexcept {
  // Row pointers of the window, resolved once per frame (not per pixel): rows[i] = row(k0 + i).
  const double s = l.shift_px_per_s * time_s();
  const long k0 = static_cast<long>(std::floor(l.u_min - s));
  for (std::size_t i = 0; i < l.rows.size(); ++i) l.rows[i] = l.screen->row(k0 + static_cast<long>(i));
}

void Atmosphere::accumulate_range(const LayerState& l, double* o, Eigen::Index p0, Eigen::Index p1) const noexcept {
  const double s = l.shift_px_per_s * time_s();
  const double scale = l.opd_per_rad;
  const long k0 = static_cast<long>(std::floor(l.u_min - s));
  const std::size_t nr = l.rows.size();
  for (Eigen::Index p = p0; p < p1; ++p) {
    const double ku = l.u0[p] - s;
    const double fk = std::floor(ku);
    const double a = ku - fk;
    const std::size_t k = std::min(static_cast<std::size_t>(static_cast<long>(fk) - k0), nr - 2);
    const double* r0 = l.rows[k];
    const double* r1 = l.rows[k + 1];
    const int c = l.col[p];
    const double b = l.col_frac[p];
    const double v = (1.0 - a) * ((1.0 - b) * r0[c] + b * r0[c + 1]) + a * ((1.0 - b) * r1[c] + b * r1[c + 1]);
    o[p] += scale * v;
  }
}

void Atmosphere::accumulate(const LayerState& l, geometry::Map& out) const noexcept {
  resolve_rows(l);
  accumulate_range(l, out.data(), 0, l.u0.size());
}

void Atmosphere::opd(geometry::Map& out) const noexcept {
  if (out.rows() != grid_.n || out.cols() != grid_.n) out.resize(grid_.n, grid_.n);
  out.setZero();
  for (const auto& l : states_) accumulate(l, out);
}

void Atmosphere::opd(geometry::Map& out, WorkerPool* pool) const noexcept {
  if (!pool || pool->size() == 1) {
    opd(out);
    return;
  }
  if (out.rows() != grid_.n || out.cols() != grid_.n) out.resize(grid_.n, grid_.n);
  out.setZero();
  for (const auto& l : states_) resolve_rows(l);
  const Eigen::Index n = out.size();
  double* o = out.data();
  auto task = [&](int c, int) {
    const Eigen::Index p0 = c * n / kPixelChunks, p1 = (c + 1) * n / kPixelChunks;
    for (const auto& l : states_) accumulate_range(l, o, p0, p1);  // each pixel: the layers in order
  };
  pool->run(kPixelChunks, task);
}

geometry::Map Atmosphere::opd() const {
  geometry::Map out(grid_.n, grid_.n);
  opd(out);
  return out;
}

void Atmosphere::layer_opd(int i, geometry::Map& out) const noexcept {
  if (out.rows() != grid_.n || out.cols() != grid_.n) out.resize(grid_.n, grid_.n);
  out.setZero();
  if (i >= 0 && i < static_cast<int>(states_.size())) accumulate(states_[static_cast<std::size_t>(i)], out);
}

}  // namespace srtc::atmos
