// The configuration: generic visitors over visit_fields() (core/fields.hpp) that read YAML with
// every problem reported at once, write the fully resolved configuration (YAML, JSON), hash its
// canonical text and generate the reference table. Nothing here names a particular section:
// adding a section to Config needs no change in this file.
#include "srtc/io/config.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <type_traits>
#include <utility>

#include "srtc/core/error.hpp"
#include "srtc/core/fields.hpp"
#include "srtc/io/json.hpp"
#include "config_visitors.hpp"

#include <yaml-cpp/eventhandler.h>

namespace srtc::io {
namespace {

using namespace detail;

std::vector<Entry> flatten(const Config& config) { return flatten_options(config); }

/// Fields that change no computed matrix and are left out of config_hash.
bool excluded_from_hash(const Entry& e) { return e.depth == 0 && e.key == "name"; }

std::string top_level_key(const std::string& path) { return path.substr(0, path.find('.')); }

/// FNV-1a, 64 bit, as 16 lowercase hex digits.
std::string fnv1a_hex(std::string_view text) {
  constexpr std::uint64_t kOffsetBasis = 0xcbf29ce484222325ULL;  // FNV-1a 64 parameters
  constexpr std::uint64_t kPrime = 0x100000001b3ULL;
  std::uint64_t h = kOffsetBasis;
  for (const char c : text) {
    h ^= static_cast<unsigned char>(c);
    h *= kPrime;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

std::string canonical_lines(const std::vector<Entry>& entries, const std::vector<std::string>* sections) {
  std::string text;
  for (const auto& e : entries) {
    if (e.is_section || excluded_from_hash(e)) continue;
    if (sections && std::find(sections->begin(), sections->end(), top_level_key(e.path)) == sections->end()) continue;
    text += e.path + " = " + e.canonical + "\n";
  }
  return text;
}

/// Visitor over every field of the configuration: a number must be finite (no key documents NaN or
/// Inf as a value: they reach loops and matrices as "never ends" or "a CM of NaNs") and not
/// subnormal (|x| < 2.2e-308 but != 0: no physical quantity, and where a rule is "> 0" it passes
/// the rule while making every division overflow).
class FiniteChecker {
 public:
  FiniteChecker(Problems& problems, std::string path = "") : problems_(problems), path_(std::move(path)) {}
  template <class T>
  void field(std::string_view name, T& value, std::string_view = {}) {
    const std::string path = join_path(path_, std::string(name));
    if constexpr (detail::IsVector<T>::value) {
      if constexpr (std::is_floating_point_v<typename T::value_type>)
        for (std::size_t i = 0; i < value.size(); ++i) check(path + "[" + std::to_string(i) + "]", value[i]);
    } else if constexpr (std::is_floating_point_v<T>) {
      check(path, value);
    }
  }
  template <class S>
  void section(std::string_view name, S& sub, std::string_view = {}) {
    FiniteChecker inner(problems_, join_path(path_, std::string(name)));
    sub.visit_fields(inner);
  }

 private:
  void check(const std::string& path, double v) {
    if (!std::isfinite(v))
      problems_.add(path, detail::yaml_scalar(v), "must be a finite number: NaN and Inf are not accepted for any key");
    else if (std::fpclassify(v) == FP_SUBNORMAL)
      problems_.add(path, value_text(v), "must be 0 or of magnitude >= 2.2e-308: a subnormal number is no physical value");
  }
  Problems& problems_;
  std::string path_;
};

bool valid_name_char(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' || c == '.';
}

/// YAML line breaks are LF, CR LF and a lone CR (YAML 1.2, 5.4); yaml-cpp knows the first two
/// only, so a classic-Mac file read as is would be one line: a first-line comment then hides the
/// whole file (which silently became the default configuration). Every break becomes LF.
std::string normalise_line_breaks(const std::string& text) {
  if (text.find('\r') == std::string::npos) return text;
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] != '\r') {
      out += text[i];
    } else {
      out += '\n';
      if (i + 1 < text.size() && text[i + 1] == '\n') ++i;
    }
  }
  return out;
}

}  // namespace

