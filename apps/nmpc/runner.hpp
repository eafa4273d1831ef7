// What the commands share: the exit statuses; running scenarios, the compare/paper pipeline and
// the bench live in the library (nmpc/report/campaign.hpp), which the Python package calls too.
#pragma once

#include "nmpc/report/campaign.hpp"

#include <string>

namespace nmpc::cli {

/// Exit statuses of SPEC.md.
inline constexpr int kExitOk = 0;
inline constexpr int kExitError = 1;
inline constexpr int kExitBadInput = 2;

/// `nmpc sweep SCENARIO --out DIR --jobs J` (sweep_command.cpp); under mpirun, across the ranks.
int command_sweep(const std::string& path, const std::string& out, int jobs);

}  // namespace nmpc::cli
