#!/usr/bin/env bash
# Builds the scenario-parser fuzz target with clang (libFuzzer + ASan + UBSan) and runs it for a
# bounded time (default 60 s, or $1 seconds) on a copy of the seed corpus.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${NMPC_FUZZ_BUILD_DIR:-$root/build-fuzz}"
seconds="${1:-60}"
CXX=clang++ CC=clang cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DNMPC_FUZZ=ON \
  -DNMPC_BUILD_TESTS=OFF -DNMPC_BUILD_BENCHMARKS=OFF > /dev/null
cmake --build "$build" --target fuzz_scenario -j "$(nproc)"
corpus="$build/corpus"
rm -rf "$corpus"
mkdir -p "$corpus"
cp "$root"/tests/fuzz/corpus/* "$corpus/"
"$build/tests/fuzz/fuzz_scenario" -max_total_time="$seconds" -max_len=4096 -timeout=10 \
  -print_final_stats=1 "$corpus" 2>&1 | tail -n 25
