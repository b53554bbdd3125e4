#include "srtc/pipeline/cm_factory.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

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

namespace srtc::pipeline {
namespace {

/// Relative tolerance on the pupil pixel of the calibration against the configuration's (the
/// value is written with 17 digits: only an edited file or another system differs).
constexpr double kPixelTolerance = 1e-12;

bool petal_correction_wanted(const fitting::FittingOptions& fitting, calibration::CalibrationPupil pupil) {
  return fitting.petal_correction != fitting::PetalModes::kNone && pupil == calibration::CalibrationPupil::kEnvelope;
}

}  // namespace

StoredCalibration read_stored_calibration(const std::string& dir, const fitting::FittingOptions& fitting) {
  StoredCalibration s;
  s.dir = dir;
  // The IM (0.6 GB at full scale) is read only for the petal correction of an envelope calibration.
  const bool need_im = petal_correction_wanted(fitting, io::calibration_pupil_of(dir));
  io::CalibrationFile file =
      io::read_calibration(dir, need_im ? io::CalibrationParts::kAll : io::CalibrationParts::kNoIm);
  s.calibration = std::make_shared<const cm::Calibration>(std::move(file.calibration));
  s.extras = std::move(file.extras);
  return s;
}

CmFactory::CmFactory(const io::Config& config, const std::string& config_dir, StoredCalibration stored,
                     const fitting::FittingOptions& fitting)
    : stored_(std::move(stored)),
      signal_(std::string(wfs::to_string(config.wfs.signal))),
      normalisation_(std::string(wfs::to_string(config.wfs.normalisation))),
      n_petals_(config.m4.n_petals),
      petal_correction_(fitting.petal_correction) {
  if (!stored_.calibration) throw InvalidArgument("CmFactory: no calibration (read_stored_calibration)");
  const cm::Calibration& cal = *stored_.calibration;
  // The M4 frame is the pupil at rotation 0; the CM angle adds to the configured pupil rotation.
  geometry::PupilOptions pupil0_options = config.pupil;
  base_deg_ = pupil0_options.rotation_deg;
  pupil0_options.rotation_deg = 0.0;
  const auto pupil0 = std::make_shared<const geometry::ElPupil>(pupil0_options);
  const auto m4 = std::make_shared<const dm::M4>(io::load_m4(config.m4, config_dir));
  // The calibration's grid and M4 must be this configuration's (its attributes are not hashed).
  const geometry::SquareGrid config_grid = geometry::WfsGrid(config.wfs.grid).pupil_grid();
  if (cal.pupil_grid.n != config_grid.n ||
      !(std::abs(cal.pupil_grid.pixel_m - config_grid.pixel_m) <= kPixelTolerance * config_grid.pixel_m))
    throw IoError(expected_got("--calibration " + stored_.dir + " pupil grid",
                               std::to_string(config_grid.n) + " pixels of " + io::option_text(config_grid.pixel_m) +
                                   " m (the configuration's)",
                               std::to_string(cal.pupil_grid.n) + " pixels of " + io::option_text(cal.pupil_grid.pixel_m) + " m",
                               "the calibration file was edited or is of another system"));
  if (m4->n_actuators() != cal.n_act())
    throw IoError(expected_got("--calibration " + stored_.dir + " m2c",
                               std::to_string(m4->n_actuators()) + " actuator rows (the configuration's M4)",
                               std::to_string(cal.n_act())));
  updater_ = std::make_unique<cm::CmUpdater>(stored_.calibration, cm::make_angle_model(m4, pupil0, cal.pupil_grid), fitting);

  if (petal_correction_wanted(fitting, cal.calibration_pupil)) {
    const io::CalibrationExtras& extras = stored_.extras;
    if (!extras.v2s || !extras.valid_subapertures)
      throw IoError("fitting.petal_correction needs the calibration's v2s and valid_subapertures: rerun srtc calibrate "
                    "(or set fitting.petal_correction: none)");
    const geometry::WfsGrid wfs_grid(config.wfs.grid);
    const wfs::BoolMap valid = (extras.valid_subapertures->array() > 0.5);
    wfs::PyramidWfs calib(calibration::calibration_pupil(config.pupil, wfs_grid, config.calibration), config.wfs);
    calib.set_valid_subapertures(valid);
    auto model = std::make_shared<cm::PetalModel>(pupil0_options, config.wfs, valid, config.vdm.push_amplitude_m,
                                                  fitting.petal_correction);
    const Eigen::Index n_pet = std::min<Eigen::Index>(model->n_petals(), cal.lambda.size());
    cm::PetalPrior prior{calib.noise_variance(), cal.alpha, cal.lambda.head(n_pet).mean()};
    updater_->set_petal_correction(std::move(model), *extras.v2s, std::move(prior));
  }
  // Angle-table calibrations: the reconstructor is solved per angle from the interpolated IM.
  if (cal.calibration_pupil == calibration::CalibrationPupil::kTable) {
    auto tb = std::make_shared<const cm::AngleTable>(io::angle_table(stored_.dir, cal, stored_.extras));
    const std::string dir = stored_.dir;
    table_ = std::make_unique<cm::TableReconstructor>(
        tb, [tb, dir](int i) { return io::read_table_entry(dir, tb->angles_deg[static_cast<std::size_t>(i)], tb->hash); });
  }
}

CmFactory::Result CmFactory::make(double rotation_deg, const geometry::Misregistration& misreg, cm::CmKind kind,
                                  bool nearest_only) {
  cm::CommandMatrix cm;
  Result r = make(rotation_deg, misreg, kind, nearest_only, cm);
  r.cm = std::move(cm);
  return r;
}

CmFactory::Result CmFactory::make(double rotation_deg, const geometry::Misregistration& misreg, cm::CmKind kind,
                                  bool nearest_only, cm::CommandMatrix& out) {
  if (nearest_only && !table_) throw InvalidArgument("nearest entry only: the calibration is not an angle table");
  Result r;
  if (table_) {
    // The MMSE factored at this angle; the update solves it for the CM's modes only.
    Timer tt;
    cm::TableFactorization tf = table_->factor_at(base_deg_ + rotation_deg, nearest_only);
    const auto& rep = tf.mmse->report;
    if (!rep.ok())
      throw NumericalError("angle-table reconstructor at " + std::to_string(rotation_deg) + " deg: " + rep.message);
    updater_->set_reconstructor(tf.mmse);
    r.table_use = tf.use;
    r.reference = tf.reference;
    r.time_table_s = tt.elapsed_s();
    r.time_table_load_s = tf.time_load_s;
    r.time_table_interpolation_s = tf.time_interpolation_s;
    r.time_table_normal_s = rep.time_normal_s;
    r.time_table_cholesky_s = rep.time_factor_s;
  } else {
    r.reference = stored_.extras.reference;
  }
  r.timing = updater_->update(base_deg_ + rotation_deg, misreg, kind, out);
  out.rotation_deg = rotation_deg;
  if (table_) {
    out.table_hash = table_->table().hash;
    out.table_lo_deg = r.table_use.lo_deg;
    out.table_hi_deg = r.table_use.hi_deg;
    out.table_weight = r.table_use.weight;
    out.table_domain_deg = r.table_use.domain_angle_deg;
    out.table_mirrored = r.table_use.mirrored;
  }
  return r;
}

io::CmFileContents CmFactory::file_contents(const Result& made) const {
  // The file alone goes from a detector frame to commands: mask, reference (the table's at this
  // angle), signal description.
  io::CmFileContents contents;
  contents.valid_subapertures = stored_.extras.valid_subapertures;
  contents.reference = made.reference;
  contents.signal = signal_;
  contents.normalisation = normalisation_;
  contents.n_petals = n_petals_;
  return contents;
}

std::map<std::string, std::string> CmFactory::provenance_options(const cm::CommandMatrix& cm) const {
  return {{"alpha", io::option_text(cm.alpha)},
          {"alpha_f", io::option_text(cm.alpha_f)},
          {"calibration_hash", stored_.calibration->config_hash},
          {"petal_correction",
           updater_->petal_correction() ? std::string(fitting::to_string(petal_correction_)) : "none"}};
}

}  // namespace srtc::pipeline
