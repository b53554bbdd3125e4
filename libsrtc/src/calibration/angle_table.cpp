// Actual-pupil calibration tables (srtc/calibration/angle_table.hpp, libsrtc/doc/angle_table.md).
#include "srtc/calibration/angle_table.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::calibration {
namespace {

/// Angles at which the sampled pupil's symmetries are checked (none special for the grid).
constexpr double kTestAnglesDeg[] = {0.0, 7.3, 23.9};
/// An angle within this of a domain bound or a table entry counts as on it [deg].
constexpr double kAngleTolerance_deg = 1e-9;

geometry::Map flip_y(const geometry::Map& m) { return m.colwise().reverse(); }

std::string deg_text(double d) { return value_text(d) + " deg"; }

}  // namespace

AngleSymmetry detect_symmetry(const geometry::PupilOptions& pupil0, const geometry::SquareGrid& grid,
                              const wfs::PyramidOptions& wfs, double tolerance) {
  AngleSymmetry s;
  const geometry::ElPupil base(pupil0);
  for (double t : kTestAnglesDeg) {
    const geometry::Map p = base.rotated(t).sample(grid);
    s.max_periodic_error = std::max(s.max_periodic_error, (base.rotated(t + 60.0).sample(grid) - p).abs().maxCoeff());
    s.max_mirror_error = std::max(s.max_mirror_error, (base.rotated(-t).sample(grid) - flip_y(p)).abs().maxCoeff());
  }
  const bool periodic = s.max_periodic_error < tolerance;
  const bool pupil_mirror = s.max_mirror_error < tolerance;
  bool shifts = false;
  for (double v : wfs.face_shifts_px) shifts = shifts || v != 0.0;
  s.period_deg = periodic ? 60.0 : 360.0;
  s.mirror = pupil_mirror && !shifts;
  if (periodic && s.mirror) {
    s.message = "the pupil is 6-fold and mirror symmetric: the table covers [0, 30] deg";
  } else {
    std::string why;
    if (!periodic) why += "the pupil is not 6-fold symmetric (max difference " + value_text(s.max_periodic_error) + ")";
    if (!pupil_mirror)
      why += std::string(why.empty() ? "" : "; ") + "the pupil is not mirror symmetric (max difference " +
             value_text(s.max_mirror_error) + ")";
    if (pupil_mirror && shifts) why += std::string(why.empty() ? "" : "; ") + "wfs.face_shifts_px breaks the mirror symmetry";
    s.message = why + " (missing segments or unequal spiders?): the table domain widens to [0, " +
                value_text(s.domain_hi_deg()) + ") deg";
  }
  return s;
}

DomainAngle to_domain(double theta_deg, const AngleSymmetry& symmetry) {
  if (!std::isfinite(theta_deg))
    throw InvalidArgument(expected_got("pupil angle", "a finite number of degrees", value_text(theta_deg)));
  const double period = symmetry.period_deg;
  double phi = std::fmod(theta_deg, period);
  if (phi < 0) phi += period;
  if (phi >= period - kAngleTolerance_deg) phi = 0.0;
  DomainAngle d{phi, false};
  if (symmetry.mirror && phi > 0.5 * period) d = {period - phi, true};
  return d;
}

std::vector<double> table_angles(double start_deg, double stop_deg, double step_deg, const AngleSymmetry& symmetry,
                                 int max_entries) {
  if (!std::isfinite(start_deg) || !std::isfinite(stop_deg) || !std::isfinite(step_deg))
    throw InvalidArgument(expected_got("angle table START:STOP:STEP", "finite numbers",
                                       value_text(start_deg) + ":" + value_text(stop_deg) + ":" + value_text(step_deg)));
  if (!(step_deg > 0.0)) throw InvalidArgument(expected_got("angle table STEP", "> 0 deg", deg_text(step_deg)));
  if (stop_deg < start_deg)
    throw InvalidArgument(expected_got("angle table STOP", ">= START (" + deg_text(start_deg) + ")", deg_text(stop_deg)));
  const double hi = symmetry.domain_hi_deg();
  if (start_deg < -kAngleTolerance_deg || stop_deg > hi + kAngleTolerance_deg)
    throw InvalidArgument(expected_got("angle table " + value_text(start_deg) + ":" + value_text(stop_deg),
                                       "inside the fundamental domain [0, " + value_text(hi) + "] deg",
                                       "a range outside it", symmetry.message));
  const double count = std::floor((stop_deg - start_deg) / step_deg + 1e-9) + 1.0;
  if (count > max_entries)
    throw InvalidArgument(expected_got("angle table entries", "<= " + std::to_string(max_entries),
                                       value_text(count), "use a larger STEP"));
  std::vector<double> out;
  for (long k = 0; k < static_cast<long>(count); ++k) out.push_back(start_deg + k * step_deg);
  return out;
}

