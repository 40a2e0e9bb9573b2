#!/usr/bin/env bash
# The README's main job: train SEDNet (reduced width) on synthetic stereo for a few minutes on
# the CPU, evaluate it against the untrained network, and write a report folder.
#   scripts/demo.sh [REPORT_DIR]          (default: demo-report/)
# Environment: SEDNET_DEMO_STEPS (training steps, default 600), SEDNET_DEMO_THREADS (default:
# half the cores, at least 1), SEDLOSS_BUILD_DIR (default build/).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
report=$(realpath -m "${1:-demo-report}")
steps=${SEDNET_DEMO_STEPS:-600}
# One LibTorch thread per two cores: on 2-vCPU machines the second thread shares the first one's
# arithmetic units (no speed-up measured), and GNU OpenMP's spinning made 2-thread steps 5-10x
# slower whenever anything else ran on the machine.
cores=$(nproc 2>/dev/null || echo 2)
threads=${SEDNET_DEMO_THREADS:-$(( cores > 2 ? cores / 2 : 1 ))}
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
build=${SEDLOSS_BUILD_DIR:-$root/build}
start=$(date +%s)

echo "== 1/4 dependencies (Debian packages)"
"$root/scripts/install-deps.sh" demo

echo "== 2/4 building the sednet target in $build (Release)"
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" >/dev/null
cmake --build "$build" --target sednet -j"$(nproc 2>/dev/null || echo 2)"
sednet=$build/examples/sednet/sednet

# Reduced-width SEDNet (~0.4 M parameters), 128x64 synthetic pairs, disparities below 32 px.
net=(--model gwcnet-gcs --reduced --maxdisp 32)
data=(--dataset synthetic --synthetic_test 16 --test_w 128 --test_h 64 --seed 1)
rm -rf "$report"
mkdir -p "$report"

echo "== 3/4 training for $steps steps on $threads thread(s)"
"$sednet" train "${net[@]}" "${data[@]}" --crop_w 128 --crop_h 64 --batch_size 2 \
  --synthetic_train 4000 --epochs 1 --max_steps "$steps" --lr 1e-3 --lrepochs "100:2" \
  --loss_type UC --bin_scale log --n_bins 11 --inliers 3 --mask soft \
  --summary_freq 25 --sample_images 4 --threads "$threads" --logdir "$report/train"

echo "== 4/4 evaluating the untrained and the trained network on the same 16 test pairs"
"$sednet" eval "${net[@]}" "${data[@]}" --threads "$threads" --random_weights --out "$report/untrained"
"$sednet" eval "${net[@]}" "${data[@]}" --threads "$threads" --loadckpt "$report/train/final.ckpt" \
  --out "$report/trained"

/usr/bin/python3 - "$report" "$(( $(date +%s) - start ))" <<'EOF' || true
import json, sys
report, seconds = sys.argv[1], int(sys.argv[2])
before = json.load(open(f"{report}/untrained/metrics.json"))
after = json.load(open(f"{report}/trained/metrics.json"))
def f(v): return "n/a" if v is None else f"{v:.3f}"
print()
print(f"{'':24s}{'untrained':>12s}{'trained':>12s}")
for key, name in [("epe", "EPE [px]"), ("d1", "D1 [fraction]"), ("thres3", "Thres3 [fraction]"),
                  ("ape_mean", "APE [px]"), ("auc_opt", "AUC opt."), ("auc_est", "AUC est."),
                  ("auc_random", "AUC random uncertainty")]:
    print(f"{name:24s}{f(before.get(key)):>12s}{f(after.get(key)):>12s}")
print()
print(f"EPE fell from {f(before['epe'])} to {f(after['epe'])} px; "
      f"AUC est. {f(after['auc_est'])} vs {f(after['auc_random'])} for a random uncertainty "
      f"(optimum {f(after['auc_opt'])}).")
print(f"report: {report}/trained (metrics.json, plots/density_epe.png, images/)  total {seconds // 60} min {seconds % 60} s")
EOF
