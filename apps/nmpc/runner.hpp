// What the commands share: the exit statuses; running scenarios, the compare/paper pipeline and
// the bench live in the library (nmpc/report/campaign.hpp), which the Python package calls too.
#pragma once

#include "nmpc/report/campaign.hpp"

namespace nmpc::cli {

/// Exit statuses of SPEC.md.
inline constexpr int kExitOk = 0;
inline constexpr int kExitError = 1;
inline constexpr int kExitBadInput = 2;

}  // namespace nmpc::cli
