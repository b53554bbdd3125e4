#pragma once
// Calibration directories and CM files (layout documented in libsrtc/doc/readme/cm.md).
//
// Calibration directory DIR (written by `srtc calibrate`, read by `srtc cm` / `srtc validate`):
//   DIR/calibration.h5, root attributes = provenance (srtc_version, git_revision, created_utc,
//   config_hash, option.*) plus alpha, alpha_f, scale_s, rcond_g, calibration_pupil,
//   calibration_rotation_deg, pupil_grid_n, pupil_grid_pixel_m; datasets:
//     s2v (float64, n_vdm x n_signals)    reconstructor
//     m2c (float64, n_act x n_modes)      modal basis
//     lambda (float64, n_modes)           modal variances
//     v2p (CSC sparse, N_pix x n_vdm)     VDM influence functions of the kept actuators
//     q (float32, n_modes x n_act)        fitting cache Q = G^-1 m2c^T
//     penalty (float64, n_modes)          alpha_f s / lambda
//   and, when the calibration stage has them: v2s (float64, n_signals x n_vdm, the IM),
//   vdm_kept (int, n_vdm: indices into VirtualDm::valid_indices()), valid_subapertures
//   (float64 0/1 map, n_sub x n_sub), reference (float64, n_signals).
//
// CM files (by extension):
//   FILE.h5: dataset s2m (modal) or s2c (zonal), float32, rows x n_signals; m2c (float32,
//     n_act x n_modes), each with a `units` attribute; valid_subapertures and reference_signals
//     (when known); root attributes: provenance + kind, rotation_deg, shift_x_m, shift_y_m,
//     misregistration_rotation_deg, magnification_x, magnification_y, alpha, alpha_f, n_modes,
//     fitting_mode, calibration_pupil, calibration_hash and the signal description (n_subapertures,
//     n_signals, signal_order, subaperture_numbering, mode_order, ...).
//   FILE.fits: primary float32 image, NAXIS1 = signals, NAXIS2 = modes (or actuators), keywords
//     CMKIND, ROTATION [deg], SHIFTX, SHIFTY [m], MISROT [deg], MAGX, MAGY, ALPHA, ALPHAF, NMODES,
//     CFGHASH, CALHASH, SRTCVER, FITMODE, CALPUPIL, BUNIT, NSUBAP, NSLOPES, SIGORDER, SUBAPNUM,
//     MODEORD, M2CFILE, M2CHASH (+ the provenance keywords of io/fits.hpp); image extensions
//     VALIDSUB and REFSIG; and FILE_m2c.fits: float32 image NAXIS1 = modes, NAXIS2 = actuators,
//     same keywords with its own BUNIT.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <optional>
#include <string>
#include <vector>

#include "srtc/calibration/angle_table.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/cm/table_reconstructor.hpp"
#include "srtc/cm/command_matrix.hpp"
#include "srtc/io/provenance.hpp"

