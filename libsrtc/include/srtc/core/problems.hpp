#pragma once
// Collects every problem found while validating options, so one error lists them all
// (Ceres-style: one function names every violated constraint).
//
// Each options struct of srtc has
//   void validate(srtc::Problems& problems, const std::string& path) const;
// which adds one Problem per violated rule, with the key path of the field
// ("wfs.n_subapertures"), the offending value and the rule ("must be >= 2").
#include <sstream>
#include <string>
#include <vector>

namespace srtc {

struct Problem {
  std::string path;   ///< Key path of the field, e.g. "wfs.n_subapertures".
  std::string value;  ///< The offending value as text.
  std::string rule;   ///< The rule it breaks, e.g. "must be >= 2".
  std::string to_string() const { return path + ": " + value + " (" + rule + ")"; }
};

class Problems {
 public:
  void add(std::string path, std::string value, std::string rule) {
    items_.push_back({std::move(path), std::move(value), std::move(rule)});
  }
  bool empty() const noexcept { return items_.empty(); }
  std::size_t size() const noexcept { return items_.size(); }
  const std::vector<Problem>& items() const noexcept { return items_; }
  /// All problems, one per line.
  std::string to_string() const;
  /// Throws ConfigError listing every problem when there is at least one.
  void throw_if_any(const std::string& context) const;

 private:
  std::vector<Problem> items_;
};

/// Joins a key path: join_path("wfs", "n_subapertures") == "wfs.n_subapertures".
inline std::string join_path(const std::string& a, const std::string& b) { return a.empty() ? b : a + "." + b; }

template <class T>
std::string value_text(const T& v) {
  std::ostringstream os;
  os.precision(10);
  os << v;
  return os.str();
}

// Small range checks used by the validate() functions.
template <class T>
void check_min(Problems& p, const std::string& path, const T& v, const T& min) {
  if (!(v >= min)) p.add(path, value_text(v), "must be >= " + value_text(min));
}
template <class T>
void check_greater(Problems& p, const std::string& path, const T& v, const T& min) {
  if (!(v > min)) p.add(path, value_text(v), "must be > " + value_text(min));
}
template <class T>
void check_range(Problems& p, const std::string& path, const T& v, const T& lo, const T& hi) {
  if (!(v >= lo && v <= hi))
    p.add(path, value_text(v), "must be in [" + value_text(lo) + ", " + value_text(hi) + "]");
}

}  // namespace srtc
