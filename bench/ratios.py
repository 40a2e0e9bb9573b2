#!/usr/bin/python3
"""Ratios of the sedloss benchmarks from ONE Google Benchmark JSON file.

    sedloss_bench --benchmark_format=json --benchmark_repetitions=5 \
        --benchmark_report_aggregates_only=true > bench.json
    /usr/bin/python3 bench/ratios.py bench.json

Uses the median aggregate of each benchmark when the run has repetitions, else the single
result; times are real (wall-clock) times, as the benchmarks are registered with UseRealTime.
Standard library only.
"""
import json
import sys


def load(path):
    with open(path) as f:
        doc = json.load(f)
    times, rates = {}, {}
    has_median = any(b.get("aggregate_name") == "median" for b in doc["benchmarks"])
    for b in doc["benchmarks"]:
        if b.get("error_occurred"):
            continue
        if has_median and b.get("aggregate_name") != "median":
            continue
        if not has_median and b.get("run_type") == "aggregate":
            continue
        name = b.get("run_name", b["name"]).replace("/real_time", "")
        unit = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}[b.get("time_unit", "ns")]
        times[name] = b["real_time"] * unit
        if "items_per_second" in b:
            rates[name] = b["items_per_second"]
    return doc.get("context", {}), times, rates


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    context, t, rates = load(sys.argv[1])
    print("machine: %s CPUs @ %s MHz, load %s" % (context.get("num_cpus"), context.get("mhz_per_cpu"),
                                                context.get("load_avg")))
    for key in sorted(k for k in context if k.startswith("sedloss.")):
        print("%-24s %s" % (key, context[key]))
    print()

    def ratio(label, a, b, target=None, higher_is_better=True):
        if a not in t or b not in t:
            print("%-52s  (missing: %s)" % (label, a if a not in t else b))
            return
        r = t[a] / t[b]
        verdict = ""
        if target is not None:
            ok = r >= target if higher_is_better else r <= target
            verdict = "  target %s %g: %s" % (">=" if higher_is_better else "<=", target,
                                               "met" if ok else "NOT met")
        print("%-52s %8.2f   (%.4g s / %.4g s)%s" % (label, r, t[a], t[b], verdict))

    n20, n22 = 1 << 20, 1 << 22
    print("Targets")
    ratio("TorchAutograd / Fused, n = 2^20, 1 thread", "BM_SedLoss_TorchAutograd/%d/1" % n20,
          "BM_SedLoss_Fused/%d/1" % n20, 40)
    ratio("TorchAutograd / Fused, n = 2^22, 2 threads", "BM_SedLoss_TorchAutograd/%d/2" % n22,
          "BM_SedLoss_Fused/%d/2" % n22)
    for n in (n20, n22):
        ratio("Fused / StreamFloor, n = %d, 1 thread" % n, "BM_SedLoss_Fused/%d/1" % n,
              "BM_StreamFloor/%d" % n, 6 if n == n22 else None, higher_is_better=False)
    ratio("TorchAutograd / Aten (force_aten), n = 2^20, 1 thread",
          "BM_SedLoss_TorchAutograd/%d/1" % n20, "BM_SedLoss_Aten/%d/1" % n20, 3)
    ratio("Fused / ExpFloor, n = 2^20, 1 thread", "BM_SedLoss_Fused/%d/1" % n20,
          "BM_ExpFloor/%d" % n20, 2, higher_is_better=False)
    ratio("SoftAUC_JAC / SedLoss_JAC, n = 2^20, 1 thread", "BM_SoftAUC_JAC/%d" % n20,
          "BM_SedLoss_JAC/%d" % n20, 2, higher_is_better=False)
    auc_sizes = sorted(int(k.split("/")[1]) for k in t if k.startswith("BM_Auc_Exact/"))
    if auc_sizes:
        big = auc_sizes[-1]
        ratio("Auc_Sort / Auc_Exact, n = %d (largest)" % big, "BM_Auc_Sort/%d" % big,
              "BM_Auc_Exact/%d" % big, 5)
    for k in sorted(rates):
        if k.startswith("BM_Accumulator_Add/"):
            r = rates[k] / 1e6
            print("%-52s %8.1f M pixels/s  target >= 200: %s" % (k, r, "met" if r >= 200 else "NOT met"))

    print("\nAll sizes and thread counts")
    for n in (1 << 16, n20, n22):
        for threads in (1, 2):
            ratio("TorchAutograd / Fused, n = %d, %d thread(s)" % (n, threads),
                  "BM_SedLoss_TorchAutograd/%d/%d" % (n, threads), "BM_SedLoss_Fused/%d/%d" % (n, threads))
        ratio("Fused / ExpFloor, n = %d, 1 thread" % n, "BM_SedLoss_Fused/%d/1" % n, "BM_ExpFloor/%d" % n)
        ratio("Fused 1 thread / 2 threads (speed-up), n = %d" % n, "BM_SedLoss_Fused/%d/1" % n,
              "BM_SedLoss_Fused/%d/2" % n)
        ratio("Torch 1 thread / 2 threads (speed-up), n = %d" % n, "BM_SedLoss_TorchAutograd/%d/1" % n,
              "BM_SedLoss_TorchAutograd/%d/2" % n)
        for threads in (1, 2):
            ratio("TorchAutograd / Aten, n = %d, %d thread(s)" % (n, threads),
                  "BM_SedLoss_TorchAutograd/%d/%d" % (n, threads), "BM_SedLoss_Aten/%d/%d" % (n, threads))
    for n in auc_sizes:
        ratio("Auc_Sort / Auc_Exact, n = %d" % n, "BM_Auc_Sort/%d" % n, "BM_Auc_Exact/%d" % n)
    scaling = {}
    for k in t:
        if k.startswith("BM_SedLoss_Scaling/"):
            _, n, m = k.split("/")
            scaling[(int(n), int(m))] = t[k] / int(n) * 1e9
    if scaling:
        sizes = sorted({n for n, _ in scaling})
        bin_counts = sorted({m for _, m in scaling})
        print("\nScaling, 1 thread: ns per pixel (in brackets: / the same m at 2^20)")
        print("%-10s" % "n" + "".join("%18s" % ("m = %d" % m) for m in bin_counts))
        for n in sizes:
            cells = []
            for m in bin_counts:
                v, ref = scaling.get((n, m)), scaling.get((n20, m))
                cells.append("%18s" % ("-" if v is None else
                                       "%.2f (%.2f)" % (v, v / ref) if ref else "%.2f" % v))
            print("%-10s" % ("2^%d" % (n.bit_length() - 1)) + "".join(cells))
    print("\nEach operation: forward + gradients / forward")
    for op in ("Moments", "SoftHistogram", "NllMean", "SedLoss", "APELoss", "SoftAUC"):
        for n in (1 << 16, n20):
            ratio("%s_JAC / %s, n = %d" % (op, op, n), "BM_%s_JAC/%d" % (op, n), "BM_%s/%d" % (op, n))
    print("\nMedian times")
    for k in sorted(t):
        extra = ("   %.1f M items/s" % (rates[k] / 1e6)) if k in rates else ""
        print("%-44s %12.4f ms%s" % (k, t[k] * 1e3, extra))


if __name__ == "__main__":
    main()
