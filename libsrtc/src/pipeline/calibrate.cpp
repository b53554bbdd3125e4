#include "srtc/pipeline/calibrate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <limits>
#include <map>
#include <optional>
#include <utility>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/imat_cache.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/parallel/ranks.hpp"
#include "srtc/pipeline/imat.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"

namespace srtc::pipeline {
namespace {

Eigen::VectorXd flat(const geometry::Map& m) { return Eigen::Map<const Eigen::VectorXd>(m.data(), m.size()); }

/// FNV-1a 64-bit of bytes, continuing from h (identifies a table's index sets; the file format
/// records its 16 hex digits, so the constants are those of FNV-1a and must not change).
constexpr std::uint64_t kFnvOffset = 1469598103934665603ull, kFnvPrime = 1099511628211ull;
std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t h = kFnvOffset) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * kFnvPrime;
  return h;
}

std::string hex16(std::uint64_t h) {
  char b[17];
  std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(h));
  return b;
}

/// A stage report from a library Report (status, message) with the time and conditioning given. A
/// Report its function never filled (kNotRun) stays "not run", and fails the build.
StageReport stage_of(std::string name, const Report& r, double time_s, double rcond = -1.0) {
  StageReport s;
  s.name = std::move(name);
  s.status = r.status;
  s.message = r.status == Status::kNotRun ? "not run (its report was never filled)" : r.message;
  s.time_s = time_s;
  s.rcond = rcond;
  return s;
}

StageReport success(std::string name, double time_s, std::string message = "") {
  StageReport s;
  s.name = std::move(name);
  s.status = Status::kSuccess;
  s.message = std::move(message);
  s.time_s = time_s;
  return s;
}

std::string hash_or_default(const io::Config& config, const std::string& hash) {
  return hash.empty() ? io::calibration_hash(config) : hash;
}

/// VDM actuator positions of the columns [m] (n x 2), for the prior of the reconstructor.
Eigen::MatrixX2d column_positions(const dm::VirtualDm& vdm, const std::vector<int>& columns) {
  Eigen::MatrixX2d positions(static_cast<Eigen::Index>(columns.size()), 2);
  for (std::size_t j = 0; j < columns.size(); ++j)
    positions.row(static_cast<Eigen::Index>(j)) = vdm.position_m(columns[j]).transpose();
  return positions;
}

}  // namespace

bool BuildReport::ok() const noexcept {
  for (const auto& s : stages)
    if (!s.ok()) return false;
  return !stages.empty();
}

StageReport BuildReport::stage(std::string_view name) const {
  for (const auto& s : stages)
    if (s.name == name) return s;
  StageReport none;
  none.name = std::string(name);
  return none;
}

void CalibrateOptions::validate(Problems& problems, std::string_view prefix) const {
  if (!imat_cache_dir.empty() && std::filesystem::exists(imat_cache_dir) && !std::filesystem::is_directory(imat_cache_dir))
    problems.add(std::string(prefix) + ".imat_cache_dir", imat_cache_dir, "a folder (of `srtc imat` results)");
}

double r0_line_of_sight_m(const atmos::AtmosphereOptions& atmosphere) {
  return atmos::r0_at_zenith(atmosphere.r0_zenith_m(), atmosphere.zenith_deg);
}

Eigen::VectorXd floor_modal_variance(const Eigen::VectorXd& variance_m2) {
  const auto positive = variance_m2.array() > 0;
  const double floor =
      positive.any() ? positive.select(variance_m2.array(), std::numeric_limits<double>::infinity()).minCoeff() : 1.0;
  return variance_m2.cwiseMax(floor);
}

std::vector<std::vector<int>> fitting_symmetry(const geometry::ElPupil& pupil0, const geometry::SquareGrid& grid,
                                               const dm::M4& m4, bool measured_layout) {
  constexpr int kRotations = 6;
  constexpr double kRotationStepDeg = 360.0 / kRotations;
  std::vector<std::vector<int>> symmetry;
  if (m4.n_petals() != kRotations || measured_layout) return symmetry;
  const geometry::Map w0 = pupil0.sample(grid);
  if (!((pupil0.rotated(kRotationStepDeg).sample(grid) - w0).abs().maxCoeff() < kSymmetryTolerance)) return symmetry;
  for (int k = 0; k < kRotations; ++k) symmetry.push_back(m4.rotation_permutation(k));
  return symmetry;
}

