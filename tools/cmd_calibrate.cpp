// `srtc calibrate CONFIG --out DIR`: everything that does not depend on the pupil angle: the PWFS
// interaction matrix of the VDM (on the pupil envelope by default, or on the actual pupil at an
// angle with --pupil actual --rotation-deg R), the MMSE reconstructor, the force-aware KL basis
// of M4 and the fitting cache Q = G^-1 m2c^T; written to DIR/calibration.h5 with provenance.
#include <filesystem>
#include <Eigen/Core>
#include <cmath>
#include <algorithm>
#include <iostream>
#include <array>
#include <exception>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <sstream>

#include "cli_common.hpp"
#include "srtc/atmos/von_karman.hpp"
#include "srtc/basis/kl_basis.hpp"
#include "srtc/calibration/angle_table.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/parallel/ranks.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

/// Two pupil maps are the same (6-fold symmetry check) when they differ by less than this
/// transmission anywhere (sampling round-off of the analytic coverage).
constexpr double kSymmetryTolerance = 1e-9;

struct CalibrateArgs {
  std::string config_path, out_dir, pupil = "";
  std::optional<double> rotation_deg;
  std::string imat_cache;  ///< Folder of `srtc imat` results to reuse (imat-<hash>.h5).
  std::string angle_table;  ///< START:STOP:STEP of an actual-pupil angle table (pupil: table).
};

Eigen::VectorXd flat(const geometry::Map& m) { return Eigen::Map<const Eigen::VectorXd>(m.data(), m.size()); }

/// FNV-1a 64-bit of bytes, continuing from h (identifies a table's index sets).
std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

std::string hex16(std::uint64_t h) {
  char b[17];
  std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(h));
  return b;
}

/// The angle-free part every calibration shares: the force-aware KL basis of M4 in the M4 frame
/// (pupil rotation 0, actual pupil), its modal variances (floored) and the fitting cache.
struct AngleFree {
  basis::ModalBasis kl;
  Eigen::VectorXd lambda;
  fitting::FittingCache fitting;
  fitting::FittingReport fit_report;
  bool symmetrised = false;
  double t_basis = 0.0, t_fit = 0.0;
};

AngleFree angle_free_part(const io::Config& config, const std::string& config_path, const geometry::SquareGrid& grid,
                          double r0_los_m) {
  AngleFree out;
  geometry::PupilOptions pupil0_options = config.pupil;
  pupil0_options.rotation_deg = 0.0;
  const geometry::ElPupil pupil0(pupil0_options);
  const geometry::Map w0 = pupil0.sample(grid);
  const dm::M4 m4 = io::load_m4(config.m4, std::filesystem::path(config_path).parent_path().string());
  const Eigen::SparseMatrix<double> c2p0 = m4.c2p(grid, 0.0, {});
  Timer t;
  basis::KlInputs kin{c2p0, grid, w0, pupil0.petal_labels(grid), m4.stiffness_n_per_m()};
  out.kl = basis::compute_kl_basis(kin, r0_los_m, config.atmosphere.L0_m, config.basis);
  out.t_basis = t.elapsed_s();
  if (!out.kl.report.ok()) throw NumericalError("modal basis: " + out.kl.report.message);
  // The G of the registered M4 is averaged over the 6 rotations when the sampled pupil is itself
  // 6-fold symmetric (libsrtc/doc/fitting.md).
  std::vector<std::vector<int>> symmetry;
  if (m4.n_petals() == 6 && config.m4.positions_fits.empty() &&
      (pupil0.rotated(60.0).sample(grid) - w0).abs().maxCoeff() < kSymmetryTolerance)
    for (int k = 0; k < 6; ++k) symmetry.push_back(m4.rotation_permutation(k));
  out.symmetrised = !symmetry.empty();
  out.lambda = out.kl.variance_m2;
  // A mode with no turbulent variance cannot be regularised by Lambda^-1: floor it at the
  // smallest positive variance (such modes are invisible in the pupil anyway).
  const double floor = (out.lambda.array() > 0).any()
                           ? (out.lambda.array() > 0).select(out.lambda.array(), INFINITY).minCoeff()
                           : 1.0;
  out.lambda = out.lambda.cwiseMax(floor);
  t.reset();
  out.fitting = fitting::build_fitting_cache(c2p0, flat(w0), out.kl.m2c, out.lambda, config.fitting, &out.fit_report,
                                             symmetry);
  out.t_fit = t.elapsed_s();
  return out;
}

