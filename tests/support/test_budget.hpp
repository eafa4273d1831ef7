// How many random instances or trials a statistical test runs: its full count times
// NMPC_TEST_FRACTION (default 1). The sanitizer suite (scripts/sanitize.sh) sets 0.1: there the
// point is to run every code path under ASan + UBSan, which a tenth of the instances does, while
// the Release suite asserts the statistics on the full counts.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <string>

namespace nmpc::test {

/// NMPC_TEST_FRACTION in (0, 1], or 1 when unset or not a number in that range.
inline double test_fraction() {
  const char* e = std::getenv("NMPC_TEST_FRACTION");
  if (e == nullptr) return 1.0;
  char* end = nullptr;
  const double f = std::strtod(e, &end);
  if (end == e || !(f > 0.0) || f > 1.0) return 1.0;
  return f;
}

/// `full` scaled by test_fraction(), at least `minimum` (never more than full).
inline int scaled_count(int full, int minimum = 1) {
  const int n = static_cast<int>(std::lround(full * test_fraction()));
  return std::min(full, std::max(n, minimum));
}

}  // namespace nmpc::test
