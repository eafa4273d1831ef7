// Helpers for names in messages: the closest known name to a misspelt one.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

namespace nmpc {

/// Levenshtein distance between two strings.
std::size_t edit_distance(std::string_view a, std::string_view b);

/// The candidate closest to `word` by edit distance, if it is within `max_distance` edits (and
/// closer than the word's own length, so that a short word matches nothing at random); else "".
std::string closest_name(std::string_view word, const std::vector<std::string>& candidates,
                         std::size_t max_distance = 3);

}  // namespace nmpc
