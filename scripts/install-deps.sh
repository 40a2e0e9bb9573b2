#!/usr/bin/env bash
# Installs the Debian 12 packages sedloss needs (only what is missing).
#   scripts/install-deps.sh demo   what scripts/demo.sh needs: build the sednet trainer and plot
#   scripts/install-deps.sh test   that, plus what the whole test suite needs (scripts/test.sh);
#                                  the default
set -euo pipefail
demo=(cmake g++ make ccache pkg-config doctest-dev
      libtorch-dev libgloo-dev libopenblas0-pthread
      libpng-dev libstb-dev nlohmann-json3-dev libcli11-dev gnuplot-nox python3)
# Only for the tests: the optional back-ends, the benchmarks, the Python references and
# decoders, the Python package's build, the sanitizer / fuzzer / format tools.
test_only=(libeigen3-dev xtensor-dev libbenchmark-dev
           python3-torch python3-numpy python3-protobuf clang libclang-rt-14-dev clang-format
           pybind11-dev python3-dev python3-pytest python3-venv)
case "${1:-test}" in
  demo) packages=("${demo[@]}") ;;
  test) packages=("${demo[@]}" "${test_only[@]}") ;;
  *) echo "usage: $0 [demo|test]" >&2; exit 2 ;;
esac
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
