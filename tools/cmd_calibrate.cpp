// `srtc calibrate CONFIG --out DIR`: everything that does not depend on the pupil angle: the PWFS
// interaction matrix of the VDM (on the pupil envelope by default, or on the actual pupil at an
// angle with --pupil actual --rotation-deg R), the MMSE reconstructor, the force-aware KL basis
// of M4 and the fitting cache Q = G^-1 m2c^T; written to DIR/calibration.h5 with provenance.
#include <filesystem>
#include <Eigen/Core>
#include <cmath>
#include <algorithm>
#include <iostream>
#include <optional>

#include "cli_common.hpp"
#include "srtc/basis/kl_basis.hpp"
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
#include "srtc/io/m4_files.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

/// Kolmogorov exponent of the zenith scaling r0(z) = r0 cos(z)^(3/5).
constexpr double kR0ZenithExponent = 3.0 / 5.0;
/// Two pupil maps are the same (6-fold symmetry check) when they differ by less than this
/// transmission anywhere (sampling round-off of the analytic coverage).
constexpr double kSymmetryTolerance = 1e-9;

struct CalibrateArgs {
  std::string config_path, out_dir, pupil = "";
  std::optional<double> rotation_deg;
  std::string imat_cache;  ///< Folder of `srtc imat` results to reuse (imat-<hash>.h5).
};

