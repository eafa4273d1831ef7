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
# The installed program compiles a scenario file's text model against the installed headers.
NMPC_CACHE_DIR="$scratch/jit-cache" "$scratch/prefix/bin/nmpc" run \
  "$scratch/prefix/share/nmpc/examples/quadruple_tank.toml" --method sl --out "$scratch/text-model" > /dev/null
[ -s "$scratch/text-model/summary.json" ] || { echo "missing text-model summary.json"; exit 1; }
ls "$scratch/jit-cache"/*.so > /dev/null
