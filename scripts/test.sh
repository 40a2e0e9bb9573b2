#!/usr/bin/env bash
# Builds sedloss and runs its whole test suite (installing missing Debian packages first).
#   scripts/test.sh              Release build in build/, every test
#   scripts/test.sh --sanitize   ASan+UBSan build of everything that needs no LibTorch, in build-asan/
#   scripts/test.sh --fuzz SECS  builds the libFuzzer targets with clang and runs each for SECS seconds
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
mode=test
fuzz_seconds=20
case "${1:-}" in
  --sanitize) mode=sanitize ;;
  --fuzz) mode=fuzz; fuzz_seconds=${2:-20} ;;
  "") ;;
  *) echo "usage: $0 [--sanitize | --fuzz SECONDS]" >&2; exit 2 ;;
esac

"$root/scripts/install-deps.sh" test

jobs=$(nproc 2>/dev/null || echo 2)
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
# Paths below the root enter the cache relative to it: a copy of the tree elsewhere (as CI
# makes) reuses what this one compiled.
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$root}

case "$mode" in
  test)
    build=${SEDLOSS_BUILD_DIR:-$root/build}
    cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release "${launcher[@]}"
    cmake --build "$build" -j"$jobs"
    ctest --test-dir "$build" --output-on-failure -j"$jobs" --timeout 900
    ;;
  sanitize)
    build=$root/build-asan
    cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo "${launcher[@]}" \
      -DSEDLOSS_SANITIZE=address,undefined -DSEDLOSS_WITH_TORCH=OFF \
      -DSEDLOSS_BUILD_EXAMPLES=OFF -DSEDLOSS_BUILD_BENCH=OFF
    cmake --build "$build" -j"$jobs"
    ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
      ctest --test-dir "$build" --output-on-failure -j"$jobs" -LE package
    ;;
  fuzz)
    build=$root/build-fuzz
    cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
      -DSEDLOSS_BUILD_FUZZERS=ON -DSEDLOSS_BUILD_TESTS=OFF -DSEDLOSS_WITH_TORCH=OFF \
      -DSEDLOSS_BUILD_EXAMPLES=OFF -DSEDLOSS_BUILD_BENCH=OFF -DSEDLOSS_BUILD_TOOLS=OFF
    cmake --build "$build" -j"$jobs"
    "$root/fuzz/run_fuzzers.sh" "$build" "$fuzz_seconds"
    ;;
esac