Eigen::VectorXd flat(const geometry::Map& m) { return Eigen::Map<const Eigen::VectorXd>(m.data(), m.size()); }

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
    if (r.provenance().config_hash != hash) return std::nullopt;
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
  const double r0_los_m = config.atmosphere.r0_zenith_m() *
                          std::pow(std::cos(config.atmosphere.zenith_deg * M_PI / 180.0), kR0ZenithExponent);
  t.reset();
  const reconstruction::Reconstructor rec =
      reconstruction::compute_mmse(im.v2s, wfs.noise_variance(), positions, wfs_grid.subaperture_m(),
                                   config.reconstruction, r0_los_m, config.atmosphere.L0_m);
  const double t_rec = t.elapsed_s();
  if (!rec.report.ok()) throw NumericalError("reconstructor: " + rec.report.message);

  // (3) Force-aware KL basis of M4 in the M4 frame (pupil rotation 0, actual pupil).
  geometry::PupilOptions pupil0_options = config.pupil;
  pupil0_options.rotation_deg = 0.0;
  const geometry::ElPupil pupil0(pupil0_options);
  const geometry::Map w0 = pupil0.sample(grid);
  const dm::M4 m4 = io::load_m4(config.m4, std::filesystem::path(args.config_path).parent_path().string());
  const Eigen::SparseMatrix<double> c2p0 = m4.c2p(grid, 0.0, {});
  t.reset();
  basis::KlInputs kin{c2p0, grid, w0, pupil0.petal_labels(grid), m4.stiffness_n_per_m()};
  const basis::ModalBasis kl = basis::compute_kl_basis(kin, r0_los_m, config.atmosphere.L0_m, config.basis);
  const double t_basis = t.elapsed_s();
  if (!kl.report.ok()) throw NumericalError("modal basis: " + kl.report.message);

  // (4) Fitting cache. The G of the registered M4 is averaged over the 6 rotations when the
  // sampled pupil is itself 6-fold symmetric (libsrtc/doc/fitting.md).
  std::vector<std::vector<int>> symmetry;
  if (m4.n_petals() == 6 && config.m4.positions_fits.empty() &&
      (pupil0.rotated(60.0).sample(grid) - w0).abs().maxCoeff() < kSymmetryTolerance)
    for (int k = 0; k < 6; ++k) symmetry.push_back(m4.rotation_permutation(k));
  cm::Calibration cal;
  cal.s2v = rec.s2v;
  cal.m2c = kl.m2c;
  cal.lambda = kl.variance_m2;
  // A mode with no turbulent variance cannot be regularised by Lambda^-1: floor it at the
  // smallest positive variance (such modes are invisible in the pupil anyway).
  const double floor = (cal.lambda.array() > 0).any() ? (cal.lambda.array() > 0).select(cal.lambda.array(), INFINITY).minCoeff() : 1.0;
  cal.lambda = cal.lambda.cwiseMax(floor);
  {
    Eigen::SparseMatrix<double> v2p_valid = vdm.v2p();
    std::vector<Eigen::Triplet<double>> tr;
    for (size_t j = 0; j < im.kept.size(); ++j)
      for (Eigen::SparseMatrix<double>::InnerIterator it(v2p_valid, im.kept[j]); it; ++it)
        tr.emplace_back(it.row(), static_cast<int>(j), it.value());
    cal.v2p.resize(v2p_valid.rows(), static_cast<Eigen::Index>(im.kept.size()));
    cal.v2p.setFromTriplets(tr.begin(), tr.end());
  }
  cal.pupil_grid = grid;
  cal.alpha = config.reconstruction.alpha;
  cal.calibration_pupil = std::string(calibration::to_string(config.calibration.pupil));
  cal.calibration_rotation_deg = config.calibration.rotation_deg;
  cal.config_hash = hash;
  t.reset();
  fitting::FittingReport fit_report;
  cal.fitting = fitting::build_fitting_cache(c2p0, flat(w0), cal.m2c, cal.lambda, config.fitting, &fit_report, symmetry);
  const double t_fit = t.elapsed_s();

  io::CalibrationExtras extras;
  extras.v2s = im.v2s;
  extras.vdm_kept = im.kept;
  extras.valid_subapertures = wfs.valid_subapertures().cast<double>();
  extras.reference = im.reference;
  const io::Provenance prov = io::make_provenance(
      hash, {{"alpha", std::to_string(cal.alpha)},
             {"alpha_f", std::to_string(config.fitting.alpha_f)},
             {"calibration_pupil", cal.calibration_pupil},
             {"calibration_rotation_deg", std::to_string(cal.calibration_rotation_deg)},
             {"fitting_symmetrised", symmetry.empty() ? "no" : "yes"},
             {"full_config_hash", io::config_hash(config)}});
  io::write_calibration(args.out_dir, cal, prov, extras);

  if (global.json) {
    std::cout << "{\"calibration\": \"" << cli::json_escape(args.out_dir) << "\", \"config_hash\": \"" << hash
              << "\", \"n_signals\": " << cal.n_signals() << ", \"n_vdm\": " << cal.n_vdm()
              << ", \"n_act\": " << cal.n_act() << ", \"n_modes\": " << cal.n_modes()
              << ", \"rcond_g\": " << fit_report.rcond << ", \"time_im_s\": " << t_im
              << ", \"time_reconstructor_s\": " << t_rec << ", \"time_basis_s\": " << t_basis
              << ", \"time_fitting_s\": " << t_fit << ", \"time_total_s\": " << total.elapsed_s() << "}\n";
  } else {
    std::cout << "calibration written to " << args.out_dir << " (config hash " << hash << ")\n"
              << "  IM " << im.v2s.rows() << " signals x " << im.v2s.cols() << " VDM actuators, pupil "
              << cal.calibration_pupil << " [" << t_im << " s]\n"
              << "  reconstructor alpha " << cal.alpha << " [" << t_rec << " s]\n"
              << "  basis " << cal.n_modes() << " modes of " << cal.n_act() << " actuators [" << t_basis << " s]\n"
              << "  fitting alpha_f " << config.fitting.alpha_f << ", rcond(G) " << fit_report.rcond
              << (symmetry.empty() ? "" : ", G averaged over the 6 rotations") << " [" << t_fit << " s]\n";
  }
  return fit_report.ok() ? cli::kExitOk : cli::kExitNumerical;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<CalibrateArgs>();
  auto* cmd = app.add_subcommand("calibrate", "Compute and store everything that does not depend on the pupil angle");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--out", args->out_dir, "Calibration directory to write")->required();
  cmd->add_option("--pupil", args->pupil, "IM pupil: envelope (rotation-invariant, default) or actual");
  cmd->add_option("--rotation-deg", args->rotation_deg, "Pupil angle of an actual-pupil calibration [deg]");
  cmd->add_option("--imat-cache", args->imat_cache,
                  "Folder of `srtc imat` results: reuse its IM when it was made for the same pupil, wfs, vdm and calibration sections");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_calibrate(*args, global); }); });
});

}  // namespace
