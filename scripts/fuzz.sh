#!/usr/bin/env bash
# Builds the fuzz targets with clang (libFuzzer + ASan + UBSan) and runs each for a bounded time
# on a copy of its seed corpus: the scenario parser for $1 seconds (default 60), the text-model
# expression parser for half of that.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${NMPC_FUZZ_BUILD_DIR:-$root/build-fuzz}"
seconds="${1:-60}"
CXX=clang++ CC=clang cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DNMPC_FUZZ=ON \
  -DNMPC_BUILD_TESTS=OFF -DNMPC_BUILD_BENCHMARKS=OFF -DNMPC_BUILD_PYTHON=OFF > /dev/null
cmake --build "$build" --target fuzz_scenario fuzz_expression -j "$(nproc)"
run_target() {  # target, corpus folder, seconds
  local corpus="$build/corpus-$1"
  rm -rf "$corpus"
  mkdir -p "$corpus"
  cp "$2"/* "$corpus/"
  echo "== $1 ($3 s) =="
  "$build/tests/fuzz/$1" -max_total_time="$3" -max_len=4096 -timeout=10 -print_final_stats=1 "$corpus" 2>&1 |
    tail -n 12
}
run_target fuzz_scenario "$root/tests/fuzz/corpus" "$seconds"
run_target fuzz_expression "$root/tests/fuzz/corpus_expression" "$(( (seconds + 1) / 2 ))"