Bracket bracket(const std::vector<double>& angles, double angle_deg) {
  if (angles.empty()) throw InvalidArgument("angle table: no entries");
  if (!(angle_deg >= angles.front() - kAngleTolerance_deg && angle_deg <= angles.back() + kAngleTolerance_deg))
    throw InvalidArgument(expected_got("domain angle " + deg_text(angle_deg),
                                       "inside the table [" + value_text(angles.front()) + ", " +
                                           value_text(angles.back()) + "] deg",
                                       "outside", "extend the table with srtc calibrate --angle-table"));
  if (angles.size() == 1) return {0, 0, 0.0};
  const auto it = std::upper_bound(angles.begin(), angles.end(), angle_deg);
  int hi = static_cast<int>(it - angles.begin());
  hi = std::clamp(hi, 1, static_cast<int>(angles.size()) - 1);
  const int lo = hi - 1;
  const double w = std::clamp((angle_deg - angles[lo]) / (angles[hi] - angles[lo]), 0.0, 1.0);
  return {lo, hi, w};
}

int nearest(const std::vector<double>& angles, double angle_deg) {
  const Bracket b = bracket(angles, angle_deg);
  return b.weight <= 0.5 ? b.lo : b.hi;
}

geometry::Map table_union_pupil(const geometry::PupilOptions& pupil0, const geometry::SquareGrid& grid,
                                const AngleSymmetry& symmetry, double sampling_deg) {
  if (!(sampling_deg > 0.0)) throw InvalidArgument(expected_got("union sampling", "> 0 deg", deg_text(sampling_deg)));
  const geometry::ElPupil base(pupil0);
  geometry::Map u = geometry::Map::Zero(grid.n, grid.n);
  const int n = static_cast<int>(std::ceil(symmetry.period_deg / sampling_deg - 1e-9));
  for (int k = 0; k < n; ++k) u = u.max(base.rotated(k * symmetry.period_deg / n).sample_envelope(grid));
  if (symmetry.mirror) u = u.max(flip_y(u));
  return u;
}

MirrorMap make_mirror_map(const wfs::BoolMap& valid, wfs::SignalType signal, const std::vector<int>& vdm_grid_indices,
                          int n_side) {
  const int ns = static_cast<int>(valid.rows());
  if (valid.cols() != ns) throw DimensionMismatch("valid subapertures: expected a square map");
  std::vector<int> vi;  // valid subaperture indices iy + ns ix, increasing
  std::vector<int> pos(static_cast<std::size_t>(ns) * ns, -1);
  for (int ix = 0; ix < ns; ++ix)
    for (int iy = 0; iy < ns; ++iy)
      if (valid(iy, ix)) {
        pos[iy + static_cast<std::size_t>(ns) * ix] = static_cast<int>(vi.size());
        vi.push_back(iy + ns * ix);
      }
  const int nv = static_cast<int>(vi.size());
  std::vector<int> partner(nv);
  for (int v = 0; v < nv; ++v) {
    const int iy = vi[v] % ns, ix = vi[v] / ns;
    const int m = pos[(ns - 1 - iy) + static_cast<std::size_t>(ns) * ix];
    if (m < 0)
      throw InvalidArgument(expected_got("valid subapertures", "mirror-symmetric (y -> -y)",
                                         "subaperture (iy " + std::to_string(iy) + ", ix " + std::to_string(ix) +
                                             ") valid without its mirror image"));
    partner[v] = m;
  }
  MirrorMap map;
  const int blocks = signal == wfs::SignalType::kSlopes ? 2 : 4;
  map.signal.resize(static_cast<std::size_t>(blocks) * nv);
  map.sign.resize(blocks * nv);
  // Full frame: quadrants 1..4 = top-right, top-left, bottom-left, bottom-right; y -> -y swaps top and bottom.
  constexpr int kQuadrantMirror[4] = {3, 2, 1, 0};
  for (int b = 0; b < blocks; ++b)
    for (int v = 0; v < nv; ++v) {
      const int src_block = signal == wfs::SignalType::kSlopes ? b : kQuadrantMirror[b];
      map.signal[b * nv + v] = src_block * nv + partner[v];
      map.sign[b * nv + v] = (signal == wfs::SignalType::kSlopes && b == 1) ? -1.0 : 1.0;
    }
  std::map<int, int> col;
  for (std::size_t j = 0; j < vdm_grid_indices.size(); ++j) col[vdm_grid_indices[j]] = static_cast<int>(j);
  map.vdm.resize(vdm_grid_indices.size());
  for (std::size_t j = 0; j < vdm_grid_indices.size(); ++j) {
    const int g = vdm_grid_indices[j], iy = g % n_side, ix = g / n_side;
    const auto it = col.find((n_side - 1 - iy) + n_side * ix);
    if (it == col.end())
      throw InvalidArgument(expected_got("VDM actuator set", "mirror-symmetric (y -> -y)",
                                         "actuator (iy " + std::to_string(iy) + ", ix " + std::to_string(ix) +
                                             ") without its mirror image"));
    map.vdm[j] = it->second;
  }
  return map;
}

