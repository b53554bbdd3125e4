#include "srtc/core/suggest.hpp"

#include <algorithm>
#include <limits>

namespace srtc {

std::size_t edit_distance(std::string_view a, std::string_view b) {
  // One row of the dynamic-programming table d(i, j) = distance(a[0, i), b[0, j)).
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}

std::optional<std::string> closest_match(std::string_view word, const std::vector<std::string>& candidates) {
  const std::string* best = nullptr;
  std::size_t best_d = std::numeric_limits<std::size_t>::max();
  for (const auto& c : candidates) {
    if (c == word) return std::nullopt;
    const std::size_t d = edit_distance(word, c);
    if (d < best_d) best_d = d, best = &c;
  }
  if (best && best_d <= std::max(kMinSuggestDistance, best->size() / 3)) return *best;
  return std::nullopt;
}

}  // namespace srtc
