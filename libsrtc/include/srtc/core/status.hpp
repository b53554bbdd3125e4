#pragma once
// Outcome of a numerical computation (Eigen-style info()), returned in a Report rather than
// thrown: the caller decides whether an ill-conditioned system is acceptable.
#include <string>
#include <string_view>

namespace srtc {

enum class Status {
  kNotRun,          ///< Nothing computed yet: the default of every report (never reads as success).
  kSuccess,         ///< Computed as asked.
  kIllConditioned,  ///< Computed, but the condition number is beyond the documented limit.
  kNumericalIssue,  ///< A factorisation failed (not positive definite, NaN in the input, ...).
  kNoConvergence,   ///< An iterative method stopped before its tolerance.
  kInvalidInput,    ///< The inputs were rejected before computing.
};

std::string_view to_string(Status status) noexcept;

/// Status + message + timing of one computation. Stages extend it with their own figures. A
/// default-constructed report is kNotRun (ok() false): the function that fills it sets kSuccess
/// once it has computed, so a report nobody filled cannot pass for a success.
struct Report {
  Status status = Status::kNotRun;
  std::string message;       ///< Human-readable explanation, empty on plain success.
  double wall_time_s = 0.0;  ///< Wall-clock time of the computation.
  bool ok() const noexcept { return status == Status::kSuccess || status == Status::kIllConditioned; }
};

}  // namespace srtc
