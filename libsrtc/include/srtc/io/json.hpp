#pragma once
// A tiny JSON value and writer for machine-readable CLI output (--json) and the configuration.
//
// Objects keep their insertion order; numbers are printed with the shortest text that reads back
// to the same double (std::to_chars); non-finite doubles become null (JSON has no inf/NaN);
// strings are escaped (", \, control characters). Writing only: srtc never parses JSON.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace srtc::io {

class Json {
 public:
  enum class Kind { kNull, kBool, kInt, kDouble, kString, kArray, kObject };

  Json() = default;  ///< null
  Json(bool b) : kind_(Kind::kBool), bool_(b) {}
  Json(int i) : kind_(Kind::kInt), int_(i) {}
  Json(long i) : kind_(Kind::kInt), int_(i) {}
  Json(long long i) : kind_(Kind::kInt), int_(i) {}
  Json(unsigned i) : kind_(Kind::kInt), int_(i) {}
  Json(unsigned long i) : kind_(Kind::kInt), int_(static_cast<std::int64_t>(i)) {}
  Json(double d) : kind_(Kind::kDouble), double_(d) {}
  Json(const char* s) : kind_(Kind::kString), string_(s) {}
  Json(std::string s) : kind_(Kind::kString), string_(std::move(s)) {}
  Json(std::string_view s) : kind_(Kind::kString), string_(s) {}

  static Json object() { Json j; j.kind_ = Kind::kObject; return j; }
  static Json array() { Json j; j.kind_ = Kind::kArray; return j; }
  template <class T>
  static Json array_of(const T& values) {
    Json j = array();
    for (const auto& v : values) j.push(Json(v));
    return j;
  }

  Kind kind() const noexcept { return kind_; }
  /// Object: sets (or replaces) key; returns *this for chaining. Throws InvalidArgument on a non-object.
  Json& set(const std::string& key, Json value);
  /// Array: appends; returns *this. Throws InvalidArgument on a non-array.
  Json& push(Json value);
  /// Object member by key (nullptr when absent or not an object).
  const Json* find(const std::string& key) const;
  std::size_t size() const noexcept { return values_.size(); }

  /// Text; indent > 0 pretty-prints with that many spaces per level, 0 writes one line.
  std::string dump(int indent = 2) const;

 private:
  void write(std::string& out, int indent, int level) const;
  Kind kind_ = Kind::kNull;
  bool bool_ = false;
  std::int64_t int_ = 0;
  double double_ = 0.0;
  std::string string_;
  std::vector<std::string> keys_;  ///< Object keys, parallel to values_.
  std::vector<Json> values_;       ///< Array items or object values.
};

/// JSON string literal of s, quotes included ("a\"b").
std::string json_quote(std::string_view s);
/// Shortest round-trip text of a double ("0.1", "1e-07", "40"); "nan"/"inf"/"-inf" if not finite.
std::string format_double(double value);

}  // namespace srtc::io
