#!/usr/bin/env bash
# The whole test suite: install what is missing, build, run every test under ctest.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/build.sh"
cd "${NMPC_BUILD_DIR:-$root/build}"
ctest --output-on-failure -j 2
