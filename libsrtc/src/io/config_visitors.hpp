#pragma once
// Private to the io module (and its tests): the generic visitors behind config.cpp. They walk
// any options struct with visit_fields() (core/fields.hpp); nothing here names a section.
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/suggest.hpp"
#include "srtc/io/json.hpp"

namespace srtc::io::detail {

// ----------------------------------------------------------------------------------------------
// Field types

template <class T>
struct IsVector : std::false_type {};
template <class T, class A>
struct IsVector<std::vector<T, A>> : std::true_type {};

template <class T>
constexpr bool kIsScalar = std::is_same_v<T, bool> || std::is_integral_v<T> || std::is_floating_point_v<T> ||
                           std::is_same_v<T, std::string> || std::is_enum_v<T>;

template <class T>
constexpr void check_supported() {
  if constexpr (IsVector<T>::value) {
    static_assert(kIsScalar<typename T::value_type>, "configuration lists hold bool, integers, numbers, strings or enums");
  } else {
    static_assert(kIsScalar<T>,
                  "configuration fields are bool, integers, floating point, std::string, enum classes "
                  "(with ADL to_string/parse/enum_names) or std::vector of those");
  }
}

template <class E>
std::string enum_choices() {
  std::string out;
  for (const auto name : enum_names(E{})) {
    if (!out.empty()) out += ", ";
    out += std::string(name);
  }
  return out;
}

/// Short type name for the reference table.
template <class T>
std::string type_name() {
  if constexpr (IsVector<T>::value) {
    return "list of " + type_name<typename T::value_type>();
  } else if constexpr (std::is_same_v<T, bool>) {
    return "bool";
  } else if constexpr (std::is_integral_v<T>) {
    return "integer";
  } else if constexpr (std::is_floating_point_v<T>) {
    return "number";
  } else if constexpr (std::is_same_v<T, std::string>) {
    return "string";
  } else {
    return "one of: " + enum_choices<T>();
  }
}

/// The rule a value of the wrong type breaks.
template <class T>
std::string type_rule() {
  if constexpr (IsVector<T>::value) {
    return "must be a list of " + type_name<typename T::value_type>() + " values";
  } else if constexpr (std::is_same_v<T, bool>) {
    return "must be true or false";
  } else if constexpr (std::is_integral_v<T>) {
    return "must be an integer";
  } else if constexpr (std::is_floating_point_v<T>) {
    return "must be a number";
  } else if constexpr (std::is_same_v<T, std::string>) {
    return "must be a string";
  } else {
    return "must be one of: " + enum_choices<T>();
  }
}

// ----------------------------------------------------------------------------------------------
// Reading

/// A YAML node as short text for a problem message: scalars quoted, collections in flow style.
inline std::string render(const YAML::Node& node) {
  if (!node.IsDefined() || node.IsNull()) return "null";
  if (node.IsScalar()) return json_quote(node.Scalar());
  YAML::Emitter out;
  out.SetMapFormat(YAML::Flow);
  out.SetSeqFormat(YAML::Flow);
  out << node;
  std::string text = out.c_str();
  constexpr std::size_t kMaxShown = 60;  // keep one problem on one line
  if (text.size() > kMaxShown) text = text.substr(0, kMaxShown) + "...";
  return text;
}

/// A plain (unquoted) scalar: only those may be numbers or booleans.
inline bool is_plain_scalar(const YAML::Node& node) { return node.IsScalar() && node.Tag() != "!"; }

inline bool parse_integer(const std::string& text, long long& out) {
  const char* first = text.data();
  const char* last = text.data() + text.size();
  if (first != last && *first == '+') ++first;
  if (first == last) return false;
  const auto res = std::from_chars(first, last, out);
  return res.ec == std::errc() && res.ptr == last;
}

inline bool parse_floating(const std::string& text, double& out) {
  // YAML 1.2 spellings of the special values.
  static const char* const kPosInf[] = {".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF"};
  static const char* const kNegInf[] = {"-.inf", "-.Inf", "-.INF"};
  static const char* const kNan[] = {".nan", ".NaN", ".NAN"};
  for (const char* s : kPosInf)
    if (text == s) return out = std::numeric_limits<double>::infinity(), true;
  for (const char* s : kNegInf)
    if (text == s) return out = -std::numeric_limits<double>::infinity(), true;
  for (const char* s : kNan)
    if (text == s) return out = std::numeric_limits<double>::quiet_NaN(), true;
  const char* first = text.data();
  const char* last = text.data() + text.size();
  if (first != last && *first == '+') ++first;
  if (first == last) return false;
  const auto res = std::from_chars(first, last, out, std::chars_format::general);
  return res.ec == std::errc() && res.ptr == last;
}

/// Reads one scalar into value; false (value untouched) when the node is not of type T.
template <class T>
bool read_scalar(const YAML::Node& node, T& value) {
  if constexpr (std::is_same_v<T, std::string>) {
    if (node.IsNull()) return value.clear(), true;
    if (!node.IsScalar()) return false;
    value = node.Scalar();
    return true;
  } else if constexpr (std::is_enum_v<T>) {
    if (!node.IsScalar()) return false;
    T parsed{};
    if (!parse(std::string_view(node.Scalar()), parsed)) return false;
    value = parsed;
    return true;
  } else {
    if (!is_plain_scalar(node)) return false;
    const std::string& text = node.Scalar();
    if constexpr (std::is_same_v<T, bool>) {
      if (text == "true" || text == "True" || text == "TRUE") return value = true, true;
      if (text == "false" || text == "False" || text == "FALSE") return value = false, true;
      return false;
    } else if constexpr (std::is_integral_v<T>) {
      long long v = 0;
      if (!parse_integer(text, v)) return false;
      if constexpr (std::is_unsigned_v<T>) {
        if (v < 0 || static_cast<unsigned long long>(v) > std::numeric_limits<T>::max()) return false;
      } else {
        if (v < static_cast<long long>(std::numeric_limits<T>::min()) ||
            v > static_cast<long long>(std::numeric_limits<T>::max()))
          return false;
      }
      value = static_cast<T>(v);
      return true;
    } else {
      double v = 0;
      if (!parse_floating(text, v)) return false;
      value = static_cast<T>(v);
      return true;
    }
  }
}

template <class T>
void read_value(const YAML::Node& node, const std::string& path, T& value, Problems& problems) {
  check_supported<T>();
  if constexpr (IsVector<T>::value) {
    using E = typename T::value_type;
    T out;
    if (node.IsNull()) {  // "key:" with no value (or ~, null): not a list; [] is the empty one
      problems.add(path, "null", type_rule<T>() + " (write [] for an empty list)");
      return;
    }
    if (node.IsScalar()) {  // a single value stands for a list of one
      E e{};
      if (read_scalar(node, e)) {
        value = T{e};
      } else {
        problems.add(path, render(node), type_rule<T>());
      }
      return;
    }
    if (!node.IsSequence()) {
      problems.add(path, render(node), type_rule<T>());
      return;
    }
    bool ok = true;
    for (std::size_t i = 0; i < node.size(); ++i) {
      E e{};
      if (read_scalar(node[i], e)) {
        out.push_back(e);
      } else {
        problems.add(path + "[" + std::to_string(i) + "]", render(node[i]), type_rule<E>());
        ok = false;
      }
    }
    if (ok) value = std::move(out);
  } else {
    if (!read_scalar(node, value)) problems.add(path, render(node), type_rule<T>());
  }
}

/// Visitor that fills an options struct from a YAML mapping and records every problem.
class YamlReader {
 public:
  YamlReader(const YAML::Node& node, std::string path, Problems& problems)
      : node_(node), path_(std::move(path)), problems_(problems) {}