TableEntry mirrored(const TableEntry& e, const MirrorMap& map) {
  const Eigen::Index m = e.v2s.rows(), n = e.v2s.cols();
  if (static_cast<Eigen::Index>(map.signal.size()) != m || static_cast<Eigen::Index>(map.vdm.size()) != n ||
      e.noise_variance.size() != m || e.reference.size() != m)
    throw DimensionMismatch(expected_got("mirrored table entry", std::to_string(map.signal.size()) + " signals x " +
                                                                     std::to_string(map.vdm.size()) + " VDM actuators",
                                         std::to_string(m) + " x " + std::to_string(n)));
  TableEntry out;
  out.angle_deg = -e.angle_deg;
  out.report = e.report;
  out.v2s.resize(m, n);
  linalg::prefer_huge_pages(out.v2s.data(), sizeof(float) * static_cast<std::size_t>(out.v2s.size()));
  for (Eigen::Index j = 0; j < n; ++j) {
    const auto src = e.v2s.col(map.vdm[j]);
    auto dst = out.v2s.col(j);
    for (Eigen::Index r = 0; r < m; ++r) dst[r] = map.sign[r] * src[map.signal[r]];
  }
  out.noise_variance.resize(m);
  out.reference.resize(m);
  for (Eigen::Index r = 0; r < m; ++r) {
    out.noise_variance[r] = e.noise_variance[map.signal[r]];
    out.reference[r] = map.sign[r] * e.reference[map.signal[r]];
  }
  return out;
}

TableEntry interpolate(const TableEntry& a, const TableEntry& b, double weight) {
  if (a.v2s.rows() != b.v2s.rows() || a.v2s.cols() != b.v2s.cols() || a.noise_variance.size() != b.noise_variance.size() ||
      a.reference.size() != b.reference.size())
    throw DimensionMismatch(expected_got("table entries to interpolate", "the same shapes",
                                         std::to_string(a.v2s.rows()) + " x " + std::to_string(a.v2s.cols()) + " and " +
                                             std::to_string(b.v2s.rows()) + " x " + std::to_string(b.v2s.cols())));
  if (!(weight >= 0.0 && weight <= 1.0))
    throw InvalidArgument(expected_got("interpolation weight", "in [0, 1]", value_text(weight)));
  TableEntry out;
  out.angle_deg = (1.0 - weight) * a.angle_deg + weight * b.angle_deg;
  const float wa = static_cast<float>(1.0 - weight), wb = static_cast<float>(weight);
  out.v2s.resize(a.v2s.rows(), a.v2s.cols());
  linalg::prefer_huge_pages(out.v2s.data(), sizeof(float) * static_cast<std::size_t>(out.v2s.size()));
  out.v2s = wa * a.v2s + wb * b.v2s;
  out.noise_variance = (1.0 - weight) * a.noise_variance + weight * b.noise_variance;
  out.reference = (1.0 - weight) * a.reference + weight * b.reference;
  return out;
}

