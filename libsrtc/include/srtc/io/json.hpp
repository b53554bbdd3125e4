#pragma once
// The JSON of srtc: every `--json` document of the CLI, summary.json, the sweep tables and case
// results, the configuration as JSON. One value type, nlohmann-json's ordered_json (Debian
// nlohmann-json3-dev): objects keep their insertion order, so a document lists its keys in the
// order the code sets them. It is the one third-party type of a public header (header-only; see
// the README's layout), linked PUBLIC by srtc::io.
//
// Text (json_text): doubles are written with the shortest text that reads back to the same double
// (nlohmann's round-trip formatting: 0.1, 1e-07, 40.0); NaN and +-inf become null (JSON has no
// inf/NaN); strings are escaped (", \, control characters as \n, \t, \u001f) and UTF-8 passes
// through; invalid UTF-8 bytes become U+FFFD instead of throwing (a path with Latin-1 bytes still
// gives a document). Reading (parse_json): strict RFC 8259, one document, IoError naming the source.
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace srtc::io {

using Json = nlohmann::ordered_json;

/// Text of j: indent < 0 writes one line ({"a":1,"b":[1,2]}), indent >= 0 pretty-prints with that
/// many spaces per level.
std::string json_text(const Json& j, int indent = -1);
/// The one JSON document of text (surrounding white space allowed); IoError naming `source`, the
/// byte offset and what is wrong otherwise.
Json parse_json(const std::string& text, const std::string& source);
/// JSON string literal of s, quotes included ("a\"b"); also a valid YAML double-quoted scalar.
std::string json_quote(std::string_view s);
/// Shortest round-trip text of a double without a forced ".0" ("0.1", "1e-07", "40"; std::to_chars);
/// "nan"/"inf"/"-inf" if not finite. For hashes and messages (the configuration hash depends on it).
std::string format_double(double value);

}  // namespace srtc::io
