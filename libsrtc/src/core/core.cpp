#include <ctime>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/status.hpp"
#include "srtc/core/version.hpp"
#include "srtc/core/version_config.hpp"

namespace srtc {

std::string expected_got(const std::string& what, const std::string& expected, const std::string& got,
                         const std::string& hint) {
  std::string msg = what + ": expected " + expected + ", got " + got;
  if (!hint.empty()) msg += " (" + hint + ")";
  return msg;
}

std::string_view to_string(Status status) noexcept {
  switch (status) {
    case Status::kNotRun: return "not_run";
    case Status::kSuccess: return "success";
    case Status::kIllConditioned: return "ill_conditioned";
    case Status::kNumericalIssue: return "numerical_issue";
    case Status::kNoConvergence: return "no_convergence";
    case Status::kInvalidInput: return "invalid_input";
  }
  return "unknown";
}

std::string Problems::to_string() const {
  std::string out;
  for (const auto& p : items_) out += p.to_string() + "\n";
  return out;
}

void Problems::throw_if_any(const std::string& context) const {
  if (items_.empty()) return;
  std::string msg = context + ": " + std::to_string(items_.size()) + " problem" + (items_.size() > 1 ? "s" : "") + "\n";
  for (const auto& p : items_) msg += "  " + p.to_string() + "\n";
  if (!msg.empty() && msg.back() == '\n') msg.pop_back();
  throw ConfigError(msg);
}

std::string version() { return SRTC_VERSION_STRING; }
std::string git_revision() { return SRTC_GIT_REVISION_STRING; }

std::string utc_now_iso8601() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace srtc