  template <class T>
  void field(std::string_view name, T& value, std::string_view /*doc*/ = {}) {
    known_.emplace_back(name);
    const YAML::Node child = node_[std::string(name)];
    if (!child.IsDefined()) return;  // absent: keep the default
    read_value(child, join_path(path_, std::string(name)), value, problems_);
  }

  template <class S>
  void section(std::string_view name, S& sub, std::string_view /*doc*/ = {}) {
    known_.emplace_back(name);
    const YAML::Node child = node_[std::string(name)];
    if (!child.IsDefined() || child.IsNull()) return;  // absent or empty: defaults
    const std::string path = join_path(path_, std::string(name));
    if (!child.IsMap()) {
      problems_.add(path, render(child), "must be a mapping of keys");
      return;
    }
    YamlReader reader(child, path, problems_);
    sub.visit_fields(reader);
    reader.report_unknown_keys();
  }

  /// Unknown and duplicated keys of this mapping (call after visit_fields).
  void report_unknown_keys() {
    std::vector<std::string> seen;
    for (auto it = node_.begin(); it != node_.end(); ++it) {
      if (!it->first.IsScalar()) {
        problems_.add(path_.empty() ? "<top level>" : path_, render(it->first), "keys must be plain names");
        continue;
      }
      const std::string key = it->first.Scalar();
      const std::string path = join_path(path_, key);
      if (std::find(seen.begin(), seen.end(), key) != seen.end()) {
        problems_.add(path, render(it->second), "duplicate key");
        continue;
      }
      seen.push_back(key);
      if (std::find(known_.begin(), known_.end(), key) != known_.end()) continue;
      std::string rule = "unknown key";
      // Suggest a key within a third of its length (at least 2 edits): typos, not unrelated names.
      if (const auto best = closest_match(key, known_)) rule += "; did you mean " + join_path(path_, *best) + "?";
      problems_.add(path, render(it->second), rule);
    }
  }

 private:
  const YAML::Node& node_;
  std::string path_;
  Problems& problems_;
  std::vector<std::string> known_;
};

/// Calls validate(problems, key) on every top-level section.
class SectionValidator {
 public:
  explicit SectionValidator(Problems& problems) : problems_(problems) {}
  template <class T>
  void field(std::string_view, T&, std::string_view = {}) {}
  template <class S>
  void section(std::string_view name, S& sub, std::string_view = {}) {
    if constexpr (requires(const S& s, Problems& p, const std::string& path) { s.validate(p, path); })
      std::as_const(sub).validate(problems_, std::string(name));
  }