namespace {
/// The double-precision IM columns of an entry (what compute_table_entry stores as float32; the
/// symmetry check compares these, so that its figures are not floored by the storage precision).
Eigen::MatrixXd entry_columns(const geometry::PupilOptions& pupil0, double angle_deg, const geometry::WfsGrid& grid,
                              const wfs::PyramidOptions& wfs_options, const wfs::BoolMap& valid,
                              const dm::VirtualDm& vdm, const std::vector<int>& columns, const ImOptions& options) {
  if (!std::isfinite(angle_deg)) throw InvalidArgument(expected_got("table entry angle", "finite", value_text(angle_deg)));
  const geometry::Map pupil = geometry::ElPupil(pupil0).rotated(angle_deg).sample(grid.pupil_grid());
  wfs::PyramidWfs w(pupil, wfs_options);
  w.set_valid_subapertures(valid);
  return interaction_columns(w, vdm, columns, options).v2s;
}
}  // namespace

TableEntry compute_table_entry(const geometry::PupilOptions& pupil0, double angle_deg, const geometry::WfsGrid& grid,
                               const wfs::PyramidOptions& wfs_options, const wfs::BoolMap& valid,
                               const dm::VirtualDm& vdm, const std::vector<int>& columns, const ImOptions& options,
                               const ProgressFn& progress) {
  if (!std::isfinite(angle_deg)) throw InvalidArgument(expected_got("table entry angle", "finite", value_text(angle_deg)));
  const geometry::Map pupil = geometry::ElPupil(pupil0).rotated(angle_deg).sample(grid.pupil_grid());
  wfs::PyramidWfs w(pupil, wfs_options);
  w.set_valid_subapertures(valid);
  TableEntry e;
  e.angle_deg = angle_deg;
  ImColumns im = interaction_columns(w, vdm, columns, options, progress);
  e.v2s = im.v2s.cast<float>();
  e.noise_variance = w.noise_variance();
  e.reference = w.reference_signals();
  e.report = std::move(im.report);
  e.report.n_valid_actuators = vdm.n_valid();
  return e;
}

SymmetryCheck check_im_symmetry(const geometry::PupilOptions& pupil0, double theta_deg, const geometry::WfsGrid& grid,
                                const wfs::PyramidOptions& wfs_options, const wfs::BoolMap& valid,
                                const dm::VirtualDm& vdm, const std::vector<int>& columns, const AngleSymmetry& symmetry,
                                const ImOptions& options, int n_check_columns) {
  SymmetryCheck out;
  if (columns.empty()) return out;
  std::mt19937 rng(12345);
  std::vector<int> pick;  // positions in `columns`
  std::uniform_int_distribution<int> dist(0, static_cast<int>(columns.size()) - 1);
  for (int i = 0; i < std::min<int>(n_check_columns, static_cast<int>(columns.size())); ++i) pick.push_back(dist(rng));
  std::vector<int> sel;
  for (int p : pick) sel.push_back(columns[p]);
  out.n_columns = static_cast<int>(sel.size());
  const Eigen::MatrixXd a = entry_columns(pupil0, theta_deg, grid, wfs_options, valid, vdm, sel, options);
  auto rel = [](const Eigen::MatrixXd& x, const Eigen::MatrixXd& ref) { return (x - ref).norm() / ref.norm(); };
  if (symmetry.period_deg < 360.0) {
    const Eigen::MatrixXd b = entry_columns(pupil0, theta_deg + symmetry.period_deg, grid, wfs_options, valid, vdm, sel, options);
    out.periodic_relative = rel(b, a);
  }
  if (symmetry.mirror) {
    std::vector<int> grid_idx(columns.size());
    for (std::size_t j = 0; j < columns.size(); ++j) grid_idx[j] = vdm.valid_indices()[columns[j]];
    const MirrorMap map = make_mirror_map(valid, wfs_options.signal, grid_idx, vdm.n_side());
    std::vector<int> partners;
    for (int p : pick) partners.push_back(columns[map.vdm[p]]);
    const Eigen::MatrixXd m = entry_columns(pupil0, -theta_deg, grid, wfs_options, valid, vdm, partners, options);
    // Column i of G(-theta) for actuator partner(p_i) = M applied to column i of G(theta).
    Eigen::MatrixXd expect(a.rows(), a.cols());
    for (Eigen::Index r = 0; r < a.rows(); ++r) expect.row(r) = map.sign[r] * a.row(map.signal[r]);
    out.mirror_relative = rel(m, expect);
  }
  return out;
}

}  // namespace srtc::calibration
