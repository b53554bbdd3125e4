#include "srtc/io/json.hpp"

#include <charconv>
#include <cmath>

#include "srtc/core/error.hpp"

namespace srtc::io {

std::string format_double(double value) {
  if (std::isnan(value)) return "nan";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, value);  // shortest round-trip form
  return std::string(buf, res.ptr);
}

std::string json_text(const Json& j, int indent) {
  return j.dump(indent, ' ', /*ensure_ascii=*/false, Json::error_handler_t::replace);
}

Json parse_json(const std::string& text, const std::string& source) {
  try {
    return Json::parse(text);
  } catch (const Json::parse_error& e) {
    throw IoError("cannot parse " + source + " as JSON: " + e.what());
  }
}

std::string json_quote(std::string_view s) { return json_text(Json(s)); }

}  // namespace srtc::io
