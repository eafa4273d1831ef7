#!/usr/bin/env bash
# The main job: install what is missing, build, install nmpc (program, library, headers and the
# Python package, under /usr/local or $NMPC_PREFIX), and run the paper's comparison into results/.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/build.sh"
# The Python package lands in PREFIX/lib/python3.<minor>/dist-packages/nmpc: with /usr/local, on
# Debian python3's path (`import nmpc` with no PYTHONPATH).
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
$SUDO cmake --install "${NMPC_BUILD_DIR:-$root/build}" --prefix "${NMPC_PREFIX:-/usr/local}" > /dev/null
"${NMPC_BUILD_DIR:-$root/build}/nmpc" paper --out "${1:-$root/results}"