namespace srtc::io {

/// Optional calibration products stored alongside the angle-independent calibration.
struct CalibrationExtras {
  std::optional<Eigen::MatrixXd> v2s;                 ///< n_signals x n_vdm interaction matrix.
  std::optional<std::vector<int>> vdm_kept;           ///< Kept VDM actuators (indices into valid ones).
  std::optional<Eigen::MatrixXd> valid_subapertures;  ///< 0/1 map of valid subapertures.
  std::optional<Eigen::VectorXd> reference;           ///< Reference (flat-wavefront) signals.
  /// Angle-table calibrations (calibration_pupil "table", libsrtc/doc/angle_table.md): the
  /// entries' domain angles, the prior C_v^-1 of the table's VDM set, the grid indices of its
  /// columns, and what the symmetry check found.
  struct Table {
    std::vector<double> angles_deg;
    Eigen::MatrixXd prior_inverse;
    std::vector<int> vdm_grid_indices;
    int vdm_n_side = 0;
    std::string signal = "slopes";  ///< wfs.signal of the table (mirror map).
    double period_deg = 360.0;
    bool mirror = false;
    double step_deg = 0.0;
    std::string hash;
    std::string symmetry_message;
    double im_periodic_relative = -1.0, im_mirror_relative = -1.0;  ///< check_im_symmetry (-1: not run).
  };
  std::optional<Table> table;
};

struct Config;

/// Hash of the configuration sections a calibration depends on (pupil, wfs, vdm, m4,
/// reconstruction, basis, calibration, fitting, atmosphere): the provenance config_hash of a
/// calibration directory and of its CMs. Changing the name, the M4 mis-registration, the
/// validation options, the atmosphere's random seed or the per-CM fitting choices
/// (misregistration_mode, projector_drop_tolerance, petal_correction) does not invalidate a
/// calibration; changing anything else does.
std::string calibration_hash(const Config& config);

/// Name of the HDF5 file inside a calibration directory.
inline constexpr const char* kCalibrationFile = "calibration.h5";

/// Writes DIR/calibration.h5 (creates DIR; atomic). provenance.config_hash is the full
/// configuration hash (io::config_hash); the calibration hash (calibration.config_hash, the hash of
/// the sections the calibration depends on: io::calibration_hash) goes into the root attribute
/// `calibration_hash`.
void write_calibration(const std::string& dir, const cm::Calibration& calibration, const Provenance& provenance,
                       const CalibrationExtras& extras = {});
class Hdf5Reader;
/// The section hash a file of `srtc calibrate` or `srtc imat` was made for: its root attribute
/// `attribute` ("calibration_hash" in calibration.h5 and table entries, "imat_hash" in imat-*.h5),
/// or, in files written before 2026-12-21 (which stored it as the provenance's config_hash), that.
std::string stored_section_hash(const Hdf5Reader& reader, const std::string& attribute);

/// What read_calibration reads of DIR/calibration.h5 besides the calibration and its provenance.
enum class CalibrationParts {
  kCalibration,  ///< Nothing more: extras stay empty (the optional datasets are not read).
  kNoIm,         ///< The extras but the largest, the IM v2s (n_signals x n_vdm float64: 0.6 GB at
                 ///< full scale), which only the petal correction of envelope calibrations uses.
  kAll,          ///< Every extra.
};

/// A calibration directory as read_calibration reads it.
struct CalibrationFile {
  cm::Calibration calibration;
  CalibrationExtras extras;  ///< What `parts` asked for, each optional dataset when the file has it.
  Provenance provenance;
};

/// Reads DIR/calibration.h5 (IoError naming the file and dataset when anything is missing or
/// inconsistent; the extras read are checked against the calibration's sizes).
CalibrationFile read_calibration(const std::string& dir, CalibrationParts parts = CalibrationParts::kAll);
/// The calibration_pupil attribute of DIR/calibration.h5 (text "envelope", "actual" or "table" in
/// the file), without reading the matrices. IoError for another text.
calibration::CalibrationPupil calibration_pupil_of(const std::string& dir);

/// What a CM file holds besides the CM and m2c, so that the file alone goes from a detector frame
/// to commands (keywords and datasets: libsrtc/doc/file_formats.md, "CM files").
struct CmFileContents {
  /// 0/1 map of the valid subapertures, n_sub x n_sub, map(iy, ix) (as calibration.h5 stores it).
  /// Its count must be n_signals / 2 (slopes) or n_signals / 4 (full_frame).
  std::optional<Eigen::MatrixXd> valid_subapertures;
  /// Reference (flat-wavefront) signals subtracted from the measured ones, n_signals.
  std::optional<Eigen::VectorXd> reference;
  std::string signal = "slopes";            ///< wfs.signal: "slopes" or "full_frame".
  std::string normalisation = "mean_flux";  ///< wfs.normalisation: "mean_flux" or "incident_flux".
  int n_petals = 6;                         ///< Petal pistons at the head of the modal basis.
  /// FITS CMs (read_cm_contents): the m2c file named by M2CFILE and the float32_data_hash of its
  /// data (M2CHASH); empty otherwise. write_cm computes both itself.
  std::string m2c_file, m2c_hash;
};

/// Writes a CM by the extension of path (".fits" or ".h5"; IoError otherwise). m2c (n_act x
/// n_modes) goes into the HDF5 file, or into "<stem>_m2c.fits" next to a FITS CM (which names it
/// and its data hash in M2CFILE / M2CHASH). provenance.config_hash is the full configuration hash
/// (config_hash); cm.config_hash, the calibration's hash, is written as calibration_hash / CALHASH.
/// Both files are written atomically; the m2c file first, so that a CM never names a missing m2c.
void write_cm(const std::string& path, const cm::CommandMatrix& cm, const Eigen::MatrixXd& m2c,
              const Provenance& provenance, const CmFileContents& contents = {});
/// FNV-1a 64 (16 hex digits) of the float32 values of m in row-major order, big-endian: the bytes
/// of the FITS data unit of m as an image (padding excluded); the M2CHASH of a FITS CM. Python:
/// libsrtc/doc/file_formats.md, "CM files".
std::string float32_data_hash(const Eigen::MatrixXf& m);
/// Reads a CM written by write_cm (data and every provenance field). cm.config_hash is the
/// calibration hash (calibration_hash / CALHASH; CFGHASH / config_hash in files written before they
/// were separated).
/// Every number is checked: the CM finite and, when modal, of n_modes rows; the angles, shifts and
/// magnifications finite (magnifications > 0), alpha >= 0 (IoError naming the file and the field).
cm::CommandMatrix read_cm(const std::string& path);
/// The valid-subaperture mask, reference signals, signal type and petal count stored in a CM
/// file (HDF5 datasets / FITS extensions VALIDSUB, REFSIG; keywords SIGTYPE, NPETALS), checked
/// against cm (read_cm of the same file): a 0/1 square mask with n_signals / 2 (or / 4) valid
/// subapertures, n_signals reference values. Absent items stay empty (files of old srtc versions).
CmFileContents read_cm_contents(const std::string& path, const cm::CommandMatrix& cm);
/// The angle table of a table calibration from what read_calibration returned (the entries are
/// read on demand by read_table_entry). Throws IoError naming DIR when it holds no table.
cm::AngleTable angle_table(const std::string& dir, const cm::Calibration& calibration, const CalibrationExtras& extras);
/// Folder of the entries of a table calibration, and the file of the entry at angle_deg.
std::string table_entry_path(const std::string& dir, double angle_deg);
/// Writes one entry atomically (v2s as float32, noise variance and reference as float64) with
/// the table hash and its angle; provenance as for the calibration.
void write_table_entry(const std::string& dir, const calibration::TableEntry& entry, const std::string& table_hash,
                       const Provenance& provenance);
/// True when the entry's file exists, is readable and carries table_hash and angle_deg (a
/// resumed build skips it).
bool table_entry_done(const std::string& dir, double angle_deg, const std::string& table_hash);
/// Reads the entry at angle_deg; IoError naming the file when it is missing, of another table or
/// another angle, or when a matrix is not finite.
calibration::TableEntry read_table_entry(const std::string& dir, double angle_deg, const std::string& table_hash);

/// "<dir>/<stem>_m2c.fits" for a FITS CM path.
std::string m2c_fits_path(const std::string& cm_fits_path);

}  // namespace srtc::io