Eigen::SparseMatrix<double> kept_columns(const Eigen::SparseMatrix<double>& v2p, const std::vector<int>& kept) {
  std::vector<Eigen::Triplet<double>> tr;
  for (std::size_t j = 0; j < kept.size(); ++j) {
    if (kept[j] < 0 || kept[j] >= v2p.cols())
      throw DimensionMismatch(expected_got("kept column " + std::to_string(j), "an index in [0, " + std::to_string(v2p.cols()) + ")",
                                           std::to_string(kept[j])));
    for (Eigen::SparseMatrix<double>::InnerIterator it(v2p, kept[j]); it; ++it)
      tr.emplace_back(it.row(), static_cast<int>(j), it.value());
  }
  Eigen::SparseMatrix<double> out(v2p.rows(), static_cast<Eigen::Index>(kept.size()));
  out.setFromTriplets(tr.begin(), tr.end());
  return out;
}

AngleFreePart angle_free_part(const io::Config& config, const std::string& config_dir, const geometry::SquareGrid& grid) {
  AngleFreePart out;
  geometry::PupilOptions pupil0_options = config.pupil;
  pupil0_options.rotation_deg = 0.0;
  const geometry::ElPupil pupil0(pupil0_options);
  const geometry::Map w0 = pupil0.sample(grid);
  const dm::M4 m4 = io::load_m4(config.m4, config_dir);
  const Eigen::SparseMatrix<double> c2p0 = m4.c2p(grid, 0.0, {});
  Timer t;
  basis::KlInputs kin{c2p0, grid, w0, pupil0.petal_labels(grid), m4.stiffness_n_per_m()};
  out.basis = basis::compute_kl_basis(kin, r0_line_of_sight_m(config.atmosphere), config.atmosphere.L0_m, config.basis);
  out.basis_report = stage_of("basis", out.basis.report, t.elapsed_s());
  if (!out.basis.report.ok()) throw NumericalError("modal basis: " + out.basis.report.message);
  // G of the registered M4 averaged over the 6 rotations when the sampled pupil is itself 6-fold
  // symmetric (libsrtc/doc/fitting.md).
  const std::vector<std::vector<int>> symmetry = fitting_symmetry(pupil0, grid, m4, !config.m4.positions_fits.empty());
  out.symmetrised = !symmetry.empty();
  out.lambda = floor_modal_variance(out.basis.variance_m2);
  t.reset();
  fitting::FittingBuild fit = fitting::build_fitting(c2p0, flat(w0), out.basis.m2c, out.lambda, config.fitting, symmetry);
  out.fitting = std::move(fit.cache);
  out.fitting_report = stage_of("fitting", fit.report, t.elapsed_s(), fit.report.rcond);
  return out;
}

namespace {

/// The calibration of the angle-free part and a reconstructor (both paths).
void assemble(const io::Config& config, const AngleFreePart& af, const dm::VirtualDm& vdm, const std::vector<int>& kept,
              const Eigen::MatrixXd& s2v, const geometry::SquareGrid& grid, const std::string& hash,
              CalibrationResult& out) {
  cm::Calibration& cal = out.calibration;
  cal.s2v = s2v;
  cal.m2c = af.basis.m2c;
  cal.lambda = af.lambda;
  cal.v2p = kept_columns(vdm.v2p(), kept);
  cal.pupil_grid = grid;
  cal.alpha = config.reconstruction.alpha;
  cal.calibration_rotation_deg = config.calibration.rotation_deg;
  cal.config_hash = hash;
  cal.fitting = af.fitting;
  out.basis = af.basis;
  out.fitting_symmetrised = af.symmetrised;
  out.report.stages.push_back(af.basis_report);
  out.report.stages.push_back(af.fitting_report);
}

}  // namespace

