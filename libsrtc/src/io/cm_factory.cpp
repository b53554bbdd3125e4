// The set-up of CM updates from a calibration directory (srtc/io/cm_factory.hpp), shared by
// `srtc cm` and the Python module.
#include "srtc/io/cm_factory.hpp"

#include <algorithm>
#include <cmath>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/cm/petal_correction.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/io/provenance.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::io {
namespace {

/// Relative tolerance on the calibration's pupil pixel against the configuration's.
constexpr double kGridPixelTolerance = 1e-12;

/// The per-angle petal correction of an envelope calibration (cm/petal_correction.hpp): the PWFS
/// of the actual pupil with the calibration's valid subapertures, its IM v2s, and the priors of
/// its reconstructor (noise variance of the calibration PWFS, alpha, the petal modes' variance).
void enable_petal_correction(const Config& config, const geometry::PupilOptions& pupil0, const cm::Calibration& cal,
                             const CalibrationExtras& extras, cm::CmUpdater& updater) {
  if (!extras.v2s || !extras.valid_subapertures)
    throw IoError(
        "fitting.petal_correction needs the calibration's v2s and valid_subapertures: rerun srtc calibrate "
        "(or set fitting.petal_correction: none)");
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  wfs::BoolMap valid = (extras.valid_subapertures->array() > 0.5);
  wfs::PyramidWfs calib(calibration::calibration_pupil(config.pupil, wfs_grid, config.calibration), config.wfs);
  calib.set_valid_subapertures(valid);
  auto model = std::make_shared<cm::PetalModel>(pupil0, config.wfs, valid, config.vdm.push_amplitude_m,
                                                config.fitting.petal_correction);
  const Eigen::Index n_pet = std::min<Eigen::Index>(model->n_petals(), cal.lambda.size());
  cm::PetalPrior prior{calib.noise_variance(), cal.alpha, cal.lambda.head(n_pet).mean()};
  updater.set_petal_correction(std::move(model), *extras.v2s, std::move(prior));
}

}  // namespace

CmFactory::CmFactory(const Config& config, const std::string& config_dir, const std::string& calibration_dir,
                     const fitting::FittingOptions& fitting,
                     const std::function<void(const cm::Calibration&)>& check_calibration)
    : fitting_(fitting),
      base_rotation_deg_(config.pupil.rotation_deg),
      signal_(wfs::to_string(config.wfs.signal)),
      normalisation_(wfs::to_string(config.wfs.normalisation)),
      n_petals_(config.m4.n_petals) {
  // The IM (0.6 GB at full scale) is read only for the petal correction of an envelope calibration.
  const bool need_im = fitting_.petal_correction != fitting::PetalModes::kNone &&
                       calibration_pupil_of(calibration_dir) == "envelope";
  calibration_ = std::make_unique<cm::Calibration>(read_calibration(calibration_dir, &extras_, nullptr, need_im));
  const cm::Calibration& cal = *calibration_;
  if (check_calibration) check_calibration(cal);

  // The M4 frame is the pupil at rotation 0; the CM angle adds to the configured pupil rotation.
  geometry::PupilOptions pupil0_options = config.pupil;
  pupil0_options.rotation_deg = 0.0;
  pupil0_ = std::make_unique<geometry::ElPupil>(pupil0_options);
  m4_ = std::make_unique<dm::M4>(load_m4(config.m4, config_dir));
  // The calibration's grid and M4 must be this configuration's (its attributes are not hashed).
  const geometry::SquareGrid config_grid = geometry::WfsGrid(config.wfs.grid).pupil_grid();
  if (cal.pupil_grid.n != config_grid.n ||
      !(std::abs(cal.pupil_grid.pixel_m - config_grid.pixel_m) <= kGridPixelTolerance * config_grid.pixel_m))
    throw IoError(expected_got("--calibration " + calibration_dir + " pupil grid",
                               std::to_string(config_grid.n) + " pixels of " + option_text(config_grid.pixel_m) +
                                   " m (the configuration's)",
                               std::to_string(cal.pupil_grid.n) + " pixels of " + option_text(cal.pupil_grid.pixel_m) + " m",
                               "the calibration file was edited or is of another system"));
  if (m4_->n_actuators() != cal.n_act())
    throw IoError(expected_got("--calibration " + calibration_dir + " m2c",
                               std::to_string(m4_->n_actuators()) + " actuator rows (the configuration's M4)",
                               std::to_string(cal.n_act())));
  updater_ = std::make_unique<cm::CmUpdater>(cal, cm::make_angle_model(*m4_, *pupil0_, cal.pupil_grid), fitting_);
  if (fitting_.petal_correction != fitting::PetalModes::kNone && cal.calibration_pupil == "envelope")
    enable_petal_correction(config, pupil0_options, cal, extras_, *updater_);
  // Angle-table calibrations: the reconstructor is solved per angle from the interpolated IM.
  if (cal.calibration_pupil == "table") {
    auto tb = std::make_shared<const cm::AngleTable>(angle_table(calibration_dir, cal, extras_));
    const std::string dir = calibration_dir;
    table_ = std::make_unique<cm::TableReconstructor>(tb, [tb, dir](int i) {
      return read_table_entry(dir, tb->angles_deg[i], tb->hash);
    });
  }
}

