#include "srtc/io/provenance.hpp"

#include "srtc/core/version.hpp"

namespace srtc::io {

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
