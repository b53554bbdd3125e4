#pragma once
// What `srtc measure-imat` and `srtc misreg` share: the synthetic modal-IM model of a calibration
// directory (misreg::Identifier) and the measured-IM FITS file (libsrtc/doc/file_formats.md).
#include <memory>
#include <string>

#include "srtc/cm/cm_updater.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/misreg/misreg_identification.hpp"

namespace srtc::cli {

/// A calibration loaded for the identification at one pupil angle.
struct MisregModel {
  io::Config config;
  cm::Calibration calibration;
  io::CalibrationExtras extras;
  std::unique_ptr<dm::M4> m4;              ///< The model M4 (the configuration's m4 section).
  double rotation_deg = 0.0;               ///< Pupil angle of the measurement, extra to pupil.rotation_deg.
  std::unique_ptr<misreg::Identifier> identifier;
  double time_load_s = 0.0;
};

/// Reads CONFIG and DIR (its IM v2s is needed: an actual-pupil or envelope calibration), checks
/// that they belong together (force_foreign: accept another configuration's calibration), and
/// builds the model D(p) at the pupil angle rotation_deg. Throws IoError / ConfigError.
MisregModel load_misreg_model(const std::string& config_path, const std::string& calibration_dir, double rotation_deg,
                              const misreg::IdentificationOptions& options, bool force_foreign);

/// The measured-IM file: primary float32 image n_signals x n_modes, extension MODES (1 x n_modes,
/// the calibration's mode indices), optional NOISEVAR (n_signals x n_modes, float64), header
/// ROTDEG (pupil angle of the measurement, extra to pupil.rotation_deg) and provenance.
struct MeasuredImFile {
  misreg::MeasuredIm im;
  double rotation_deg = 0.0;
  bool has_rotation = false;
  std::string config_hash;
};
void write_measured_im(const std::string& path, const misreg::MeasuredIm& im, double rotation_deg,
                       const io::FitsHeader& extra, const std::string& config_hash);
MeasuredImFile read_measured_im(const std::string& path);

}  // namespace srtc::cli
