#pragma once
// Command matrices (DESIGN.md section 3.7): the modal CM s2m = v2m s2v (n_modes x n_signals) and,
// on request, the zonal CM s2c = m2c s2m (n_act x n_signals), float32 for upload, with the
// provenance the controller and the file writers need. Modal gains are NOT part of the CM: the
// controller applies them.
#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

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
  std::string fitting_mode = "fast";           ///< "fast" or "exact" (mis-registration handling).
  std::string calibration_pupil = "envelope";  ///< Pupil of the IM: "envelope" or "actual".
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

}  // namespace srtc::cm
