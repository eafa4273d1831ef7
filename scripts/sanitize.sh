#!/usr/bin/env bash
# Builds the test suite with AddressSanitizer and UndefinedBehaviorSanitizer (gcc) into
# build-asan/ and runs it under ctest. Any sanitizer report fails the run.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${NMPC_ASAN_BUILD_DIR:-$root/build-asan}"
# The Python package stays out (NMPC_BUILD_PYTHON=OFF, also CMake's default with NMPC_SANITIZE): Debian's
# python3 is not built with ASan, so an ASan libnmpc can only be loaded into it with libasan
# preloaded into the whole interpreter, which then reports on CPython and numpy rather than on us.
# The Python tests (label `python`) run in the Release suite.
# -O1 -g1 (line tables only), not RelWithDebInfo's -O2 -g: gcc's instrumented -O2 took 315 s on
# riccati_ipm.cpp alone (its size-specialized kernels) and 82 s on test_sqp_solver.cpp, -O1 -g1
# 33 s and 42 s; the reports keep their file:line stack traces.
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
  -DNMPC_SANITIZE=ON -DNMPC_BUILD_BENCHMARKS=OFF -DNMPC_BUILD_PYTHON=OFF > /dev/null
cmake --build "$build" -j "$(nproc)"
# IPOPT, MUMPS and the Fortran runtime are not instrumented; their allocations are not ours to
# report as leaks, so leak detection stays off; every other ASan and UBSan check is on.
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
# The statistical tests (the QP's cross-check against IPOPT, the Monte Carlo closed loops) run a
# twentieth of their instances here: every code path still runs under the sanitizers, and the
# Release suite asserts the statistics on the full counts (tests/support/test_budget.hpp).
export NMPC_TEST_FRACTION="${NMPC_TEST_FRACTION:-0.05}"
cd "$build"
ctest --output-on-failure -j 2 -E install_consumer