CalibrationResult calibrate(const io::Config& config, const CalibrateOptions& options) {
  {
    Problems p;
    options.validate(p);
    p.throw_if_any("calibrate options");
  }
  if (config.calibration.pupil == calibration::CalibrationPupil::kTable)
    throw InvalidArgument("pipeline::calibrate: calibration.pupil is table: use plan_angle_table and calibrate_angle_table");
  Timer total;
  CalibrationResult out;
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  const geometry::SquareGrid grid = wfs_grid.pupil_grid();

  // (1) IM of the VDM through the PWFS, (2) MMSE reconstructor.
  const ImBuild built = build_im(config, options.imat_cache_dir, options.progress);
  const wfs::PyramidWfs& wfs = built.wfs;
  const dm::VirtualDm& vdm = built.vdm;
  const calibration::ImResult& im = built.im;
  out.im_from_cache = built.from_cache;
  out.report.stages.push_back(stage_of("im", im.report, built.time_s));
  out.report.stages.back().message = im.report.message.empty() ? im.report.method : im.report.message;
  Timer t;
  const reconstruction::Reconstructor rec =
      reconstruction::compute_mmse(im.v2s, wfs.noise_variance(), column_positions(vdm, im.kept), wfs_grid.subaperture_m(),
                                   config.reconstruction, r0_line_of_sight_m(config.atmosphere), config.atmosphere.L0_m);
  out.report.stages.push_back(stage_of("reconstructor", rec.report, t.elapsed_s(), rec.report.rcond));
  if (!rec.report.ok()) throw NumericalError("reconstructor: " + rec.report.message);

  // (3) Force-aware KL basis of M4, (4) fitting cache.
  const AngleFreePart af = angle_free_part(config, options.config_dir, grid);
  assemble(config, af, vdm, im.kept, rec.s2v, grid, hash_or_default(config, options.calibration_hash), out);
  out.calibration.calibration_pupil = config.calibration.pupil;
  out.extras.v2s = im.v2s;
  out.extras.vdm_kept = im.kept;
  out.extras.valid_subapertures = wfs.valid_subapertures().cast<double>();
  out.extras.reference = im.reference;
  out.report.total_time_s = total.elapsed_s();
  return out;
}

TablePlan plan_angle_table(const io::Config& config_in, const std::string& calibration_hash) {
  io::Config config = config_in;
  config.calibration.pupil = calibration::CalibrationPupil::kTable;
  TablePlan plan;
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  const geometry::SquareGrid grid = wfs_grid.pupil_grid();
  geometry::PupilOptions pupil0 = config.pupil;
  pupil0.rotation_deg = 0.0;
  plan.symmetry = calibration::detect_symmetry(pupil0, grid, config.wfs);
  plan.step_deg = config.calibration.table_step_deg;
  // Automatic stop: the end of the fundamental domain, exclusive without the mirror.
  const double stop = config.calibration.table_stop_deg < 0
                          ? plan.symmetry.domain_hi_deg() - (plan.symmetry.mirror ? 0.0 : plan.step_deg)
                          : config.calibration.table_stop_deg;
  plan.angles_deg = calibration::table_angles(config.calibration.table_start_deg, stop, plan.step_deg, plan.symmetry);

  // Fixed index sets: the union of the pupil envelope over every angle (mirror-symmetrised).
  const geometry::Map union_pupil = calibration::calibration_pupil(config.pupil, wfs_grid, config.calibration);
  {
    wfs::PyramidOptions wo = config.wfs;
    wo.noise.enabled = false;
    const wfs::PyramidWfs w(union_pupil, wo);
    plan.valid = w.valid_subapertures();
    if (plan.symmetry.mirror) plan.valid = plan.valid || wfs::BoolMap(plan.valid.colwise().reverse());
  }
  plan.vdm = std::make_shared<const dm::VirtualDm>(wfs_grid, union_pupil, config.vdm);
  plan.columns.resize(static_cast<std::size_t>(plan.vdm->n_valid()));
  for (int j = 0; j < plan.vdm->n_valid(); ++j) plan.columns[static_cast<std::size_t>(j)] = j;
  plan.grid_indices.assign(plan.vdm->valid_indices().begin(), plan.vdm->valid_indices().end());
  if (plan.symmetry.mirror)  // throws when a set is not mirror-symmetric
    (void)calibration::make_mirror_map(plan.valid, config.wfs.signal, plan.grid_indices, plan.vdm->n_side());
  const std::string hash = hash_or_default(config_in, calibration_hash);
  std::uint64_t h = fnv1a(hash.data(), hash.size());
  const std::vector<unsigned char> mask(plan.valid.data(), plan.valid.data() + plan.valid.size());
  h = fnv1a(mask.data(), mask.size(), h);
  h = fnv1a(plan.grid_indices.data(), plan.grid_indices.size() * sizeof(int), h);
  plan.table_hash = hex16(h);
  return plan;
}

