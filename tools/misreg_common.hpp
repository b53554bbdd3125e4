#pragma once
// What `srtc measure-imat` and `srtc misreg` share: the synthetic modal-IM model of a calibration
// directory (misreg::Identifier) and the measured-IM FITS file (libsrtc/doc/file_formats.md).
#include <memory>
#include <string>
#include <vector>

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

/// The on-disk cache of the identification's sensitivities (`srtc misreg --sensitivity-cache DIR`):
///   DIR/misreg-sens-<key>.h5,  key = FNV-1a 64 of (a format tag, D(at) of the modes as float64
///   bytes, the mode indices, the linearisation point at, the finite-difference step)
/// D(at) costs one model evaluation (the build costs 11) and depends on everything the
/// sensitivities do (the calibration's v2s and v2p, the M4 model at the pupil angle, the basis,
/// the pupil weight, the VDM-fit ridge), so any change of those, of the mode set or of the step
/// gives another key and a new build. A file of the key is used when it holds the same modes,
/// point and step and shapes that fit (Identifier::set_sensitivities); a stale, unreadable or
/// inconsistent one is rebuilt and overwritten. Written atomically (Hdf5Writer).
struct SensitivityCache {
  std::string path;               ///< The file ("" when dir is "").
  std::string outcome = "off";    ///< "off" (no dir), "read" or "built".
  double time_s = 0.0;            ///< The whole step: D(at), the read or the build and the write.
  double build_s = 0.0;           ///< The build alone (0 when read).
};
/// Fills id's sensitivity cache for (modes, at) from dir, or builds and writes them there.
/// dir "": nothing (identify() builds them in memory). Throws IoError when dir cannot be
/// created or written.
SensitivityCache prepare_sensitivities(misreg::Identifier& id, const std::vector<int>& modes,
                                       const geometry::Misregistration& at, const std::string& dir);

/// The measured-IM file: primary float32 image n_signals x n_modes, extension MODES (1 x n_modes,
/// the calibration's mode indices), optional NOISEVAR (n_signals x n_modes, float64), header
/// ROTDEG (pupil angle of the measurement, extra to pupil.rotation_deg) and provenance; optional
/// OPTGAIN (1 x n_modes, float64: each mode's optical gain of a measurement on a residual against a
/// flat wavefront; written when `optical_gains` is not empty, not read back by srtc misreg).
struct MeasuredImFile {
  misreg::MeasuredIm im;
  double rotation_deg = 0.0;
  bool has_rotation = false;
  std::string config_hash;
};
void write_measured_im(const std::string& path, const misreg::MeasuredIm& im, double rotation_deg,
                       const io::FitsHeader& extra, const std::string& config_hash,
                       const Eigen::VectorXd& optical_gains = Eigen::VectorXd());
MeasuredImFile read_measured_im(const std::string& path);

}  // namespace srtc::cli
