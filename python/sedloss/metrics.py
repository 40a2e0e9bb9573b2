"""Stereo uncertainty metrics with the definitions and JSON keys of ``sedloss-eval --json``
(tools/README.md): EPE, D1, thres-k, APE, Pearson, the KL distribution-match score, the
density-EPE / density-D1 curves and AUCs, sparsification (AUSE, AURG).

``evaluate`` scores one image in memory (numpy arrays or tensors), ``evaluate_files`` files,
directories or a list file as the tool reads them (PFM, NPY, KITTI 16-bit PNG, Virtual KITTI 2
depth), and ``Accumulator`` pools images over a data set (and over the ranks of a
torch.distributed job with ``sync``). All of them run the C++ evaluation library.
"""
import json

import numpy as np

from . import _C
from . import _checks

KINDS = ("sigma", "log_sigma", "confidence")
MODES = ("exact", "histogram")


def _as_array(name, value, dtype=None):
    """numpy array (or torch tensor, detached and moved to the CPU) of a real dtype."""
    try:
        import torch
        if isinstance(value, torch.Tensor):
            value = value.detach().cpu().numpy()
    except ImportError:  # pragma: no cover - torch is a dependency of the package
        pass
    if not isinstance(value, np.ndarray):
        raise TypeError(f"{name} must be a numpy array or a torch.Tensor, got "
                        f"{type(value).__name__}")
    if value.dtype.kind not in "fiub":
        raise TypeError(f"{name} must hold real numbers, got dtype {value.dtype}")
    return value if dtype is None else np.ascontiguousarray(value, dtype=dtype)


def _same_shape(name, value, ref_name, ref):
    if value.shape != ref.shape:
        raise ValueError(f"{name} has shape {value.shape}, expected {ref.shape} (the shape of "
                         f"{ref_name})")


def _check_common(kind, max_disp):
    _checks.choice("kind", kind, KINDS)
    return _checks.real("max_disp", max_disp, positive=True)


def evaluate(disp, gt, uncertainty=None, kind="sigma", max_disp=192, accumulator="exact"):
    """Every metric of one image, pooled over its valid pixels (0 < gt < max_disp).

    ``uncertainty`` is σ, log σ or a confidence (higher = more certain) as ``kind`` says, or
    None (only the disparity metrics and the optimal curves). Inputs are evaluated in float32,
    as sedloss-eval reads its files. Returns the dict of ``sedloss-eval --json`` for that one
    image: "epe", "d1", "thres1".."thres3", "ape_mean", "ape_median", "auc_opt", "auc_est",
    "auc_d1_opt", "auc_d1_est", "ause", "aurg", "pearson", "kl", the curves, "meta",
    "per_image_mean", ...; None where a value does not exist.
    """
    max_disp = _check_common(kind, max_disp)
    _checks.choice("accumulator", accumulator, MODES)
    d = _as_array("disp", disp, np.float32)
    g = _as_array("gt", gt, np.float32)
    _same_shape("disp", d, "gt", g)
    u = None
    if uncertainty is not None:
        u = _as_array("uncertainty", uncertainty, np.float32)
        _same_shape("uncertainty", u, "disp", d)
    if d.size == 0:
        raise ValueError("disp is empty")
    return json.loads(_C.evaluate_arrays(d, g, u, kind, max_disp, accumulator))


def evaluate_files(disp=None, gt=None, uncertainty=None, *, kind="sigma", list_file=None,
                   root=None, max_disp=192, gt_format="auto", crop=None, per_image=False,
                   accumulator="exact"):
    """``sedloss-eval`` as a function: returns the dict its ``--json`` writes.

    ``disp``, ``gt``, ``uncertainty``: files, or directories whose files are matched by name
    (or stem); or ``list_file`` with one "prediction ground_truth [uncertainty]" per line
    (relative to ``root``). ``kind``: what the uncertainty maps hold ("sigma", "log_sigma",
    "confidence"). ``gt_format``: "auto" (by extension: .pfm, .npy, .png = KITTI 16-bit,
    depth_*.png = Virtual KITTI 2), "kitti", "pfm", "vkitti2", "npy". ``crop``: "X,Y,W,H" or
    "W,H" (the bottom-left window). ``per_image``: add the "images" list. Unreadable or
    mismatched files raise OSError naming the file.
    """
    max_disp = _check_common(kind, max_disp)
    _checks.choice("gt_format", gt_format, ("auto", "kitti", "pfm", "vkitti2", "npy"))
    _checks.choice("accumulator", accumulator, MODES)
    _checks.flag("per_image", per_image)
    if list_file is None:
        if disp is None or gt is None:
            raise ValueError("evaluate_files needs disp and gt (or list_file)")
    elif disp is not None or gt is not None or uncertainty is not None:
        raise ValueError("pass either list_file or disp / gt / uncertainty, not both")

    def path(name, value):
        if value is None:
            return ""
        if not isinstance(value, (str, bytes)) and not hasattr(value, "__fspath__"):
            raise TypeError(f"{name} must be a path, got {type(value).__name__}")
        import os
        return os.fsdecode(value)

    if crop is not None and not isinstance(crop, str):
        crop = ",".join(str(int(v)) for v in crop)
    text = _C.evaluate_files(path("disp", disp), path("gt", gt), path("uncertainty", uncertainty),
                             path("list_file", list_file), path("root", root), kind, max_disp,
                             gt_format, crop or "", per_image, accumulator)
    return json.loads(text)


