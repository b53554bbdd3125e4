#pragma once
// The JSON reader of the tests: `srtc --json ...` must print exactly one JSON document on stdout,
// and the tests read summary.json, sweep tables and AOSAT's reference through the same parser as
// srtc (nlohmann-json, strict RFC 8259: no NaN, no trailing text, no comments).
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace srtc::testing {

/// The value type of a parsed document (srtc::io::Json's type: objects keep their order).
using JsonValue = nlohmann::ordered_json;

/// Parses exactly one JSON document (surrounding white space allowed); throws std::runtime_error
/// naming the offset of the first problem.
inline JsonValue parse_json(const std::string& text) {
  try {
    return JsonValue::parse(text);
  } catch (const nlohmann::ordered_json::parse_error& e) {
    throw std::runtime_error(std::string("invalid JSON: ") + e.what());
  }
}

}  // namespace srtc::testing