 private:
  Problems& problems_;
};

// ----------------------------------------------------------------------------------------------
// Flattening: one Entry per field and per section, in visit order.

struct Entry {
  std::string path;       ///< "wfs.n_subapertures"
  std::string key;        ///< "n_subapertures"
  int depth = 0;          ///< 0 for top-level keys
  bool is_section = false;
  std::string type;       ///< "integer", "list of number", ...
  std::string doc;
  std::string yaml;       ///< Value as YAML text (flow style for lists).
  std::string canonical;  ///< Value as canonical text for hashing.
  Json json;              ///< Value as JSON.
};

template <class T>
std::string yaml_scalar(const T& v) {
  if constexpr (std::is_same_v<T, bool>) {
    return v ? "true" : "false";
  } else if constexpr (std::is_integral_v<T>) {
    return std::to_string(v);
  } else if constexpr (std::is_floating_point_v<T>) {
    const double d = static_cast<double>(v);
    if (std::isnan(d)) return ".nan";
    if (std::isinf(d)) return d > 0 ? ".inf" : "-.inf";
    std::string s = format_double(d == 0.0 ? 0.0 : d);  // no "-0"
    // Keep a visible fraction or exponent so the text reads back as a number, not an integer.
    if (s.find_first_of(".e") == std::string::npos) s += ".0";
    return s;
  } else if constexpr (std::is_same_v<T, std::string>) {
    return json_quote(v);  // a JSON string literal is a valid YAML double-quoted scalar
  } else {
    return std::string(to_string(v));
  }
}

template <class T>
std::string canonical_scalar(const T& v) {
  if constexpr (std::is_same_v<T, bool>) {
    return v ? "b:1" : "b:0";
  } else if constexpr (std::is_integral_v<T>) {
    return "i:" + std::to_string(v);
  } else if constexpr (std::is_floating_point_v<T>) {
    const double d = static_cast<double>(v);
    return "d:" + format_double(d == 0.0 ? 0.0 : d);  // -0 and 0 compute the same matrices
  } else if constexpr (std::is_same_v<T, std::string>) {
    return "s:" + json_quote(v);
  } else {
    return "e:" + std::string(to_string(v));
  }
}

template <class T>
Json json_scalar(const T& v) {
  if constexpr (std::is_same_v<T, bool>) {
    return Json(v);
  } else if constexpr (std::is_integral_v<T>) {
    return Json(static_cast<long long>(v));
  } else if constexpr (std::is_floating_point_v<T>) {
    const double d = static_cast<double>(v);
    if (!std::isfinite(d)) return Json(yaml_scalar(d));  // JSON has no inf/NaN: keep the YAML spelling
    return Json(d);
  } else if constexpr (std::is_same_v<T, std::string>) {
    return Json(v);
  } else {
    return Json(std::string(to_string(v)));
  }
}

class Flattener {
 public:
  explicit Flattener(std::vector<Entry>& out, std::string path = "", int depth = 0)
      : out_(out), path_(std::move(path)), depth_(depth) {}

  template <class T>
  void field(std::string_view name, T& value, std::string_view doc = {}) {
    check_supported<T>();
    Entry e;
    e.key = std::string(name);
    e.path = join_path(path_, e.key);
    e.depth = depth_;
    e.type = type_name<T>();
    e.doc = std::string(doc);
    if constexpr (IsVector<T>::value) {
      e.yaml = "[";
      e.canonical = "[";
      e.json = Json::array();
      for (std::size_t i = 0; i < value.size(); ++i) {
        const typename T::value_type& item = value[i];  // vector<bool> yields a proxy otherwise
        if (i > 0) e.yaml += ", ", e.canonical += ",";
        e.yaml += yaml_scalar(item);
        e.canonical += canonical_scalar(item);
        e.json.push_back(json_scalar(item));
      }
      e.yaml += "]";
      e.canonical += "]";
    } else {
      e.yaml = yaml_scalar(value);
      e.canonical = canonical_scalar(value);
      e.json = json_scalar(value);
    }
    out_.push_back(std::move(e));
  }

  template <class S>
  void section(std::string_view name, S& sub, std::string_view doc = {}) {
    Entry e;
    e.key = std::string(name);
    e.path = join_path(path_, e.key);
    e.depth = depth_;
    e.is_section = true;
    e.type = "section";
    e.doc = std::string(doc);
    const std::string path = e.path;
    out_.push_back(std::move(e));
    Flattener inner(out_, path, depth_ + 1);
    sub.visit_fields(inner);
  }

 private:
  std::vector<Entry>& out_;
  std::string path_;
  int depth_;
};

/// Reads the mapping root into options (unknown keys reported at every level).
template <class S>
void read_options(const YAML::Node& root, S& options, Problems& problems) {
  YamlReader reader(root, "", problems);
  options.visit_fields(reader);
  reader.report_unknown_keys();
}

/// Every field and section of options, in visit order.
template <class S>
std::vector<Entry> flatten_options(S options) {
  std::vector<Entry> entries;
  Flattener f(entries);
  options.visit_fields(f);
  return entries;
}

}  // namespace srtc::io::detail
