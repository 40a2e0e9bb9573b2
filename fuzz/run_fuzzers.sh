#!/usr/bin/env bash
# Runs every libFuzzer target of a fuzz build for a bounded time.
#   fuzz/run_fuzzers.sh BUILD_DIR [SECONDS_PER_TARGET]   (default 20 s)
# BUILD_DIR was configured with: -DCMAKE_CXX_COMPILER=clang++ -DSEDLOSS_BUILD_FUZZERS=ON
set -euo pipefail
build=${1:?usage: run_fuzzers.sh BUILD_DIR [SECONDS]}
seconds=${2:-20}
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
targets=(fuzz_read_pfm fuzz_read_npy fuzz_read_png8 fuzz_read_kitti_disparity fuzz_read_vkitti2_disparity
         fuzz_read_png_scalar fuzz_accumulator fuzz_read_checkpoint)
cmake --build "$build" --target fuzz_seeds "${targets[@]}" -j2
for t in "${targets[@]}"; do
  corpus="$build/fuzz/corpus/$t"
  work="$build/fuzz/work/$t"
  mkdir -p "$work"
  # committed inputs (fuzz/corpus/<target>/: regressions and seeds) are read, never written
  corpora=("$corpus")
  [[ -d "$here/corpus/$t" ]] && corpora+=("$here/corpus/$t")
  echo "== $t ($seconds s)"
  # -rss_limit_mb: any allocation the size limits should have prevented fails the run
  "$build/fuzz/$t" -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=1536 \
      -print_final_stats=1 "$work" "${corpora[@]}"
done
