#pragma once
// Provenance carried by every file srtc writes (DESIGN.md section 1): srtc version, git
// revision, creation time (UTC, ISO 8601), hash of the normalised configuration, and the
// options that produced the file. HDF5 stores them as root attributes, FITS as header keywords.
#include <map>
#include <string>

namespace srtc::io {

struct Provenance {
  std::string srtc_version;
  std::string git_revision;
  std::string created_utc;   ///< "2026-12-14T19:21:41Z"
  std::string config_hash;   ///< config_hash() of the configuration used (16 hex digits).
  std::map<std::string, std::string> options;  ///< Stage options, e.g. {"alpha", "0.1"}.
};

/// Text of a numeric stage option that reads back to the same double: the shortest round-trip
/// form of std::to_chars ("5e-08", "0.1", "-0"); "nan", "inf", "-inf" for non-finite values.
/// Every double in Provenance::options is written with it (never std::to_string's "%f").
std::string option_text(double value);

/// Provenance of a file written now by this build.
Provenance make_provenance(const std::string& config_hash, std::map<std::string, std::string> options = {});

}  // namespace srtc::io
