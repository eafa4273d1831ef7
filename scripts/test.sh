#!/usr/bin/env bash
# The whole test suite: install what is missing, build (Release), run every test under ctest; then
# the same suite built with ASan + UBSan, and the scenario-parser fuzzer for a bounded time.
# NMPC_QUICK=1 runs the Release suite only (for a quick check while developing).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/build.sh"
(cd "${NMPC_BUILD_DIR:-$root/build}" && ctest --output-on-failure -j 2)
if [ "${NMPC_QUICK:-0}" = "1" ]; then
  exit 0
fi
echo "== sanitizers (ASan + UBSan) =="
bash "$root/scripts/sanitize.sh"
echo "== fuzzing the scenario parser (${NMPC_FUZZ_SECONDS:-60} s) =="
bash "$root/scripts/fuzz.sh" "${NMPC_FUZZ_SECONDS:-60}"
