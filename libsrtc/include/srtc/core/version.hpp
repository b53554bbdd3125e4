#pragma once
#include <string>

namespace srtc {
/// srtc version (semantic), e.g. "0.1.0".
std::string version();
/// Git revision the library was built from ("unknown" outside a git checkout).
std::string git_revision();
/// Current UTC time, ISO 8601 (e.g. "2026-12-14T19:21:41Z"), for provenance.
std::string utc_now_iso8601();
}  // namespace srtc