void Config::validate(Problems& problems) const {
  // name goes into folder names: keep it a portable file name.
  if (name.empty() || name == "." || name == ".." || !std::all_of(name.begin(), name.end(), valid_name_char))
    problems.add("name", json_quote(name), "must be a non-empty file name of letters, digits, '_', '-', '.'");
  Config copy = *this;  // visit_fields is non-const; validate() of each section is const
  // Finiteness first, then the sections' own rules; a section rule on a key already reported as
  // not finite is dropped (one line per mistake: "nan (must be > 0)" says less).
  Problems finite;
  FiniteChecker f(finite);
  copy.visit_fields(f);
  Problems rules;
  SectionValidator v(rules);
  copy.visit_fields(v);
  for (const auto& p : finite.items()) problems.add(p.path, p.value, p.rule);
  for (const auto& p : rules.items()) {
    const bool dup = std::any_of(finite.items().begin(), finite.items().end(), [&](const Problem& q) {
      return q.path == p.path || q.path.rfind(p.path + "[", 0) == 0;
    });
    if (!dup) problems.add(p.path, p.value, p.rule);
  }
}

namespace {

// Counts the documents of a YAML stream without building them, and notices a parser that stops
// making progress. yaml-cpp 0.7's YAML::LoadAll loops for ever (and grows without bound) on a
// stream with a ',' outside a flow collection: HandleNextDocument then reports a new, empty
// document at the same position on every call. A document that starts where the previous one
// started is therefore refused as invalid YAML instead of being counted.
class DocumentCounter final : public YAML::EventHandler {
 public:
  void OnDocumentStart(const YAML::Mark& mark) override { start = mark; }
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark&, YAML::anchor_t) override {}
  void OnAlias(const YAML::Mark&, YAML::anchor_t) override {}
  void OnScalar(const YAML::Mark&, const std::string&, YAML::anchor_t, const std::string&) override {}
  void OnSequenceStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {}
  void OnSequenceEnd() override {}
  void OnMapStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {}
  void OnMapEnd() override {}
  YAML::Mark start = YAML::Mark::null_mark();
};

std::string yaml_position(const YAML::Mark& mark) {
  return "line " + std::to_string(mark.line + 1) + ", column " + std::to_string(mark.column + 1);
}

// The single document of `yaml_text` (a null node when there is none), or a ConfigError: invalid
// YAML (with its position), more than one document, or a stream the parser cannot get past.
YAML::Node load_single_document(const std::string& yaml_text, const std::string& source_name) {
  std::size_t documents = 0;
  try {
    std::istringstream stream(yaml_text);
    YAML::Parser parser(stream);
    DocumentCounter counter;
    int previous_pos = -1;
    while (parser.HandleNextDocument(counter)) {
      if (counter.start.pos <= previous_pos) {
        const auto at = static_cast<std::size_t>(std::max(counter.start.pos, 0));
        const std::string what =
            at < yaml_text.size() && yaml_text[at] == ','
                ? "a ',' outside a flow collection (a comma separates items only inside [ ] or { })"
                : "the YAML parser cannot read past this point";
        throw ConfigError(source_name + ": invalid YAML at " + yaml_position(counter.start) + ": " + what);
      }
      previous_pos = counter.start.pos;
      ++documents;
    }
  } catch (const YAML::Exception& e) {
    throw ConfigError(source_name + ": invalid YAML at " + yaml_position(e.mark) + ": " + e.msg);
  }
  if (documents > 1)
    throw ConfigError(expected_got(source_name, "one YAML document", std::to_string(documents) + " documents",
                                   "remove the '---' separators"));
  if (documents == 0) return YAML::Node();
  try {
    return YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source_name + ": invalid YAML at " + yaml_position(e.mark) + ": " + e.msg);
  }
}

}  // namespace

Config parse_config(const std::string& raw_yaml_text, const std::string& source_name) {
  const std::string yaml_text = normalise_line_breaks(raw_yaml_text);
  Config config;
  Problems problems;
  const YAML::Node root = load_single_document(yaml_text, source_name);
  if (root.IsDefined() && !root.IsNull()) {
    if (!root.IsMap()) {
      problems.add("<top level>", render(root), "must be a mapping of sections (pupil:, wfs:, ...)");
    } else {
      read_options(root, config, problems);
    }
  }
  // Range rules on what was read. A field already reported (wrong type) kept its default, so its
  // range problem, if any, would be about the default: drop those to keep one line per mistake.
  Problems range;
  config.validate(range);
  const std::vector<Problem> reported = problems.items();
  for (const auto& p : range.items()) {
    const bool dup = std::any_of(reported.begin(), reported.end(), [&](const Problem& q) {
      return q.path == p.path || q.path.rfind(p.path + "[", 0) == 0;
    });
    if (!dup) problems.add(p.path, p.value, p.rule);
  }
  problems.throw_if_any(source_name);
  return config;
}