/// The kept VDM columns' influence functions.
Eigen::SparseMatrix<double> kept_v2p(const dm::VirtualDm& vdm, const std::vector<int>& kept) {
  const Eigen::SparseMatrix<double>& v2p_valid = vdm.v2p();
  std::vector<Eigen::Triplet<double>> tr;
  for (size_t j = 0; j < kept.size(); ++j)
    for (Eigen::SparseMatrix<double>::InnerIterator it(v2p_valid, kept[j]); it; ++it)
      tr.emplace_back(it.row(), static_cast<int>(j), it.value());
  Eigen::SparseMatrix<double> out(v2p_valid.rows(), static_cast<Eigen::Index>(kept.size()));
  out.setFromTriplets(tr.begin(), tr.end());
  return out;
}

double r0_line_of_sight_m(const io::Config& config) {
  return atmos::r0_at_zenith(config.atmosphere.r0_zenith_m(), config.atmosphere.zenith_deg);
}

std::array<double, 3> parse_table_spec(const std::string& text) {
  std::array<double, 3> v{};
  std::stringstream ss(text);
  std::string part;
  int k = 0;
  while (std::getline(ss, part, ':')) {
    if (k >= 3) break;
    try {
      size_t used = 0;
      v[k] = std::stod(part, &used);
      if (used != part.size()) throw std::invalid_argument(part);
    } catch (const std::exception&) {
      throw InvalidArgument("--angle-table: expected START:STOP:STEP in degrees, got '" + text + "'");
    }
    ++k;
  }
  if (k != 3 || std::count(text.begin(), text.end(), ':') != 2)
    throw InvalidArgument("--angle-table: expected START:STOP:STEP in degrees, got '" + text + "'");
  return v;
}