CmFactory::~CmFactory() = default;

CmMade CmFactory::make(double rotation_deg, const geometry::Misregistration& misreg, cm::CmKind kind,
                       bool nearest_only, cm::CommandMatrix& out) {
  if (nearest_only && !table_) throw InvalidArgument("--nearest-first: the calibration is not an angle table");
  CmMade made;
  made.table = table_ != nullptr;
  const double total_deg = base_rotation_deg_ + rotation_deg;
  if (table_) {
    // The MMSE factored at this angle; the update solves it for the CM's modes only.
    Timer tt;
    cm::TableFactorization tf = table_->factor_at(total_deg, nearest_only);
    const auto& rep = tf.mmse->report;
    if (!rep.ok()) throw NumericalError("angle-table reconstructor at " + std::to_string(rotation_deg) + " deg: " + rep.message);
    updater_->set_reconstructor(tf.mmse);
    made.use = tf.use;
    made.reference = tf.reference;
    made.time_table_s = tt.elapsed_s();
    made.time_table_split_s = {tf.time_load_s, tf.time_interpolation_s, rep.time_normal_s, rep.time_factor_s};
  }
  updater_->update(total_deg, misreg, kind, out);
  out.rotation_deg = rotation_deg;
  if (table_) {
    out.table_hash = table_->table().hash;
    out.table_lo_deg = made.use.lo_deg;
    out.table_hi_deg = made.use.hi_deg;
    out.table_weight = made.use.weight;
    out.table_domain_deg = made.use.domain_angle_deg;
    out.table_mirrored = made.use.mirrored;
  }
  return made;
}

CmFileContents CmFactory::file_contents(const CmMade& made) const {
  // The file alone goes from a detector frame to commands: mask, reference (the table's at this
  // angle), signal description.
  CmFileContents contents;
  contents.valid_subapertures = extras_.valid_subapertures;
  contents.reference = made.reference ? made.reference : extras_.reference;
  contents.signal = signal_;
  contents.normalisation = normalisation_;
  contents.n_petals = n_petals_;
  return contents;
}

std::map<std::string, std::string> CmFactory::provenance_options(const cm::CommandMatrix& cm) const {
  return {{"alpha", option_text(cm.alpha)},
          {"alpha_f", option_text(cm.alpha_f)},
          {"calibration_hash", calibration_->config_hash},
          {"petal_correction",
           updater_->petal_correction() ? std::string(fitting::to_string(fitting_.petal_correction)) : "none"}};
}

}  // namespace srtc::io
