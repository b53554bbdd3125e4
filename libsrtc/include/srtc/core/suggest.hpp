#pragma once
// "Did you mean ...?" hints: the nearest known name to a misspelt one, by edit distance. Shared by
// the YAML loader (unknown configuration keys) and the CLI (unknown subcommands and options).
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace srtc {

/// Levenshtein distance between a and b: the fewest single-character insertions, deletions and
/// substitutions that turn a into b. O(|a| |b|) time, O(|b|) memory.
std::size_t edit_distance(std::string_view a, std::string_view b);

/// The candidate nearest to `word` when it is a plausible typo of it: within
/// max(kMinSuggestDistance, |candidate| / 3) edits (typos, not unrelated names). The first of
/// equally near candidates wins; nothing when none is near enough or `word` is itself a candidate.
std::optional<std::string> closest_match(std::string_view word, const std::vector<std::string>& candidates);

/// Edits always allowed for a suggestion, however short the name (a transposition costs 2).
inline constexpr std::size_t kMinSuggestDistance = 2;

}  // namespace srtc