/// `srtc calibrate --angle-table` (or calibration.pupil: table): the actual-pupil IM at every
/// table angle on fixed index sets, spread over the MPI ranks, each entry written atomically and
/// skipped when already there (resume); then rank 0 writes calibration.h5 (angle-free part, the
/// prior C_v^-1, the table's description, and the reconstructor of the first entry).
int run_calibrate_table(const CalibrateArgs& args, cli::GlobalOptions& global, io::Config config,
                        const std::string& hash) {
  Timer total;
  parallel::Ranks& ranks = parallel::Ranks::world();
  const ProgressFn progress = ranks.root() ? cli::make_progress(global) : ProgressFn{};
  config.calibration.pupil = calibration::CalibrationPupil::kTable;
  if (!args.angle_table.empty()) {
    const auto spec = parse_table_spec(args.angle_table);
    config.calibration.table_start_deg = spec[0];
    config.calibration.table_stop_deg = spec[1];
    config.calibration.table_step_deg = spec[2];
  }
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  const geometry::SquareGrid grid = wfs_grid.pupil_grid();
  geometry::PupilOptions pupil0 = config.pupil;
  pupil0.rotation_deg = 0.0;
  const calibration::AngleSymmetry symmetry = calibration::detect_symmetry(pupil0, grid, config.wfs);
  const double stop = config.calibration.table_stop_deg < 0 ? symmetry.domain_hi_deg() - (symmetry.mirror ? 0.0 : config.calibration.table_step_deg)
                                                             : config.calibration.table_stop_deg;
  const std::vector<double> angles =
      calibration::table_angles(config.calibration.table_start_deg, stop, config.calibration.table_step_deg, symmetry);

  // Fixed index sets: the union of the pupil envelope over every angle (mirror-symmetrised).
  const geometry::Map union_pupil = calibration::calibration_pupil(config.pupil, wfs_grid, config.calibration);
  wfs::BoolMap valid;
  {
    wfs::PyramidOptions wo = config.wfs;
    wo.noise.enabled = false;
    const wfs::PyramidWfs w(union_pupil, wo);
    valid = w.valid_subapertures();
    if (symmetry.mirror) valid = valid || wfs::BoolMap(valid.colwise().reverse());
  }
  const dm::VirtualDm vdm(wfs_grid, union_pupil, config.vdm);
  std::vector<int> columns(vdm.n_valid());
  for (int j = 0; j < vdm.n_valid(); ++j) columns[j] = j;
  std::vector<int> grid_indices(vdm.valid_indices().begin(), vdm.valid_indices().end());
  if (symmetry.mirror)  // throws when a set is not mirror-symmetric
    (void)calibration::make_mirror_map(valid, config.wfs.signal, grid_indices, vdm.n_side());
  std::uint64_t h = fnv1a(hash.data(), hash.size());
  {
    std::vector<unsigned char> mask(valid.data(), valid.data() + valid.size());
    h = fnv1a(mask.data(), mask.size(), h);
    h = fnv1a(grid_indices.data(), grid_indices.size() * sizeof(int), h);
  }
  const std::string table_hash = hex16(h);
  const io::Provenance entry_prov = io::make_provenance(io::config_hash(config), {{"table_hash", table_hash},
                                                                                {"calibration_pupil", "table"}});
  if (ranks.root() && !global.json)
    std::cout << "angle table: " << angles.size() << " entries " << angles.front() << ":" << angles.back() << ":"
              << config.calibration.table_step_deg << " deg (" << symmetry.message << "), " << vdm.n_valid()
              << " VDM actuators, " << valid.count() << " valid subapertures, " << ranks.describe()
              << (parallel::Ranks::built_with_mpi() ? "" : " (built without MPI)") << "\n";

  // IM check of both symmetries on the real system (rank 0, a few columns).
  calibration::SymmetryCheck check;
  if (ranks.root() && (symmetry.period_deg < 360.0 || symmetry.mirror))
    check = calibration::check_im_symmetry(pupil0, angles.front() + 0.37 * config.calibration.table_step_deg, wfs_grid,
                                           config.wfs, valid, vdm, columns, symmetry, config.calibration);

  // Entries: round-robin over the ranks, resumable.
  const std::vector<int> mine = ranks.share(static_cast<int>(angles.size()));
  int done = 0, skipped = 0;
  double t_entries = 0.0;
  bool ok = true;
  std::exception_ptr error;
  try {
    for (int i : mine) {
      if (io::table_entry_done(args.out_dir, angles[i], table_hash)) {
        ++skipped;
        continue;
      }
      Timer te;
      const double base = static_cast<double>(done + skipped) / std::max<std::size_t>(mine.size(), 1);
      const double share = 1.0 / std::max<std::size_t>(mine.size(), 1);
      ProgressFn p;
      if (progress)
        p = [&](std::string_view, double f) { progress("angle table (entry " + std::to_string(i) + ")", base + share * f); };
      const calibration::TableEntry e =
          calibration::compute_table_entry(pupil0, angles[i], wfs_grid, config.wfs, valid, vdm, columns, config.calibration, p);
      io::write_table_entry(args.out_dir, e, table_hash, entry_prov);
      t_entries += te.elapsed_s();
      ++done;
    }
  } catch (...) {
    ok = false;
    error = std::current_exception();
  }
  if (!ranks.all_ok(ok)) {
    if (!ok) std::rethrow_exception(error);
    throw Error("angle table: another rank failed (see its message); rerun to resume");
  }
  if (!ranks.root()) return cli::kExitOk;

  // Rank 0: the angle-free part, the prior, the reconstructor of the first entry.
  const double r0_los_m = r0_line_of_sight_m(config);
  Eigen::MatrixX2d positions(columns.size(), 2);
  for (size_t j = 0; j < columns.size(); ++j) positions.row(j) = vdm.position_m(columns[j]).transpose();
  Timer t;
  const reconstruction::PriorInverse prior = reconstruction::prior_inverse(
      positions, wfs_grid.subaperture_m(), config.reconstruction.prior, r0_los_m, config.atmosphere.L0_m);
  if (!prior.ok()) throw NumericalError("angle table prior: " + prior.message);
  const calibration::TableEntry first = io::read_table_entry(args.out_dir, angles.front(), table_hash);
  const Eigen::MatrixXd first_v2s = first.v2s.cast<double>();
  const reconstruction::Reconstructor rec = reconstruction::compute_mmse_with_prior(
      first_v2s, first.noise_variance, prior.inverse, config.reconstruction.alpha, config.reconstruction.min_rcond);
  if (!rec.report.ok()) throw NumericalError("reconstructor of the first table entry: " + rec.report.message);
  const double t_rec = t.elapsed_s();
  const AngleFree af = angle_free_part(config, args.config_path, grid, r0_los_m);

  cm::Calibration cal;
  cal.s2v = rec.s2v;
  cal.m2c = af.kl.m2c;
  cal.lambda = af.lambda;
  cal.v2p = kept_v2p(vdm, columns);
  cal.pupil_grid = grid;
  cal.alpha = config.reconstruction.alpha;
  cal.calibration_pupil = "table";
  cal.calibration_rotation_deg = angles.front();
  cal.config_hash = hash;
  cal.fitting = af.fitting;
  io::CalibrationExtras extras;
  extras.v2s = first_v2s;
  extras.vdm_kept = columns;
  extras.valid_subapertures = valid.cast<double>();
  extras.reference = first.reference;
  io::CalibrationExtras::Table tb;
  tb.angles_deg = angles;
  tb.prior_inverse = prior.inverse;
  tb.vdm_grid_indices = grid_indices;
  tb.vdm_n_side = vdm.n_side();
  tb.signal = std::string(wfs::to_string(config.wfs.signal));
  tb.period_deg = symmetry.period_deg;
  tb.mirror = symmetry.mirror;
  tb.step_deg = config.calibration.table_step_deg;
  tb.hash = table_hash;
  tb.symmetry_message = symmetry.message;
  tb.im_periodic_relative = symmetry.period_deg < 360.0 ? check.periodic_relative : -1.0;
  tb.im_mirror_relative = symmetry.mirror ? check.mirror_relative : -1.0;
  extras.table = tb;
  const io::Provenance prov = io::make_provenance(
      io::config_hash(config), {{"alpha", io::option_text(cal.alpha)},
             {"alpha_f", io::option_text(config.fitting.alpha_f)},
             {"calibration_pupil", "table"},
             {"table_hash", table_hash},
             {"fitting_symmetrised", af.symmetrised ? "yes" : "no"}});
  io::write_calibration(args.out_dir, cal, prov, extras);

  const double per_entry = done > 0 ? t_entries / done : 0.0;
  if (global.json) {
    io::Json j = io::Json::object();
    j["calibration"] = args.out_dir;
    j["config_hash"] = io::config_hash(config);
    j["calibration_hash"] = hash;
    j["calibration_pupil"] = "table";
    j["table_hash"] = table_hash;
    j["n_entries"] = static_cast<double>(angles.size());
    j["entries_built_rank0"] = done;
    j["entries_resumed_rank0"] = skipped;
    j["ranks"] = ranks.size();
    j["time_per_entry_s"] = per_entry;
    j["period_deg"] = symmetry.period_deg;
    j["mirror"] = symmetry.mirror;
    j["im_periodic_relative"] = tb.im_periodic_relative;
    j["im_mirror_relative"] = tb.im_mirror_relative;
    j["n_signals"] = static_cast<double>(cal.n_signals());
    j["n_vdm"] = static_cast<double>(cal.n_vdm());
    j["n_modes"] = static_cast<double>(cal.n_modes());
    j["time_prior_and_first_reconstructor_s"] = t_rec;
    j["time_basis_s"] = af.t_basis;
    j["time_fitting_s"] = af.t_fit;
    j["time_total_s"] = total.elapsed_s();
    std::cout << srtc::io::json_text(j, 2) << "\n";
  } else {
    std::cout << "angle-table calibration written to " << args.out_dir << " (config hash " << hash << ", table "
              << table_hash << ")\n"
              << "  entries: " << done << " built on rank 0, " << skipped << " already there (resumed), "
              << per_entry << " s per entry\n"
              << "  symmetry check of the IM: periodic " << tb.im_periodic_relative << ", mirror "
              << tb.im_mirror_relative << " (relative; -1 = not used)\n"
              << "  prior + first reconstructor [" << t_rec << " s], basis " << cal.n_modes() << " modes ["
              << af.t_basis << " s], fitting [" << af.t_fit << " s], total " << total.elapsed_s() << " s\n";
  }
  return af.fit_report.ok() ? cli::kExitOk : cli::kExitNumerical;
}



