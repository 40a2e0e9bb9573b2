#!/usr/bin/python3
"""sedloss.reference.model_loss against the plain-torch statement of the reference formula
(tests/python/plain_reference.py, the reference's n×m soft assignment under autograd):
4 scales of 2^20 float32 pixels each, forward + backward, CPU, one thread.

usage: PYTHONPATH=build/python bench/python_model_loss.py [--pixels N] [--repeat R]
Each variant runs in a fresh subprocess; its memory is the growth of the peak resident set
(VmHWM in /proc/self/status) over the resident set after the inputs were made, during the
first forward + backward (which includes the gradient buffers of the inputs). Times are
medians of the wall clock and of the process's CPU time (which a loaded machine inflates less),
with the minor page faults per run (fresh buffers from the allocator).
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from types import SimpleNamespace

HERE = os.path.dirname(os.path.abspath(__file__))
SCALES = 4


def status_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def child(variant, pixels, repeat):
    import torch
    torch.set_num_threads(1)
    sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))
    if variant == "sedloss":
        from sedloss.reference import model_loss
    else:
        import plain_reference

        def model_loss(output, gt, mask, args):
            return plain_reference.model_loss(output, gt, mask, args,
                                              double_gradient_centres=False)
    g = torch.Generator().manual_seed(3)
    side = int(round(pixels ** 0.5))
    shape = (1, side, pixels // side)
    gt = torch.rand(shape, generator=g) * 120 + 0.5
    gt.view(-1)[:: 17] = 0.0  # some pixels without ground truth
    mask = (gt > 0) & (gt < 192)
    disp = [(gt + torch.randn(shape, generator=g) * (1 + k)).requires_grad_()
            for k in range(SCALES)]
    log_sigma = [(0.5 * torch.randn(shape, generator=g)).requires_grad_()
                 for _ in range(SCALES)]
    args = SimpleNamespace(loss_type="UC", inliers=3, mask="soft", n_bins=11, bin_scale="log")
    output = {"disp": disp, "uncert": log_sigma}
    base = status_kib("VmRSS")
    times, cpu, faults = [], [], []
    peak = None
    for i in range(repeat + 1):
        for t in disp + log_sigma:
            t.grad = None
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        start, start_cpu = time.perf_counter(), time.process_time()
        losses = model_loss(output, gt, mask, args)
        losses["loss"].backward()
        elapsed, elapsed_cpu = time.perf_counter() - start, time.process_time() - start_cpu
        if i == 0:
            peak = status_kib("VmHWM") - base
        else:
            times.append(elapsed)
            cpu.append(elapsed_cpu)
            faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
        loss = float(losses["loss"])
        del losses
    print(json.dumps({"variant": variant, "median_s": statistics.median(times),
                      "cpu_s": statistics.median(cpu), "min_s": min(times), "times": times,
                      "faults": statistics.median(faults), "loss": loss, "peak_kib": peak,
                      "pixels": pixels * SCALES}))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pixels", type=int, default=1 << 20, help="pixels per scale")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per variant")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    a = parser.parse_args()
    if a.child:
        child(a.child, a.pixels, a.repeat)
        return
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    results = {}
    for variant, repeat in (("sedloss", a.repeat), ("plain", max(2, a.repeat // 2))):
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", variant,
                              "--pixels", str(a.pixels), "--repeat", str(repeat)],
                             check=True, capture_output=True, text=True, env=env)
        results[variant] = json.loads(out.stdout.strip().splitlines()[-1])
    n = results["sedloss"]["pixels"]
    for r in results.values():
        print(f"{r['variant']:8s} wall {r['median_s'] * 1e3:8.1f} ms (min {r['min_s'] * 1e3:.1f}) "
              f"cpu {r['cpu_s'] * 1e3:8.1f} ms  faults {r['faults']:7.0f}  peak above inputs "
              f"{r['peak_kib'] / 1024:7.1f} MiB = {r['peak_kib'] * 1024 / n:6.1f} B/pixel  "
              f"loss {r['loss']:.6f}")
    ratio = results["plain"]["median_s"] / results["sedloss"]["median_s"]
    ratio_cpu = results["plain"]["cpu_s"] / results["sedloss"]["cpu_s"]
    plain, ours = results["plain"]["loss"], results["sedloss"]["loss"]
    print(f"speed-up {ratio:.1f}x wall, {ratio_cpu:.1f}x cpu on {SCALES} x {a.pixels} pixels "
          f"(forward + backward, one thread); relative loss difference "
          f"{abs(plain - ours) / abs(plain):.1e}")
    with open("/proc/loadavg") as f:
        print("load average:", f.read().strip())


if __name__ == "__main__":
    main()
