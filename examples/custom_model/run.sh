#!/usr/bin/env bash
# Installs the built nmpc into a temporary prefix, builds this example as a separate project
# against it with find_package(nmpc), runs it, and checks its files. Arguments: the nmpc build
# directory, a scratch directory.
set -euo pipefail
build="$1"
scratch="$2"
here="$(cd "$(dirname "$0")" && pwd)"
rm -rf "$scratch"
cmake --install "$build" --prefix "$scratch/prefix" > /dev/null
cmake -S "$here" -B "$scratch/build" -DCMAKE_PREFIX_PATH="$scratch/prefix" -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$scratch/build" > /dev/null
"$scratch/build/custom_model" "$scratch/out"
for f in report.md pendulum/multiple-shooting-ipopt/trajectory.csv pendulum/collocation-ipopt/summary.json; do
  [ -s "$scratch/out/$f" ] || { echo "missing $f"; exit 1; }
done
grep -q "| multiple-shooting | ipopt |" "$scratch/out/report.md"
"$scratch/prefix/bin/nmpc" --version