/// The IM cached by `srtc imat` in folder `dir` for this configuration, when it is there, was made
/// from the same sections (pupil, wfs, vdm, calibration: the file's provenance hash) and matches the
/// PWFS signals and VDM actuators built here; nothing otherwise (the IM is then computed).
std::optional<calibration::ImResult> cached_im(const std::string& dir, const io::Config& config,
                                               const wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm) {
  if (dir.empty()) return std::nullopt;
  const std::string hash = io::section_hash(config, {"pupil", "wfs", "vdm", "calibration"});
  const std::string path = (std::filesystem::path(dir) / ("imat-" + hash + ".h5")).string();
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    io::Hdf5Reader r(path);
    if (io::stored_section_hash(r, "imat_hash") != hash) return std::nullopt;
    calibration::ImResult im;
    im.v2s = r.read_matrix("v2s");
    const Eigen::VectorXi kept = r.read_vector_int("kept");
    const Eigen::VectorXi vdm_valid = r.read_vector_int("vdm_valid_indices");
    im.column_norms = r.read_vector("column_norms");
    im.reference = r.read_vector("reference");
    const bool same_vdm = vdm_valid.size() == vdm.n_valid() &&
                          std::equal(vdm.valid_indices().begin(), vdm.valid_indices().end(), vdm_valid.data());
    if (im.v2s.rows() != wfs.n_signals() || kept.size() != im.v2s.cols() || !same_vdm) return std::nullopt;
    im.kept.assign(kept.data(), kept.data() + kept.size());
    im.report.method = "cached (" + path + ")";
    return im;
  } catch (const Error&) {
    return std::nullopt;  // unreadable or stale: recompute
  }
}

