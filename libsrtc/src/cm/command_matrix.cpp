// Command-matrix kinds and provenance checks (srtc/cm/command_matrix.hpp).
#include "srtc/cm/command_matrix.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <limits>

#include "srtc/core/error.hpp"
#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"

namespace srtc::cm {
namespace {
constexpr EnumName<CmKind> kKindNames[] = {{CmKind::kModal, "modal"}, {CmKind::kZonal, "zonal"}};
}

std::string_view to_string(CmKind kind) { return enum_to_string(kind, kKindNames); }
bool parse(std::string_view text, CmKind& kind) { return enum_parse(text, kind, kKindNames); }
std::vector<std::string_view> enum_names(CmKind) { return enum_names_of(kKindNames); }

void check_provenance(const std::string& what, const std::string& expected_hash, const std::string& got_hash) {
  if (expected_hash != got_hash)
    throw ConfigError(what + " was computed for configuration hash '" + got_hash + "', this configuration has '" +
                      expected_hash + "' (hint: recompute it with `srtc calibrate` for this configuration)");
}

ModalFromZonal modal_from_zonal(const std::string& what, const Eigen::MatrixXf& s2c, const Eigen::MatrixXf& m2c) {
  if (m2c.rows() != s2c.rows())
    throw IoError(expected_got(what + " (zonal CM s2c)", std::to_string(m2c.rows()) + " rows (the actuators of m2c)",
                               std::to_string(s2c.rows())));
  const Eigen::MatrixXd m = m2c.cast<double>();
  const Eigen::MatrixXd z = s2c.cast<double>();
  const Eigen::LDLT<Eigen::MatrixXd> normal((m.transpose() * m).eval());
  if (normal.info() != Eigen::Success || !normal.isPositive())
    throw NumericalError(what + ": m2c^T m2c is not positive definite: the zonal CM cannot be expressed in modes");
  const Eigen::MatrixXd s2m = normal.solve(m.transpose() * z);
  ModalFromZonal out;
  out.residual = (m * s2m - z).norm() / std::max(z.norm(), std::numeric_limits<double>::min());
  if (!(out.residual <= kZonalSpanTolerance))
    throw ConfigError(expected_got(what + " (zonal CM s2c)", "s2c = m2c s2m, in the span of m2c (relative residual <= " +
                                                                value_text(kZonalSpanTolerance) + ")",
                                   "relative residual " + value_text(out.residual),
                                   "validate the modal CM written with the same m2c"));
  out.s2m = s2m.cast<float>();
  return out;
}

}  // namespace srtc::cm
