"""sedloss.metrics against the numpy/torch re-statement of the reference evaluation
(tests/tools/reference_eval.py), against sedloss-eval's own JSON, and the Accumulator."""
import json
import math
import os
import pickle
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
import torch

import sedloss.metrics as M
from nested_close import close

HERE = os.path.dirname(os.path.abspath(__file__))
REFERENCE_EVAL = os.path.join(HERE, "..", "tools", "reference_eval.py")


def scene(h=60, w=90, seed=0):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(1.0, 80.0, (h, w)).astype(np.float32)
    gt[:5] = 0.0                       # no ground truth
    gt[5, :10] = 300.0                 # beyond max_disp
    sigma = rng.uniform(0.2, 3.0, (h, w)).astype(np.float32)
    pred = (gt + rng.laplace(0.0, 1.0, (h, w)) * sigma).astype(np.float32)
    return pred, gt, np.log(sigma).astype(np.float32)


def test_evaluate_matches_reference_statement(tmp_path):
    pred, gt, log_sigma = scene(120, 200, 42)
    ours = M.evaluate(torch.from_numpy(pred), gt, log_sigma, kind="log_sigma")
    for name, a in (("p", pred), ("g", gt), ("s", log_sigma)):
        np.save(tmp_path / f"{name}.npy", a)
    (tmp_path / "ours.json").write_text(json.dumps(ours))
    run = subprocess.run([sys.executable, REFERENCE_EVAL, str(tmp_path / "p.npy"),
                          str(tmp_path / "g.npy"), str(tmp_path / "s.npy"),
                          str(tmp_path / "ours.json"), "1e-5"],
                         capture_output=True, text=True)
    print(run.stdout, run.stderr)
    assert run.returncode == 0


def test_evaluate_has_the_keys_and_values_of_sedloss_eval(tmp_path):
    exe = os.environ.get("SEDLOSS_EVAL_EXE", "")
    if not os.path.exists(exe):
        pytest.skip("sedloss-eval not built (SEDLOSS_EVAL_EXE)")
    pred, gt, log_sigma = scene(50, 70, 3)
    for name, a in (("p", pred), ("g", gt), ("s", log_sigma)):
        np.save(tmp_path / f"{name}.npy", a)
    out = tmp_path / "tool.json"
    subprocess.run([exe, "--disp", str(tmp_path / "p.npy"), "--gt", str(tmp_path / "g.npy"),
                    "--log-uncert", str(tmp_path / "s.npy"), "--json", str(out), "--quiet"],
                   check=True, capture_output=True)
    tool = json.loads(out.read_text())
    ours = M.evaluate(pred, gt, log_sigma, kind="log_sigma")
    assert set(ours) == set(tool)
    assert close(ours, tool, 1e-12)


def write_pfm(path, a):
    h, w = a.shape
    with open(path, "wb") as f:
        f.write(f"Pf\n{w} {h}\n-1.0\n".encode())
        f.write(np.ascontiguousarray(a[::-1], dtype="<f4").tobytes())


def write_kitti_png(path, a):
    """16-bit grayscale PNG of round(256·a) (0 = no ground truth), written by hand."""
    h, w = a.shape
    v = np.clip(np.round(a * 256.0), 0, 65535).astype(">u2")
    raw = b"".join(b"\x00" + v[y].tobytes() for y in range(h))

    def chunk(tag, data):
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_evaluate_files_npy_pfm_png(tmp_path):
    pred, gt, log_sigma = scene(40, 64, 9)
    gt_png = np.round(gt * 256.0) / 256.0  # what the 16-bit PNG holds
    np.save(tmp_path / "p.npy", pred)
    write_pfm(tmp_path / "p.pfm", pred)
    write_pfm(tmp_path / "s.pfm", log_sigma)
    write_kitti_png(tmp_path / "g.png", gt)
    np.save(tmp_path / "g.npy", gt_png.astype(np.float32))
    expect = M.evaluate(pred, gt_png.astype(np.float32), log_sigma, kind="log_sigma")
    for p, g in (("p.npy", "g.png"), ("p.pfm", "g.npy"), ("p.pfm", "g.png")):
        got = M.evaluate_files(tmp_path / p, tmp_path / g, tmp_path / "s.pfm", kind="log_sigma")
        assert got["meta"]["n_images"] == 1
        for key in ("n_pixels", "epe", "d1", "thres1", "ape_mean", "auc_est", "ause", "kl"):
            assert close(got[key], expect[key], 1e-12), (p, g, key)
    # directories and per-image entries
    (tmp_path / "pd").mkdir()
    (tmp_path / "gd").mkdir()
    for i in range(2):
        p2, g2, _ = scene(30, 40, 100 + i)
        np.save(tmp_path / "pd" / f"im{i}.npy", p2)
        np.save(tmp_path / "gd" / f"im{i}.npy", g2)
    got = M.evaluate_files(tmp_path / "pd", tmp_path / "gd", per_image=True)
    assert len(got["images"]) == 2 and got["meta"]["uncertainty"] == "none"
    assert got["auc_est"] is None
    with pytest.raises(OSError, match="missing.npy"):
        M.evaluate_files(tmp_path / "p.npy", tmp_path / "missing.npy")