int run_calibrate(const CalibrateArgs& args, cli::GlobalOptions& global) {
  Timer total;
  io::Config config = io::load_config(args.config_path);
  // The hash of the configuration as written (before the command-line overrides, which are
  // recorded as options), so that `srtc cm CONFIG` finds the same hash.
  const std::string hash = io::calibration_hash(config);
  if (!args.pupil.empty()) {
    if (!calibration::parse(args.pupil, config.calibration.pupil))
      throw InvalidArgument("--pupil: expected envelope or actual, got '" + args.pupil + "'");
  }
  if (args.rotation_deg) config.calibration.rotation_deg = *args.rotation_deg;
  if (!args.angle_table.empty() || config.calibration.pupil == calibration::CalibrationPupil::kTable) {
    if (args.rotation_deg) throw InvalidArgument("--rotation-deg: not used by an angle table (give --angle-table START:STOP:STEP)");
    if (!args.imat_cache.empty() && global.progress) std::cerr << "srtc calibrate: --imat-cache is not used by an angle table\n";
    return run_calibrate_table(args, global, config, hash);
  }
  const ProgressFn progress = cli::make_progress(global);

  // Geometry: the WFS pupil grid serves the VDM, M4 and the fitting.
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  const geometry::SquareGrid grid = wfs_grid.pupil_grid();
  const geometry::Map im_pupil = calibration::calibration_pupil(config.pupil, wfs_grid, config.calibration);

  // (1) IM of the VDM through the PWFS, (2) MMSE reconstructor.
  Timer t;
  wfs::PyramidWfs wfs(im_pupil, config.wfs);
  const dm::VirtualDm vdm(wfs_grid, im_pupil, config.vdm);
  std::optional<calibration::ImResult> reused = cached_im(args.imat_cache, config, wfs, vdm);
  const calibration::ImResult im =
      reused ? std::move(*reused) : calibration::compute_interaction_matrix(wfs, vdm, config.calibration, progress);
  const double t_im = t.elapsed_s();
  Eigen::MatrixX2d positions(im.kept.size(), 2);
  for (size_t j = 0; j < im.kept.size(); ++j) positions.row(j) = vdm.position_m(im.kept[j]).transpose();
  const double r0_los_m = r0_line_of_sight_m(config);
  t.reset();
  const reconstruction::Reconstructor rec =
      reconstruction::compute_mmse(im.v2s, wfs.noise_variance(), positions, wfs_grid.subaperture_m(),
                                   config.reconstruction, r0_los_m, config.atmosphere.L0_m);
  const double t_rec = t.elapsed_s();
  if (!rec.report.ok()) throw NumericalError("reconstructor: " + rec.report.message);

  // (3) Force-aware KL basis of M4, (4) fitting cache.
  const AngleFree af = angle_free_part(config, args.config_path, grid, r0_los_m);
  const double t_basis = af.t_basis, t_fit = af.t_fit;
  const fitting::FittingReport& fit_report = af.fit_report;
  const bool symmetrised = af.symmetrised;
  cm::Calibration cal;
  cal.s2v = rec.s2v;
  cal.m2c = af.kl.m2c;
  cal.lambda = af.lambda;
  cal.v2p = kept_v2p(vdm, im.kept);
  cal.pupil_grid = grid;
  cal.alpha = config.reconstruction.alpha;
  cal.calibration_pupil = std::string(calibration::to_string(config.calibration.pupil));
  cal.calibration_rotation_deg = config.calibration.rotation_deg;
  cal.config_hash = hash;
  cal.fitting = af.fitting;

  io::CalibrationExtras extras;
  extras.v2s = im.v2s;
  extras.vdm_kept = im.kept;
  extras.valid_subapertures = wfs.valid_subapertures().cast<double>();
  extras.reference = im.reference;
  const io::Provenance prov = io::make_provenance(
      io::config_hash(config), {{"alpha", io::option_text(cal.alpha)},
             {"alpha_f", io::option_text(config.fitting.alpha_f)},
             {"calibration_pupil", cal.calibration_pupil},
             {"calibration_rotation_deg", io::option_text(cal.calibration_rotation_deg)},
             {"fitting_symmetrised", symmetrised ? "yes" : "no"}});
  io::write_calibration(args.out_dir, cal, prov, extras);

  if (global.json) {
    io::Json j = io::Json::object();
    j["calibration"] = args.out_dir;
    j["config_hash"] = io::config_hash(config);
    j["calibration_hash"] = hash;
    j["n_signals"] = cal.n_signals();
    j["n_vdm"] = cal.n_vdm();
    j["n_act"] = cal.n_act();
    j["n_modes"] = cal.n_modes();
    j["rcond_g"] = fit_report.rcond;
    j["time_im_s"] = t_im;
    j["time_reconstructor_s"] = t_rec;
    j["time_basis_s"] = t_basis;
    j["time_fitting_s"] = t_fit;
    j["time_total_s"] = total.elapsed_s();
    std::cout << io::json_text(j) << "\n";
  } else {
    std::cout << "calibration written to " << args.out_dir << " (config hash " << hash << ")\n"
              << "  IM " << im.v2s.rows() << " signals x " << im.v2s.cols() << " VDM actuators, pupil "
              << cal.calibration_pupil << " [" << t_im << " s]\n"
              << "  reconstructor alpha " << cal.alpha << " [" << t_rec << " s]\n"
              << "  basis " << cal.n_modes() << " modes of " << cal.n_act() << " actuators [" << t_basis << " s]\n"
              << "  fitting alpha_f " << config.fitting.alpha_f << ", rcond(G) " << fit_report.rcond
              << (symmetrised ? ", G averaged over the 6 rotations" : "") << " [" << t_fit << " s]\n";
  }
  return fit_report.ok() ? cli::kExitOk : cli::kExitNumerical;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<CalibrateArgs>();
  auto* cmd = app.add_subcommand("calibrate", "Compute and store everything that does not depend on the pupil angle");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--out", args->out_dir, "Calibration directory to write")->required();
  cmd->add_option("--pupil", args->pupil, "IM pupil: envelope (rotation-invariant) or actual (default: the configuration's calibration.pupil)");
  cmd->add_option("--rotation-deg", args->rotation_deg,
                  "Pupil angle of an actual-pupil calibration [deg] (default: the configuration's calibration.rotation_deg)");
  cmd->add_option("--angle-table", args->angle_table,
                  "START:STOP:STEP [deg]: an actual-pupil angle table over the fundamental domain (libsrtc/doc/angle_table.md); "
                  "resumes an interrupted build; spreads the entries over the ranks under mpirun")
      ->check(CLI::Validator([](std::string& v) { return cli::angle_problem(v, true, false); }, "", "angle table"));
  cmd->add_option("--imat-cache", args->imat_cache,
                  "Folder of `srtc imat` results: reuse its IM when it was made for the same pupil, wfs, vdm and calibration sections");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_calibrate(*args, global); }); });
});

}  // namespace
