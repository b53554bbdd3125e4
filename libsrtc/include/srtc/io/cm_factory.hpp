#pragma once
// The CMs of a calibration directory for one configuration: what `srtc cm` and the Python module's
// CmUpdater share, so that both make the same CM from the same calibration.
//
// From DIR/calibration.h5 (io::read_calibration; the IM only where the petal correction needs it)
// it builds a cm::CmUpdater with the angle model of the configuration's M4 on the unrotated pupil
// (the M4 frame is the pupil at rotation 0), and, as the calibration asks:
//   envelope calibration, fitting.petal_correction != none: the per-angle petal correction
//     (cm/petal_correction.hpp: PWFS of the actual pupil with the calibration's valid subapertures,
//     its IM v2s, the priors of its reconstructor);
//   angle table: the table reconstructor, its MMSE factored at each CM's angle
//     (cm/table_reconstructor.hpp), entries read from DIR on demand.
// A CM angle adds to the configuration's pupil.rotation_deg. The provenance check (the
// calibration's hash against the configuration's, io::calibration_hash) is the caller's: the CLI
// allows --force-foreign.
#include <array>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "srtc/cm/cm_updater.hpp"
#include "srtc/cm/command_matrix.hpp"
#include "srtc/cm/table_reconstructor.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"

namespace srtc::dm {
class M4;
}
namespace srtc::geometry {
class ElPupil;
}

namespace srtc::io {

/// What one CM of a CmFactory used besides the updater: the table entries (angle tables only)
/// and the times of the table's reconstructor at this angle [s].
struct CmMade {
  bool table = false;                        ///< The calibration is an angle table.
  cm::TableUse use;                          ///< Table entries and weight (table only).
  std::optional<Eigen::VectorXd> reference;  ///< Reference signals at the angle (table only).
  double time_table_s = 0.0;                 ///< Factoring the table's MMSE at the angle.
  /// Reading entries, interpolation, normal matrix, Cholesky [s].
  std::array<double, 4> time_table_split_s{};
};

class CmFactory {
 public:
  /// config_dir: the folder of the configuration file (M4 data files are relative to it).
  /// fitting: the configuration's fitting options or a caller's variant (misregistration_mode).
  /// check_calibration, when given, is called on the calibration as soon as it is read, before
  /// anything else is checked or built (the CLI's provenance check: a foreign calibration is
  /// refused as such). Throws IoError when DIR is missing or corrupt, when its pupil grid or its
  /// M4 (rows of m2c) is not the configuration's, or when the petal correction needs an IM that
  /// DIR lacks.
  CmFactory(const Config& config, const std::string& config_dir, const std::string& calibration_dir,
            const fitting::FittingOptions& fitting,
            const std::function<void(const cm::Calibration&)>& check_calibration = {});
  ~CmFactory();
  CmFactory(const CmFactory&) = delete;
  CmFactory& operator=(const CmFactory&) = delete;

  /// The CM for the pupil at rotation_deg (relative to the configuration's pupil.rotation_deg, as
  /// `srtc cm --rotation-deg`) with M4 mis-registered by misreg, into out (CmUpdater::update: the
  /// buffer of out is overwritten in place when it has the size). out.rotation_deg is rotation_deg;
  /// table CMs get their table fields. nearest_only: an angle table's nearest entry alone
  /// (InvalidArgument for another calibration). NumericalError when the table's MMSE fails.
  CmMade make(double rotation_deg, const geometry::Misregistration& misreg, cm::CmKind kind, bool nearest_only,
              cm::CommandMatrix& out);

  /// What the CM file holds besides the CM (mask, reference at the angle, signal description).
  CmFileContents file_contents(const CmMade& made) const;
  /// The provenance options of the CM's file: alpha, alpha_f, calibration_hash, petal_correction.
  std::map<std::string, std::string> provenance_options(const cm::CommandMatrix& cm) const;

  const cm::Calibration& calibration() const { return *calibration_; }
  const CalibrationExtras& extras() const { return extras_; }
  const cm::CmUpdater& updater() const { return *updater_; }
  const cm::TableReconstructor* table() const { return table_.get(); }
  /// The configuration's pupil.rotation_deg, which every CM angle adds to [deg].
  double base_rotation_deg() const { return base_rotation_deg_; }

 private:
  fitting::FittingOptions fitting_;
  std::unique_ptr<cm::Calibration> calibration_;  // the updater keeps references to these three
  CalibrationExtras extras_;
  std::unique_ptr<geometry::ElPupil> pupil0_;
  std::unique_ptr<dm::M4> m4_;
  std::unique_ptr<cm::CmUpdater> updater_;
  std::unique_ptr<cm::TableReconstructor> table_;
  double base_rotation_deg_ = 0.0;
  std::string signal_, normalisation_;
  int n_petals_ = 0;
};

}  // namespace srtc::io
