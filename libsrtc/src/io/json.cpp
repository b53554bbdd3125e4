#include "srtc/io/json.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>

#include "srtc/core/error.hpp"

namespace srtc::io {

std::string format_double(double value) {
  if (std::isnan(value)) return "nan";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, value);  // shortest round-trip form
  return std::string(buf, res.ptr);
}

std::string json_quote(std::string_view s) {
  std::string out = "\"";
  for (const char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
          out += buf;
        } else {
          out += c;  // UTF-8 bytes pass through unchanged
        }
    }
  }
  out += '"';
  return out;
}

Json& Json::set(const std::string& key, Json value) {
  if (kind_ != Kind::kObject) throw InvalidArgument("Json::set(\"" + key + "\"): the value is not an object");
  for (std::size_t i = 0; i < keys_.size(); ++i)
    if (keys_[i] == key) {
      values_[i] = std::move(value);
      return *this;
    }
  keys_.push_back(key);
  values_.push_back(std::move(value));
  return *this;
}

Json& Json::push(Json value) {
  if (kind_ != Kind::kArray) throw InvalidArgument("Json::push: the value is not an array");
  values_.push_back(std::move(value));
  return *this;
}

const Json* Json::find(const std::string& key) const {
  if (kind_ != Kind::kObject) return nullptr;
  for (std::size_t i = 0; i < keys_.size(); ++i)
    if (keys_[i] == key) return &values_[i];
  return nullptr;
}

std::string Json::dump(int indent) const {
  std::string out;
  write(out, indent, 0);
  return out;
}

void Json::write(std::string& out, int indent, int level) const {
  const auto newline = [&](int l) {
    if (indent > 0) {
      out += '\n';
      out.append(static_cast<std::size_t>(indent * l), ' ');
    }
  };
  switch (kind_) {
    case Kind::kNull: out += "null"; return;
    case Kind::kBool: out += bool_ ? "true" : "false"; return;
    case Kind::kInt: out += std::to_string(int_); return;
    case Kind::kDouble: out += std::isfinite(double_) ? format_double(double_) : "null"; return;
    case Kind::kString: out += json_quote(string_); return;
    case Kind::kArray:
    case Kind::kObject: {
      const bool obj = kind_ == Kind::kObject;
      out += obj ? '{' : '[';
      if (values_.empty()) {
        out += obj ? '}' : ']';
        return;
      }
      // Arrays of scalars stay on one line (readable matrices of shapes, angle lists).
      bool flat = !obj;
      for (const auto& v : values_)
        if (v.kind_ == Kind::kArray || v.kind_ == Kind::kObject) flat = false;
      for (std::size_t i = 0; i < values_.size(); ++i) {
        if (i > 0) out += flat && indent > 0 ? ", " : ",";
        if (!flat) newline(level + 1);
        if (obj) {
          out += json_quote(keys_[i]);
          out += indent > 0 ? ": " : ":";
        }
        values_[i].write(out, indent, level + 1);
      }
      if (!flat) newline(level);
      out += obj ? '}' : ']';
      return;
    }
  }
}

}  // namespace srtc::io
