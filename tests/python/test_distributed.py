"""Accumulator.sync and the SEDLoss reducer across 2 processes (Gloo) equal one process."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.distributed as dist

import sedloss
import sedloss.metrics as M
from distributed_data import accumulator_parts, loss_batch
from nested_close import close

HERE = os.path.dirname(os.path.abspath(__file__))
WORLD = 2


@pytest.fixture(scope="module")
def ranks(tmp_path_factory):
    if not dist.is_available() or not dist.is_gloo_available():
        pytest.skip("torch.distributed with Gloo is not available")
    tmp = tmp_path_factory.mktemp("dist")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [HERE] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, os.path.join(HERE, "distributed_worker.py"),
                               str(r), str(WORLD), str(tmp / "store"), str(tmp / f"r{r}.json")],
                              env=env) for r in range(WORLD)]
    for p in procs:
        assert p.wait(timeout=300) == 0
    return [json.loads((tmp / f"r{r}.json").read_text()) for r in range(WORLD)]


@pytest.mark.parametrize("mode", ["exact", "histogram"])
def test_sync_equals_one_process(ranks, mode):
    one = M.Accumulator(mode=mode, kind="log_sigma")
    for part in accumulator_parts(WORLD):
        for pred, gt, log_sigma in part:
            one.update(pred, gt, log_sigma)
    expect = one.compute()
    for r in range(WORLD):
        assert ranks[r][mode + "_pixels"] == one.pixel_count
        # the same pixels merged in rank order; sums differ only by their order
        assert close(ranks[r][mode], expect, 1e-12), mode
    assert ranks[0][mode] == ranks[1][mode]


def test_reducer_gives_the_whole_batch_loss(ranks):
    disp, log_sigma, gt = loss_batch()
    d = [t.clone().requires_grad_() for t in disp]
    s = [t.clone().requires_grad_() for t in log_sigma]
    total, _ = sedloss.SEDLoss()(d, s, gt)
    total.backward()
    half = gt.shape[0] // WORLD
    for r in range(WORLD):
        assert abs(ranks[r]["total"] - float(total)) <= 1e-12 * abs(float(total))
        for k in range(4):
            for mine, full in ((ranks[r]["grad_disp"][k], d[k].grad),
                               (ranks[r]["grad_log_sigma"][k], s[k].grad)):
                part = full[r * half:(r + 1) * half]
                diff = (torch.tensor(mine, dtype=torch.float64) - part).abs().max()
                assert float(diff) <= 1e-12 * float(full.abs().max())
