#!/usr/bin/env bash
# Installs the Debian 12 packages sedloss builds, tests and demos with (only what is missing).
set -euo pipefail
packages=(cmake g++ make ccache pkg-config
          libeigen3-dev xtensor-dev doctest-dev libbenchmark-dev
          libtorch-dev libgloo-dev libopenblas0-pthread
          libpng-dev libstb-dev nlohmann-json3-dev libcli11-dev gnuplot-nox
          python3-torch python3-numpy clang libclang-rt-14-dev clang-format)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "installing: ${missing[*]}" >&2
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
