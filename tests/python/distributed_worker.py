"""One rank of test_distributed.py: Gloo over a file store; writes its results to OUT.

usage: distributed_worker.py RANK WORLD INIT_FILE OUT
Rank r evaluates the r-th part of a fixed data set with an Accumulator per mode, syncs, and
computes the SEDLoss of its part of a batch with the torch.distributed reducer.
"""
import json
import sys

import numpy as np
import torch
import torch.distributed as dist

import sedloss
import sedloss.metrics as M
from distributed_data import accumulator_parts, loss_batch

rank, world, init_file, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
result = {}
for mode in ("exact", "histogram"):
    acc = M.Accumulator(mode=mode, kind="log_sigma")
    for pred, gt, log_sigma in accumulator_parts(world)[rank]:
        acc.update(pred, gt, log_sigma)
    result[mode] = acc.sync().compute()
    result[mode + "_pixels"] = acc.pixel_count

disp, log_sigma, gt = loss_batch()
part = slice(rank * gt.shape[0] // world, (rank + 1) * gt.shape[0] // world)
d = [t[part].clone().requires_grad_() for t in disp]
s = [t[part].clone().requires_grad_() for t in log_sigma]
criterion = sedloss.SEDLoss(reducer=sedloss.distributed_reducer())
total, stats = criterion(d, s, gt[part])
total.backward()
result["total"] = float(total)
result["grad_disp"] = [t.grad.tolist() for t in d]
result["grad_log_sigma"] = [t.grad.tolist() for t in s]
with open(out, "w") as f:
    json.dump(result, f)
dist.destroy_process_group()
