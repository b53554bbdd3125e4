#include "srtc/io/provenance.hpp"

#include <charconv>
#include <cmath>

#include "srtc/core/version.hpp"

namespace srtc::io {

std::string option_text(double value) {
  if (std::isnan(value)) return "nan";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  char buf[64];  // the shortest round-trip form of a double needs at most 24 characters
  const auto res = std::to_chars(buf, buf + sizeof buf, value);
  return std::string(buf, res.ptr);
}

Provenance make_provenance(const std::string& config_hash, std::map<std::string, std::string> options) {
  Provenance p;
  p.srtc_version = srtc::version();
  p.git_revision = srtc::git_revision();
  p.created_utc = srtc::utc_now_iso8601();
  p.config_hash = config_hash;
  p.options = std::move(options);
  return p;
}

}  // namespace srtc::io
