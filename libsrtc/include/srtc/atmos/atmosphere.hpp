#pragma once
// The turbulent atmosphere of the validation loop: ESO 35-layer profiles (or fewer equivalent
// layers), zenith scaling, frozen flow of per-layer von Karman strip screens (no periodic
// wrap-around, sub-pixel shifts by bilinear interpolation), summed into the turbulent OPD [m]
// on the pupil grid (SCAO on axis: the layers only move with the wind).
// Derivations and conventions: libsrtc/doc/atmosphere.md.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "srtc/atmos/phase_screen.hpp"
#include "srtc/atmos/profile.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/worker_pool.hpp"
#include "srtc/geometry/grid.hpp"

namespace srtc::atmos {

struct AtmosphereOptions {
  /// ESO-258292 profile: median, q1, q2, q3 or q4.
  ProfileName profile = ProfileName::kMedian;
  /// r0 at 500 nm at zenith [m]; 0 = the profile's own value (median 0.157, Q1 0.234, Q2 0.178,
  /// Q3 0.139, Q4 0.097).
  double r0_m = 0.0;
  /// Outer scale [m] (ESO-258292 Armazones median).
  double L0_m = 25.0;
  /// Zenith angle [deg]: r0 cos(z)^(3/5), heights h / cos(z).
  double zenith_deg = 30.0;
  /// Multiply the base wind speeds by the profile's factor (median 1.052, Q1 0.925, Q2 0.968,
  /// Q3 1.079, Q4 1.370). COMPASS uses the base column unscaled (false).
  bool scale_wind = true;
  /// Number of layers; fewer than 35 compresses to equivalent layers (profile.hpp).
  int n_layers = 35;
  /// Wind directions [deg, counter-clockwise from +x, direction of motion]: empty = the METIS
  /// table's, one value = all layers, or one per layer (after compression).
  std::vector<double> wind_directions_deg = {};
  /// Wind speeds [m/s]: empty = the profile's, one value = all layers, or one per layer.
  std::vector<double> wind_speeds_m_s = {};
  /// Random seed (layer i uses a stream derived from seed and i).
  int seed = 1234;
  /// Screen extension stencil: number of complete previous rows.
  int stencil_full_rows = 2;
  /// Deepest stencil row [m] (sparse rows at full_rows * 2^k pixels up to this distance).
  double stencil_depth_m = 25.0;

  template <class V>
  void visit_fields(V& v) {
    v.field("profile", profile, "ESO-258292 35-layer profile: median, q1, q2, q3, q4.");
    v.field("r0_m", r0_m, "r0 at 500 nm at zenith [m]; 0 = the profile's value (median 0.157).");
    v.field("L0_m", L0_m, "Von Karman outer scale [m].");
    v.field("zenith_deg", zenith_deg, "Zenith angle [deg]: r0 cos(z)^(3/5), heights h/cos(z).");
    v.field("scale_wind", scale_wind, "Multiply base wind speeds by the profile's wind factor (median 1.052).");
    v.field("n_layers", n_layers, "Number of layers (< 35: compressed equivalent layers).");
    v.field("wind_directions_deg", wind_directions_deg, "Wind directions [deg]: empty = table, 1 value = all, or one per layer.");
    v.field("wind_speeds_m_s", wind_speeds_m_s, "Wind speeds [m/s]: empty = profile, 1 value = all, or one per layer.");
    v.field("seed", seed, "Random seed of the phase screens.");
    v.field("stencil_full_rows", stencil_full_rows, "Screen extension: complete previous rows in the stencil.");
    v.field("stencil_depth_m", stencil_depth_m, "Screen extension: deepest (sparse) stencil row [m].");
  }
  void validate(Problems& problems, const std::string& path) const;

  /// r0 at 500 nm at zenith actually used [m] (r0_m or the profile's).
  double r0_zenith_m() const;
  /// The layers after profile selection, wind scaling, compression, zenith scaling and the
  /// wind overrides (throws InvalidArgument on invalid options).
  std::vector<Layer> layers() const;
};

class Atmosphere {
 public:
  /// Builds one strip screen per layer covering `grid` for any wind direction. frame_period_s:
  /// the time step of advance().
  Atmosphere(const AtmosphereOptions& options, const geometry::SquareGrid& grid, double frame_period_s);

  const AtmosphereOptions& options() const { return options_; }
  const geometry::SquareGrid& grid() const { return grid_; }
  const std::vector<Layer>& layers() const { return layers_; }
  /// r0 at 500 nm along the line of sight (zenith angle applied) [m].
  double r0_m() const { return r0_m_; }
  double frame_period_s() const { return dt_s_; }
  long frame() const { return frame_; }
  double time_s() const { return frame_ * dt_s_; }

  /// Moves every layer by v dt, drawing new screen rows as needed. noexcept, no allocation.
  void advance() noexcept;
  /// Turbulent OPD [m] on the grid, summed over layers: out(iy, ix). out must be n x n
  /// (resized otherwise, which allocates). Real-time safe when sized.
  void opd(geometry::Map& out) const noexcept;
  /// The same on the workers of `pool` (nullptr: this thread): the pixels are split into
  /// kPixelChunks fixed ranges, each pixel sums its layers in the same order as opd(out), so the
  /// result is bit-identical to it for any pool. Allocation-free when out is sized.
  void opd(geometry::Map& out, WorkerPool* pool) const noexcept;
  geometry::Map opd() const;
  /// Pixel ranges of opd(out, pool).
  static constexpr int kPixelChunks = 8;
  /// OPD of layer i alone [m].
  void layer_opd(int i, geometry::Map& out) const noexcept;

 private:
  struct LayerState {
    std::unique_ptr<InfinitePhaseScreen> screen;
    double opd_per_rad = 0.0;    // 500 nm / 2 pi
    double shift_px_per_s = 0.0; // v / pixel
    Eigen::ArrayXd u0;           // row coordinate of each pupil pixel at t = 0 [px]
    Eigen::ArrayXi col;          // column index (floor) of each pupil pixel
    Eigen::ArrayXd col_frac;     // column fraction
    double u_min = 0.0;          // smallest u0
    mutable std::vector<const double*> rows;  // row pointers of the current window (scratch)
  };
  void ensure_rows(LayerState& l) noexcept;
  void accumulate(const LayerState& l, geometry::Map& out) const noexcept;
  /// Resolves the row pointers of the layer's current window (once per frame).
  void resolve_rows(const LayerState& l) const noexcept;
  /// Adds the layer to out over pixels [p0, p1) (rows resolved).
  void accumulate_range(const LayerState& l, double* out, Eigen::Index p0, Eigen::Index p1) const noexcept;

  AtmosphereOptions options_;
  geometry::SquareGrid grid_;
  double dt_s_;
  std::vector<Layer> layers_;
  double r0_m_ = 0.0;
  long frame_ = 0;
  std::shared_ptr<const ScreenExtension> model_;
  std::vector<LayerState> states_;
};

}  // namespace srtc::atmos
