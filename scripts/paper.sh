#!/usr/bin/env bash
# The main job: install what is missing, build, and run the paper's comparison into results/.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/build.sh"
"${NMPC_BUILD_DIR:-$root/build}/nmpc" paper --out "${1:-$root/results}"