def test_evaluate_without_uncertainty_and_confidence():
    pred, gt, log_sigma = scene(30, 30, 5)
    r = M.evaluate(pred, gt)
    valid = (gt > 0) & (gt < 192)
    e = np.abs(pred - gt)[valid].astype(np.float64)
    assert r["n_pixels"] == int(valid.sum())
    assert close(r["epe"], float(e.mean()), 1e-6)
    assert r["ape_mean"] is None and r["curve_est"] is None
    c = M.evaluate(pred, gt, -log_sigma, kind="confidence")
    s = M.evaluate(pred, gt, np.exp(log_sigma), kind="sigma")
    assert close(c["auc_est"], s["auc_est"], 1e-12)  # same ranking
    assert c["ape_mean"] is None


def halves():
    pred, gt, log_sigma = scene(80, 100, 17)
    return pred[:40], gt[:40], log_sigma[:40], pred[40:], gt[40:], log_sigma[40:]


@pytest.mark.parametrize("mode", ["exact", "histogram"])
def test_accumulator_pools_like_one_image(mode):
    p0, g0, s0, p1, g1, s1 = halves()
    acc = M.Accumulator(mode=mode, kind="log_sigma")
    acc.update(p0, g0, s0).update(torch.from_numpy(p1), torch.from_numpy(g1), s1)
    got = acc.compute()
    whole = M.evaluate(np.concatenate([p0, p1]), np.concatenate([g0, g1]),
                       np.concatenate([s0, s1]), kind="log_sigma")
    assert got["n_pixels"] == whole["n_pixels"] == acc.pixel_count
    assert got["meta"]["accumulator"] == mode
    exact_keys = ("epe", "d1", "thres1", "thres2", "thres3", "ape_mean", "pearson")
    for key in exact_keys:
        assert close(got[key], whole[key], 1e-9), key
    if mode == "exact":
        for key in ("auc_opt", "auc_est", "auc_d1_est", "ause", "aurg", "kl", "ape_median"):
            assert close(got[key], whole[key], 1e-9), key
    else:
        bounds = got["auc_error_bounds"]
        for key in ("auc_opt", "auc_est", "auc_d1_est"):
            assert abs(got[key] - whole[key]) <= bounds[key] + 1e-9, key


def test_accumulator_merge_pickle_reset_and_mask():
    p0, g0, s0, p1, g1, s1 = halves()
    a, b = M.Accumulator(kind="log_sigma"), M.Accumulator(kind="log_sigma")
    a.update(p0, g0, s0)
    b.update(p1, g1, s1)
    c = pickle.loads(pickle.dumps(a))
    assert close(c.compute(), a.compute(), 0.0)
    a.merge(b)
    both = M.Accumulator(kind="log_sigma").update(np.concatenate([p0, p1]),
                                                   np.concatenate([g0, g1]),
                                                   np.concatenate([s0, s1]))
    assert close(a.compute(), both.compute(), 1e-12)
    a.reset()
    assert a.pixel_count == 0
    # a mask replaces 0 < gt < max_disp
    mask = np.zeros(g0.shape, dtype=bool)
    mask[10:20] = True
    a.update(p0, g0, s0, mask=mask)
    assert a.pixel_count == int(mask.sum())  # the mask alone decides
    e = np.abs(p0 - g0)[mask].astype(np.float64)
    assert close(a.compute()["epe"], float(e.mean()), 1e-6)
    with pytest.raises(ValueError, match="settings"):
        a.merge(M.Accumulator(mode="histogram", kind="log_sigma"))
    # float64 input stays float64
    d = M.Accumulator(kind="sigma").update(p0.astype(np.float64), g0.astype(np.float64),
                                          np.exp(s0).astype(np.float64))
    assert d.pixel_count == int(((g0 > 0) & (g0 < 192)).sum())


def test_metrics_errors():
    pred, gt, log_sigma = scene(10, 10, 1)
    with pytest.raises(ValueError, match="kind"):
        M.evaluate(pred, gt, log_sigma, kind="variance")
    with pytest.raises(ValueError, match="uncertainty"):
        M.evaluate(pred, gt, log_sigma[:5])
    with pytest.raises(ValueError, match="disp"):
        M.evaluate(pred[:3], gt)
    with pytest.raises(TypeError, match="gt"):
        M.evaluate(pred, [1, 2, 3])
    with pytest.raises(ValueError, match="max_disp"):
        M.evaluate(pred, gt, max_disp=-1)
    with pytest.raises(ValueError, match="mode"):
        M.Accumulator(mode="approximate")
    acc = M.Accumulator(kind="sigma")
    with pytest.raises(ValueError, match="uncertainty"):
        acc.update(pred, gt)
    with pytest.raises(ValueError, match="mask"):
        acc.update(pred, gt, np.exp(log_sigma), mask=np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="negative|sigma|σ"):
        acc.update(pred, gt, -np.ones_like(pred))
    with pytest.raises(RuntimeError, match="torch.distributed"):
        acc.sync()
    assert math.isfinite(M.evaluate(pred, gt, np.exp(log_sigma))["epe"])
