#!/usr/bin/env bash
# Configures and builds nmpc (Release, -O2) into build/ (or $NMPC_BUILD_DIR).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${NMPC_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DNMPC_WERROR=ON "$@"
cmake --build "$build" -j "$(nproc)"