class Accumulator:
    """Pools the pixels of many images; ``compute()`` gives the metrics of all of them.

    ``mode``: "exact" (stores the valid pixels, 32 bytes each; the exact metrics) or
    "histogram" (memory bounded independently of the pixel count, ≈ 7 MB with ``key_bits``
    16; the AUCs within the bounds it reports in "auc_error_bounds", see
    include/sedloss/metrics/accumulator.hpp). ``kind``: "sigma", "log_sigma", "confidence"
    or "none". Two accumulators merge when their settings are equal; an accumulator pickles
    (its C++ byte serialisation) and ``sync()`` combines the accumulators of all ranks of a
    torch.distributed job.
    """

    def __init__(self, mode="exact", kind="sigma", max_disp=192, key_bits=16):
        _checks.choice("mode", mode, MODES)
        _checks.choice("kind", kind, KINDS + ("none",))
        max_disp = _checks.real("max_disp", max_disp, positive=True)
        key_bits = _checks.integer("key_bits", key_bits, minimum=8)
        self._settings = (mode, kind, max_disp, key_bits)
        self._acc = _C.Accumulator(mode, kind, max_disp, key_bits)

    mode = property(lambda self: self._settings[0])
    kind = property(lambda self: self._settings[1])
    max_disp = property(lambda self: self._settings[2])

    @property
    def pixel_count(self):
        """Valid pixels added so far."""
        return self._acc.pixel_count

    def update(self, disp, gt, uncertainty=None, mask=None):
        """Adds one image (or batch): arrays / tensors of one shape; ``mask`` (optional,
        nonzero = valid) replaces the rule 0 < gt < max_disp. float64 input stays float64."""
        d = _as_array("disp", disp)
        dtype = np.float64 if d.dtype == np.float64 else np.float32
        d = np.ascontiguousarray(d, dtype=dtype)
        g = _as_array("gt", gt, dtype)
        _same_shape("disp", d, "gt", g)
        u = None
        if self.kind != "none":
            if uncertainty is None:
                raise ValueError(f"uncertainty is None but the accumulator's kind is "
                                 f"{self.kind!r}")
            u = _as_array("uncertainty", uncertainty, dtype)
            _same_shape("uncertainty", u, "disp", d)
        elif uncertainty is not None:
            raise ValueError("uncertainty given to an accumulator of kind 'none'")
        m = None
        if mask is not None:
            m = _as_array("mask", mask)
            _same_shape("mask", m, "disp", d)
            m = np.ascontiguousarray(m != 0, dtype=np.uint8)
        add = self._acc.add_float64 if dtype == np.float64 else self._acc.add_float32
        add(d, g, u, m)
        return self

    def compute(self):
        """The metrics of every pixel added: the top-level keys of ``sedloss-eval --json``
        ("n_pixels", "epe", "d1", ..., "meta")."""
        out = json.loads(self._acc.report_json())
        out.pop("per_image_mean", None)
        out.get("meta", {}).pop("n_images", None)
        return out

    def merge(self, other):
        """Adds the pixels of another Accumulator with the same settings."""
        if not isinstance(other, Accumulator):
            raise TypeError(f"other must be an Accumulator, got {type(other).__name__}")
        if other._settings != self._settings:
            raise ValueError(f"other has settings {other._settings}, this accumulator "
                             f"{self._settings} (mode, kind, max_disp, key_bits)")
        self._acc.merge(other._acc)
        return self

    def reset(self):
        """Forgets every pixel (the settings stay)."""
        self._acc = _C.Accumulator(*self._settings)
        return self

    def __getstate__(self):
        return {"settings": self._settings, "state": self._acc.serialize()}

    def __setstate__(self, state):
        self._settings = tuple(state["settings"])
        self._acc = _C.Accumulator.deserialize(state["state"])

    def sync(self, group=None):
        """Replaces this accumulator by the merge, in rank order, of the accumulators of every
        rank of ``group`` (default: the whole job); all ranks must call it, and all end with
        the same state. Uses torch.distributed.all_gather (CPU tensors, or the current CUDA
        device for NCCL)."""
        import torch
        import torch.distributed as dist
        if not (dist.is_available() and dist.is_initialized()):
            raise RuntimeError("sync: torch.distributed is not initialised "
                               "(call torch.distributed.init_process_group first)")
        device = torch.device("cpu")
        if dist.get_backend(group) == "nccl":
            device = torch.device("cuda", torch.cuda.current_device())
        data = torch.frombuffer(bytearray(self._acc.serialize()), dtype=torch.uint8)
        world = dist.get_world_size(group)
        size = torch.tensor([data.numel()], dtype=torch.int64, device=device)
        sizes = [torch.zeros_like(size) for _ in range(world)]
        dist.all_gather(sizes, size, group=group)
        sizes = [int(s.item()) for s in sizes]
        padded = torch.zeros(max(sizes), dtype=torch.uint8, device=device)
        padded[:data.numel()] = data.to(device)
        gathered = [torch.empty_like(padded) for _ in range(world)]
        dist.all_gather(gathered, padded, group=group)
        merged = None
        for n, t in zip(sizes, gathered):
            part = _C.Accumulator.deserialize(t[:n].cpu().numpy().tobytes())
            if merged is None:
                merged = part
            else:
                merged.merge(part)
        self._acc = merged
        return self

    def __repr__(self):
        mode, kind, max_disp, key_bits = self._settings
        return (f"Accumulator(mode={mode!r}, kind={kind!r}, max_disp={max_disp}, "
                f"key_bits={key_bits}, pixels={self.pixel_count})")
