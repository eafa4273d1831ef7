#!/usr/bin/env bash
# Cases per second of `nmpc sweep` with 1 and 2 worker processes and with `mpirun -n 2`, on the
# VdP sweep (ms:sqp, dc:sqp, sl:qp) and the CSTR k0 sweep (every pair), each shortened to a fixed
# number of cases, measured back to back in this run. Usage: sweep_scaling.sh BUILD_DIR [CASES]
set -euo pipefail
build="${1:?usage: sweep_scaling.sh BUILD_DIR [VDP_CASES]}"
vdp_cases="${2:-600}"
root="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
sed "s/^samples = 10000/samples = $vdp_cases/" "$root/examples/vdp_sweep.toml" > "$work/vdp.toml"
sed "s/^samples = 200/samples = $(( vdp_cases / 20 ))/" "$root/examples/cstr_k0_sweep.toml" > "$work/cstr.toml"
mpi=(mpirun --oversubscribe --mca btl self,vader,tcp --mca btl_tcp_if_include lo --mca oob_tcp_if_include lo)
[ "$(id -u)" -eq 0 ] && mpi+=(--allow-run-as-root)
rate() {  # label, cases, command...
  local label="$1" cases="$2"
  shift 2
  local start end
  start=$(date +%s.%N)
  "$@" > /dev/null 2>&1
  end=$(date +%s.%N)
  awk -v l="$label" -v n="$cases" -v a="$start" -v b="$end" \
    'BEGIN { printf "%-28s %8.2f cases/s  (%d cases in %.1f s)\n", l, n / (b - a), n, b - a }'
}
for s in vdp cstr; do
  n=$(grep -m1 '^samples' "$work/$s.toml" | awk '{print $3}')
  rate "$s --jobs 1" "$n" "$build/nmpc" sweep "$work/$s.toml" --jobs 1 --out "$work/$s-j1"
  rate "$s --jobs 2" "$n" "$build/nmpc" sweep "$work/$s.toml" --jobs 2 --out "$work/$s-j2"
  if command -v mpirun > /dev/null; then
    rate "$s mpirun -n 2" "$n" "${mpi[@]}" -n 2 "$build/nmpc" sweep "$work/$s.toml" --out "$work/$s-mpi2"
  fi
done