CalibrationResult calibrate_angle_table(const io::Config& config_in, const TablePlan& plan, const std::string& out_dir,
                                        const CalibrateOptions& options, parallel::Ranks* ranks) {
  if (plan.angles_deg.empty() || !plan.vdm) throw InvalidArgument("calibrate_angle_table: an empty plan (call plan_angle_table)");
  Timer total;
  io::Config config = config_in;
  config.calibration.pupil = calibration::CalibrationPupil::kTable;
  CalibrationResult out;
  const bool root = ranks == nullptr || ranks->root();
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  const geometry::SquareGrid grid = wfs_grid.pupil_grid();
  geometry::PupilOptions pupil0 = config.pupil;
  pupil0.rotation_deg = 0.0;
  const dm::VirtualDm& vdm = *plan.vdm;
  const calibration::AngleSymmetry& symmetry = plan.symmetry;
  const io::Provenance entry_prov = io::make_provenance(
      io::config_hash(config), {{"table_hash", plan.table_hash}, {"calibration_pupil", "table"}});

  // IM check of both symmetries on the real system (root rank, a few columns), at an angle
  // between two entries (0.37 of a step: no entry, no symmetry axis).
  constexpr double kCheckOffsetSteps = 0.37;
  calibration::SymmetryCheck check;
  if (root && (symmetry.period_deg < 360.0 || symmetry.mirror))
    check = calibration::check_im_symmetry(pupil0, plan.angles_deg.front() + kCheckOffsetSteps * plan.step_deg, wfs_grid,
                                           config.wfs, plan.valid, vdm, plan.columns, symmetry, config.calibration);

  // Entries: round-robin over the ranks, resumable.
  const int n_angles = static_cast<int>(plan.angles_deg.size());
  std::vector<int> mine;
  if (ranks) {
    mine = ranks->share(n_angles);
  } else {
    for (int i = 0; i < n_angles; ++i) mine.push_back(i);
  }
  int done = 0, skipped = 0;
  double t_entries = 0.0;
  bool ok = true;
  std::exception_ptr error;
  try {
    for (int i : mine) {
      const double angle = plan.angles_deg[static_cast<std::size_t>(i)];
      if (io::table_entry_done(out_dir, angle, plan.table_hash)) {
        ++skipped;
        continue;
      }
      Timer te;
      const double n_mine = static_cast<double>(std::max<std::size_t>(mine.size(), 1));
      const double base = static_cast<double>(done + skipped) / n_mine;
      ProgressFn p;
      if (options.progress)
        p = [&](std::string_view, double f) {
          options.progress("angle table (entry " + std::to_string(i) + ")", base + f / n_mine);
        };
      const calibration::TableEntry e = calibration::compute_table_entry(pupil0, angle, wfs_grid, config.wfs, plan.valid, vdm,
                                                                         plan.columns, config.calibration, p);
      io::write_table_entry(out_dir, e, plan.table_hash, entry_prov);
      t_entries += te.elapsed_s();
      ++done;
    }
  } catch (...) {
    ok = false;
    error = std::current_exception();
  }
  const bool all_ok = ranks ? ranks->all_ok(ok) : ok;
  if (!all_ok) {
    if (!ok) std::rethrow_exception(error);
    throw Error("angle table: another rank failed (see its message); rerun to resume");
  }
  out.table_entries = {done, skipped, done > 0 ? t_entries / done : 0.0};
  out.report.stages.push_back(success("table_entries", t_entries,
                                      std::to_string(done) + " built, " + std::to_string(skipped) + " resumed"));
  if (!root) {
    out.assembled = false;
    out.report.total_time_s = total.elapsed_s();
    return out;
  }

  // Root: the prior, the reconstructor of the first entry, the angle-free part.
  const double r0_los_m = r0_line_of_sight_m(config.atmosphere);
  Timer t;
  const reconstruction::PriorInverse prior = reconstruction::prior_inverse(
      column_positions(vdm, plan.columns), wfs_grid.subaperture_m(), config.reconstruction.prior, r0_los_m, config.atmosphere.L0_m);
  out.report.stages.push_back(stage_of("prior", prior, t.elapsed_s()));
  if (!prior.ok()) throw NumericalError("angle table prior: " + prior.message);
  t.reset();
  const calibration::TableEntry first = io::read_table_entry(out_dir, plan.angles_deg.front(), plan.table_hash);
  const Eigen::MatrixXd first_v2s = first.v2s.cast<double>();
  const reconstruction::Reconstructor rec = reconstruction::compute_mmse_with_prior(
      first_v2s, first.noise_variance, prior.inverse, config.reconstruction.alpha, config.reconstruction.min_rcond);
  out.report.stages.push_back(stage_of("reconstructor", rec.report, t.elapsed_s(), rec.report.rcond));
  if (!rec.report.ok()) throw NumericalError("reconstructor of the first table entry: " + rec.report.message);
  const AngleFreePart af = angle_free_part(config, options.config_dir, grid);
  assemble(config, af, vdm, plan.columns, rec.s2v, grid, hash_or_default(config_in, options.calibration_hash), out);
  out.calibration.calibration_pupil = calibration::CalibrationPupil::kTable;
  out.calibration.calibration_rotation_deg = plan.angles_deg.front();

  io::CalibrationExtras& extras = out.extras;
  extras.v2s = first_v2s;
  extras.vdm_kept = plan.columns;
  extras.valid_subapertures = plan.valid.cast<double>();
  extras.reference = first.reference;
  io::CalibrationExtras::Table tb;
  tb.angles_deg = plan.angles_deg;
  tb.prior_inverse = prior.inverse;
  tb.vdm_grid_indices = plan.grid_indices;
  tb.vdm_n_side = vdm.n_side();
  tb.signal = std::string(wfs::to_string(config.wfs.signal));
  tb.period_deg = symmetry.period_deg;
  tb.mirror = symmetry.mirror;
  tb.step_deg = plan.step_deg;
  tb.hash = plan.table_hash;
  tb.symmetry_message = symmetry.message;
  tb.im_periodic_relative = symmetry.period_deg < 360.0 ? check.periodic_relative : -1.0;
  tb.im_mirror_relative = symmetry.mirror ? check.mirror_relative : -1.0;
  extras.table = tb;
  out.report.total_time_s = total.elapsed_s();
  return out;
}

io::Provenance calibration_provenance(const io::Config& config, const CalibrationResult& result) {
  const cm::Calibration& cal = result.calibration;
  std::map<std::string, std::string> options{{"alpha", io::option_text(cal.alpha)},
                                             {"alpha_f", io::option_text(config.fitting.alpha_f)},
                                             {"calibration_pupil", std::string(calibration::to_string(cal.calibration_pupil))},
                                             {"fitting_symmetrised", result.fitting_symmetrised ? "yes" : "no"}};
  if (result.extras.table)
    options["table_hash"] = result.extras.table->hash;
  else
    options["calibration_rotation_deg"] = io::option_text(cal.calibration_rotation_deg);
  return io::make_provenance(io::config_hash(config), options);
}

void write_calibration(const std::string& dir, const io::Config& config, const CalibrationResult& result) {
  if (!result.assembled) throw InvalidArgument("pipeline::write_calibration: this rank did not assemble the calibration");
  io::write_calibration(dir, result.calibration, calibration_provenance(config, result), result.extras);
}

}  // namespace srtc::pipeline
