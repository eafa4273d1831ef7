#!/usr/bin/env bash
# Installs the Debian packages nmpc needs, only those missing (idempotent). Run as root (or with sudo).
set -euo pipefail
packages=(build-essential cmake pkg-config libeigen3-dev coinor-libipopt-dev libsundials-dev
          libtomlplusplus-dev nlohmann-json3-dev libcli11-dev libgtest-dev libbenchmark-dev
          python3 python3-dev python3-matplotlib python3-numpy python3-pytest pybind11-dev python3-pybind11 clang
          libclang-rt-14-dev libopenmpi-dev openmpi-bin)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
