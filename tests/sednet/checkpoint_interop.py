#!/usr/bin/python3
"""Python side of test_checkpoint.cpp (Debian's python3-torch).

usage:
  checkpoint_interop.py check OURS TSV EPOCH names|shapes
      torch.load our save_model_checkpoint file; it must be {'epoch': EPOCH, 'model': OrderedDict}
      (plus, at most, the architecture entries of ARCH_TYPES) with exactly the names of TSV, each
      prefixed 'module.' as nn.DataParallel names them, in order (and its shapes, with "shapes"),
      float32 tensors and int64 scalar num_batches_tracked.
  arch OURS KEY=VALUE...
      the top-level entries KEY of OURS as Python sees them: str(value) == VALUE, of the type
      ARCH_TYPES gives (int for width_divisor, maxdisp, n_bins; float for dropout, inliers).
  reference OURS OUT
      write OUT as the reference trainer does: torch.save({'epoch': 7, 'model': OrderedDict,
      'optimizer': Adam.state_dict()}) (zip format), every other key prefixed 'module.', with the
      values of OURS transformed: floating x -> 2x + 1, integer n -> n + 5.
  legacy OURS OUT
      the same dict of OURS in the pre-1.6 (non-zip) torch.save format.
"""
import collections
import sys

import torch


ARCH_TYPES = {"arch": str, "width_divisor": int, "maxdisp": int, "dropout": float,
              "loss_type": str, "n_bins": int, "bin_scale": str, "inliers": float, "mask": str}
PREFIX = "module."


def check(ours, tsv, epoch, what):
    data = torch.load(ours, map_location="cpu")
    assert {"epoch", "model"} <= set(data.keys()), data.keys()
    assert set(data.keys()) - {"epoch", "model"} <= set(ARCH_TYPES), data.keys()
    assert isinstance(data["model"], collections.OrderedDict), type(data["model"])
    assert data["epoch"] == int(epoch), data["epoch"]
    with open(tsv) as f:
        rows = [line.rstrip("\n").split("\t") for line in f][1:]
    names = [PREFIX + r[0] for r in rows if r and r[0]]
    assert list(data["model"].keys()) == names, "names differ"
    for name, shape in rows:
        t = data["model"][PREFIX + name]
        if name.endswith("num_batches_tracked"):
            assert t.dtype == torch.int64 and t.dim() == 0, name
        else:
            assert t.dtype == torch.float32, name
            if what == "shapes":
                assert "x".join(str(s) for s in t.shape) == shape, (name, t.shape, shape)


def arch(ours, *expected):
    data = torch.load(ours, map_location="cpu")
    for item in expected:
        key, value = item.split("=", 1)
        assert key in data, (key, data.keys())
        assert type(data[key]) is ARCH_TYPES[key], (key, type(data[key]))
        assert str(data[key]) == value, (key, data[key], value)


def transformed(ours):
    model = torch.load(ours, map_location="cpu")["model"]
    out = collections.OrderedDict()
    for i, (k, v) in enumerate(model.items()):
        k = k[len(PREFIX):] if k.startswith(PREFIX) else k
        key = (PREFIX if i % 2 == 0 else "") + k
        out[key] = v * 2 + 1 if v.is_floating_point() else v + 5
    return out


def reference(ours, out):
    model = transformed(ours)
    params = [torch.nn.Parameter(v.clone()) for v in model.values() if v.is_floating_point()]
    optimizer = torch.optim.Adam(params, lr=1e-3, betas=(0.9, 0.999))
    loss = sum((p * p).sum() for p in params)
    loss.backward()
    optimizer.step()
    torch.save({"epoch": 7, "model": model, "optimizer": optimizer.state_dict()}, out)


def legacy(ours, out):
    torch.save({"epoch": 7, "model": transformed(ours)}, out, _use_new_zipfile_serialization=False)


if __name__ == "__main__":
    torch.set_num_threads(1)
    {"check": check, "arch": arch, "reference": reference, "legacy": legacy}[sys.argv[1]](*sys.argv[2:])
