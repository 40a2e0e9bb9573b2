#!/usr/bin/python3
"""One SEDNet training step in plain PyTorch, timed per stage like `sednet train --profile`.

The network is the functional GwcNet / SEDNet of tests/sednet/reference_forward.py (the
architecture of examples/sednet/README_model.md, cost volumes filled slice by slice as the
reference's gwcnet.py, BatchNorm on the batch statistics) on the weights of a `sednet train`
checkpoint, made trainable; the loss is the reference's, as restated in
tests/python/plain_reference.py (boolean-mask gather, mean, unbiased std, float32 centres,
n×m soft assignments, kl_div, Laplace NLL over the inliers); Adam (lr 1e-3, betas 0.9, 0.999)
with zero_grad() as the reference's main.py. The uncertainty decoder runs without dropout.
Random images and ground truth (the synthetic pairs' cost is not the question here).

usage: /usr/bin/python3 bench/python_reference_step.py CHECKPOINT [--width 256 --height 128
       --batch 1 --steps 5 --threads 1]
CHECKPOINT: a sednet checkpoint of the network to train (e.g. final.ckpt of a 1-step
`sednet train --max_steps 1 --no_eval` run with the same --maxdisp).
"""
import argparse
import os
import statistics
import sys
import time
from types import SimpleNamespace

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "sednet"))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))
import plain_reference  # noqa: E402
from reference_forward import Net  # noqa: E402

STAGES = ("data", "forward", "loss", "backward", "optimizer", "other")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--maxdisp", type=int, default=192)
    parser.add_argument("--steps", type=int, default=5, help="steps (the first is a warm-up)")
    parser.add_argument("--threads", type=int, default=1)
    a = parser.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(1)
    sd = torch.load(a.checkpoint, map_location="cpu")["model"]
    params = []
    for name, t in sd.items():
        if t.is_floating_point() and not name.endswith(("running_mean", "running_var")):
            t.requires_grad_(True)
            params.append(t)
    net = Net(sd, a.maxdisp, training=True)
    optimizer = torch.optim.Adam(params, lr=1e-3, betas=(0.9, 0.999))
    args = SimpleNamespace(loss_type="UC", inliers=3, mask="soft", n_bins=11, bin_scale="log")
    shape = (a.batch, 3, a.height, a.width)
    steps = []
    for step in range(1, a.steps + 1):
        t = {}
        start = last = time.perf_counter()

        def mark(stage):
            nonlocal last
            now = time.perf_counter()
            t[stage] = t.get(stage, 0.0) + now - last
            last = now

        left, right = torch.randn(shape), torch.randn(shape)
        gt = torch.rand(a.batch, a.height, a.width) * (0.9 * a.maxdisp)
        mask = (gt > 0) & (gt < a.maxdisp)
        mark("data")
        optimizer.zero_grad()
        mark("optimizer")
        disps, sigmas = net.forward(left, right)
        mark("forward")
        losses = plain_reference.model_loss({"disp": disps, "uncert": sigmas}, gt, mask, args,
                                            double_gradient_centres=False)
        mark("loss")
        losses["loss"].backward()
        mark("backward")
        optimizer.step()
        mark("optimizer")
        loss = float(losses["loss"])
        mark("other")
        total = time.perf_counter() - start
        steps.append((t, total))
        print(f"python step {step}: " + " ".join(
            f"{s} {1e3 * t.get(s, 0):.1f} ms ({100 * t.get(s, 0) / total:.1f}%)" for s in STAGES)
            + f"  step {1e3 * total:.1f} ms  loss {loss:.4f}", flush=True)
    rest = steps[1:] or steps
    print(f"python reference: {len(rest)} step(s) after the first (warm-up), torch "
          f"{torch.__version__}, {torch.get_num_threads()} thread(s), {a.batch}x{a.height}x{a.width}")
    print(f"  {'stage':10s} {'mean ms':>10s} {'median ms':>10s}")
    for s in STAGES:
        v = [t.get(s, 0.0) for t, _ in rest]
        print(f"  {s:10s} {1e3 * statistics.mean(v):10.1f} {1e3 * statistics.median(v):10.1f}")
    v = [total for _, total in rest]
    print(f"  {'step':10s} {1e3 * statistics.mean(v):10.1f} {1e3 * statistics.median(v):10.1f}")


if __name__ == "__main__":
    main()
