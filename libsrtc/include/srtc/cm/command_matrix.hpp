#pragma once
// Command matrices (DESIGN.md section 3.7): the modal CM s2m = v2m s2v (n_modes x n_signals) and,
// on request, the zonal CM s2c = m2c s2m (n_act x n_signals), float32 for upload, with the
// provenance the controller and the file writers need. Modal gains are NOT part of the CM: the
// controller applies them.
#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/geometry/misregistration.hpp"

namespace srtc::cm {

enum class CmKind {
  kModal,  ///< s2m: rows are M4 modes.
  kZonal,  ///< s2c = m2c s2m: rows are M4 actuators (metres of surface per signal unit).
};
std::string_view to_string(CmKind kind);
bool parse(std::string_view text, CmKind& kind);
std::vector<std::string_view> enum_names(CmKind);

struct CommandMatrix {
  /// n_modes (modal) or n_act (zonal) rows x n_signals columns, float32.
  Eigen::MatrixXf data;
  CmKind kind = CmKind::kModal;
  double rotation_deg = 0.0;                   ///< Pupil rotation the CM was made for [deg].
  geometry::Misregistration misregistration;   ///< M4 mis-registration it was made for.
  double alpha = 0.0;                          ///< Reconstructor regularisation factor.
  double alpha_f = 0.0;                        ///< Fitting regularisation factor.
  int n_modes = 0;                             ///< Controlled modes.
  fitting::FittingMode fitting_mode = fitting::FittingMode::kFast;  ///< Mis-registration handling (text only in files).
  /// Pupil of the IM (text only in files).
  calibration::CalibrationPupil calibration_pupil = calibration::CalibrationPupil::kEnvelope;
  std::string config_hash;                     ///< Hash of the configuration of the calibration.
  std::string srtc_version;                    ///< srtc version that computed it.
  /// Angle-table CMs (calibration_pupil "table"): the table and the entries whose interpolated IM
  /// made the reconstructor; table_hash is empty for other CMs.
  std::string table_hash;
  double table_lo_deg = 0.0, table_hi_deg = 0.0;  ///< Bracketing entries (domain angles) [deg].
  double table_weight = 0.0;                      ///< IM = (1 - w) E(lo) + w E(hi).
  double table_domain_deg = 0.0;                  ///< The CM angle mapped into the domain [deg].
  bool table_mirrored = false;                    ///< The mirrored entries were used.

  Eigen::Index rows() const { return data.rows(); }
  Eigen::Index n_signals() const { return data.cols(); }
};

/// Throws ConfigError (CLI exit code 3) when a file's provenance hash does not match the
/// configuration's: "<what> was computed for configuration <got>, this configuration is <expected>".
void check_provenance(const std::string& what, const std::string& expected_hash, const std::string& got_hash);

/// A zonal CM s2c = m2c s2m (what a zonal RTC uploads) back in modes for a modal controller:
/// s2m = argmin ||m2c s2m - s2c||_F = (m2c^T m2c)^-1 m2c^T s2c (normal equations in double; m2c
/// must have full column rank), with the relative residual ||m2c s2m - s2c||_F / ||s2c||_F.
/// s2c: n_act x n_signals, m2c: n_act x n_modes. A zonal CM not in the span of m2c (residual above
/// kZonalSpanTolerance) is refused (ConfigError): the modal loop would not apply the CM given.
/// what names the CM in the messages. Not for the real-time path.
inline constexpr double kZonalSpanTolerance = 1e-4;  ///< float32 round-off of s2c is ~1e-7 relative.
struct ModalFromZonal {
  Eigen::MatrixXf s2m;       ///< n_modes x n_signals.
  double residual = 0.0;     ///< Relative residual of the fit.
};
ModalFromZonal modal_from_zonal(const std::string& what, const Eigen::MatrixXf& s2c, const Eigen::MatrixXf& m2c);

}  // namespace srtc::cm