Config load_config(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError("cannot read configuration file " + path + ": " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw IoError("error while reading configuration file " + path);
  return parse_config(text.str(), path);
}

std::string to_yaml(const Config& config) {
  std::string out = "# srtc configuration, fully resolved (every default included)\n";
  out += "# config_hash: " + config_hash(config) + "\n";
  for (const auto& e : flatten(config)) {
    const std::string indent(static_cast<std::size_t>(2 * e.depth), ' ');
    if (e.is_section) {
      out += indent + e.key + ":";
      if (!e.doc.empty()) out += "  # " + e.doc;
      out += "\n";
    } else {
      out += indent + e.key + ": " + e.yaml;
      if (!e.doc.empty()) out += "  # " + e.doc;
      out += "\n";
    }
  }
  return out;
}

std::string to_json(const Config& config) {
  // Rebuild the nesting from the flat entries with a stack of open objects.
  std::vector<std::pair<std::string, Json>> stack;
  stack.emplace_back("", Json::object());
  std::vector<int> depth_of_open = {-1};
  const auto close_to = [&](int depth) {
    while (depth_of_open.back() >= depth) {
      auto [key, obj] = std::move(stack.back());
      stack.pop_back();
      depth_of_open.pop_back();
      stack.back().second[key] = std::move(obj);
    }
  };
  for (auto& e : flatten(config)) {
    close_to(e.depth);
    if (e.is_section) {
      stack.emplace_back(e.key, Json::object());
      depth_of_open.push_back(e.depth);
    } else {
      stack.back().second[e.key] = std::move(e.json);
    }
  }
  close_to(0);
  return json_text(stack.front().second, 2) + "\n";
}

std::string canonical_text(const Config& config) { return canonical_lines(flatten(config), nullptr); }

std::string config_hash(const Config& config) { return fnv1a_hex(canonical_text(config)); }

std::string section_hash(const Config& config, std::initializer_list<std::string_view> sections) {
  const auto entries = flatten(config);
  std::vector<std::string> wanted;
  for (const auto s : sections) {
    const bool exists = std::any_of(entries.begin(), entries.end(),
                                    [&](const Entry& e) { return e.depth == 0 && e.is_section && e.key == s; });
    if (!exists) throw InvalidArgument("section_hash: \"" + std::string(s) + "\" is not a section of the configuration");
    wanted.emplace_back(s);
  }
  // The section list is part of the text, so {"a"} and {"a", "b"} with an empty b differ.
  std::string text = "sections:";
  for (const auto& s : wanted) text += " " + s;
  text += "\n" + canonical_lines(entries, &wanted);
  return fnv1a_hex(text);
}

std::string config_reference_markdown() {
  const auto escape = [](std::string s) {
    std::string out;
    for (const char c : s) out += c == '|' ? std::string("\\|") : std::string(1, c);
    return out;
  };
  std::string out = "| key | type | default | description |\n|---|---|---|---|\n";
  for (const auto& e : flatten(Config{})) {
    if (e.is_section) {
      out += "| **" + e.path + "** | section | | " + escape(e.doc) + " |\n";
    } else {
      out += "| `" + e.path + "` | " + escape(e.type) + " | `" + escape(e.yaml) + "` | " + escape(e.doc) + " |\n";
    }
  }
  return out;
}

std::string config_template_yaml() {
  const Config defaults{};
  std::string out =
      "# srtc configuration template for a new system: every section and key, set to its default.\n"
      "# Edit what differs for your system and delete the rest (an absent key takes the default shown).\n"
      "# Units are in the key names (_m metres, _deg degrees, _s seconds, _hz hertz, _n newtons) and in\n"
      "# [brackets] in the descriptions. Check it with `srtc config FILE`; the reference of every key\n"
      "# is `srtc config --reference`.\n"
      "# Unchanged, this file is the default configuration: config_hash " +
      config_hash(defaults) + "\n";
  for (const auto& e : flatten(defaults)) {
    const std::string indent(static_cast<std::size_t>(2 * e.depth), ' ');
    if (e.depth == 0) out += "\n";
    if (!e.doc.empty() || !e.is_section)
      out += indent + "# " + e.doc + (e.is_section ? "" : (e.doc.empty() ? "" : " ") + std::string("(") + e.type + ")") + "\n";
    out += indent + e.key + ":" + (e.is_section ? "" : " " + e.yaml) + "\n";
  }
  return out;
}

}  // namespace srtc::io
