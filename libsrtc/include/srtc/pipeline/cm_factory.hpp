#pragma once
// CMs at any pupil angle and M4 mis-registration from a stored calibration (issue 13): what
// `srtc cm`, `srtc pipeline` and the Python module call. The CM formulas are cm::CmUpdater's
// (s2m = Q P(theta) s2v; DESIGN.md section 3.7); this header opens a calibration directory with
// what they need:
//   - the angle model of the configuration's M4 and pupil (the M4 frame is the pupil at rotation
//     0, a CM angle adds to pupil.rotation_deg);
//   - for an envelope calibration with fitting.petal_correction, the per-angle petal correction
//     (cm/petal_correction.hpp: the PWFS of the actual pupil on the calibration's valid
//     subapertures, its IM v2s, the noise variance of the calibration PWFS, alpha and the mean
//     variance of the petal modes as priors);
//   - for an angle table, the reconstructor factored per angle from the interpolated IM
//     (cm/table_reconstructor.hpp).
// Not for the real-time path.
#include <Eigen/Core>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "srtc/cm/cm_updater.hpp"
#include "srtc/cm/table_reconstructor.hpp"
#include "srtc/geometry/misregistration.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"

namespace srtc::pipeline {

/// A calibration directory read for CMs: the calibration (shared with the updater, never copied:
/// GBs at full scale) and its extras; the IM v2s is read only when the petal correction of an
/// envelope calibration needs it (fitting.petal_correction != none).
struct StoredCalibration {
  std::string dir;
  std::shared_ptr<const cm::Calibration> calibration;
  io::CalibrationExtras extras;
};
StoredCalibration read_stored_calibration(const std::string& dir, const fitting::FittingOptions& fitting);

/// The CMs of a stored calibration for config (its M4, pupil and PWFS): the updater and, for an
/// angle table, the table's reconstructor. Throws IoError when the calibration's pupil grid or
/// M4 actuator count is not the configuration's ("the calibration file was edited or is of
/// another system"), or when a petal correction needs an IM the calibration does not store.
/// config_dir: where the configuration's M4 data files are relative to.
class CmFactory {
 public:
  CmFactory(const io::Config& config, const std::string& config_dir, StoredCalibration stored,
            const fitting::FittingOptions& fitting);

  /// One CM and how it was made.
  struct Result {
    cm::CommandMatrix cm;                       ///< rotation_deg: the angle asked (without pupil.rotation_deg).
    cm::UpdateTiming timing;                    ///< The update's.
    std::optional<Eigen::VectorXd> reference;   ///< Reference signals at this angle (angle tables), else the calibration's.
    cm::TableUse table_use;                     ///< Angle tables: the entries used.
    double time_table_s = 0.0;                  ///< Angle tables: factoring the MMSE at this angle.
    double time_table_load_s = 0.0, time_table_interpolation_s = 0.0, time_table_normal_s = 0.0,
           time_table_cholesky_s = 0.0;
  };
  /// The CM for the pupil at pupil.rotation_deg + rotation_deg with M4 mis-registered by misreg.
  /// nearest_only (angle tables): the nearest entry's IM, no interpolation. Throws
  /// NumericalError when the table's MMSE fails at this angle, InvalidArgument for nearest_only
  /// without a table.
  Result make(double rotation_deg, const geometry::Misregistration& misreg, cm::CmKind kind = cm::CmKind::kModal,
              bool nearest_only = false);
  /// The same into out (cm::CmUpdater::update into a buffer: out.data is overwritten in place
  /// when it has the size; what the Python module's zero-copy arrays view); the Result's cm is
  /// left empty.
  Result make(double rotation_deg, const geometry::Misregistration& misreg, cm::CmKind kind, bool nearest_only,
              cm::CommandMatrix& out);
  /// What the CM file holds besides the CM: the mask, the reference at the CM's angle (the
  /// table's, else the calibration's) and the signal description.
  io::CmFileContents file_contents(const Result& made) const;
  /// The provenance options of the CM's file: alpha, alpha_f, calibration_hash, petal_correction.
  std::map<std::string, std::string> provenance_options(const cm::CommandMatrix& cm) const;
  const cm::CmUpdater& updater() const { return *updater_; }
  const cm::TableReconstructor* table() const { return table_.get(); }
  /// The configuration's pupil.rotation_deg, which every CM angle adds to [deg].
  double base_rotation_deg() const { return base_deg_; }

  bool is_table() const { return table_ != nullptr; }
  bool petal_correction() const { return updater_->petal_correction(); }
  const cm::Calibration& calibration() const { return *stored_.calibration; }
  const io::CalibrationExtras& extras() const { return stored_.extras; }

 private:
  StoredCalibration stored_;
  double base_deg_ = 0.0;
  std::string signal_, normalisation_;
  int n_petals_ = 0;
  fitting::PetalModes petal_correction_ = fitting::PetalModes::kNone;
  std::unique_ptr<cm::CmUpdater> updater_;
  std::unique_ptr<cm::TableReconstructor> table_;
};

}  // namespace srtc::pipeline
