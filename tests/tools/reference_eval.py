#!/usr/bin/python3
"""Independent re-statement of the reference evaluation (SEDNet's statistics script and
Poggi et al.'s sparsification code, as the SEDNet paper and Poggi et al. define them) with
numpy / torch, compared
with sedloss-eval's JSON.

usage: reference_eval.py PRED.npy GT.npy LOG_SIGMA.npy SEDLOSS.json [TOLERANCE]
Exit 0 when every key agrees within TOLERANCE (relative), 1 otherwise, 77 without numpy/torch.
"""
import json
import math
import sys

try:
    import numpy as np
    import torch
    import torch.nn.functional as F
except ImportError:
    sys.exit(77)

pred, gt, log_sigma, ours_path = sys.argv[1:5]
tol = float(sys.argv[5]) if len(sys.argv) > 5 else 1e-5
pred, gt = np.load(pred), np.load(gt)
sigma = np.exp(np.load(log_sigma).astype(np.float32))
mask = (gt < 192) & (gt > 0)
e, g, s = np.abs(gt[mask] - pred[mask]), gt[mask], sigma[mask]


def d1(err, ref):
    return np.mean(((err > 3) & (err / (ref + 1e-6) > 0.05)).astype('float64'))


ref = {'n_pixels': e.size, 'epe': float(np.mean(e.astype(np.float64))), 'd1': d1(e, g),
       'thres1': float(np.mean(e > 1)), 'thres2': float(np.mean(e > 2)), 'thres3': float(np.mean(e > 3))}
order, m = e.argsort(), np.abs(e - s)
ref['ape_mean'] = float(np.mean(m.astype(np.float64)))
ref['ape_median'] = float(np.median(m[order[:int(0.95 * e.shape[0])]]))
cuts = np.linspace(0, e.shape[0], 21)


def curves(key):
    o, c, c1 = key.argsort(), [0], [0]
    for i in cuts[1:]:
        i = int(i)
        c.append(np.average(e[o[:i]].astype(np.float64)))
        c1.append(d1(e[o[:i]], g[o[:i]]))
    return c, c1


c_opt, c_d1_opt = curves(e)
c_est, c_d1_est = curves(s)
ref['auc_opt'] = np.trapz(c_opt, dx=1 / 20) * 100
ref['auc_est'] = np.trapz(c_est, dx=1 / 20) * 100
b = c_d1_opt[-1]
ref['auc_d1_opt'] = (b + (1 - b) * np.log(1 - b)) * 100
ref['auc_d1_est'] = np.trapz(c_d1_est, dx=1 / 20) * 100
x, y = e.astype(np.float64), s.astype(np.float64)
ref['pearson'] = np.sum((x - x.mean()) * (y - y.mean())) / np.sqrt(np.sum((x - x.mean()) ** 2) * np.sum((y - y.mean()) ** 2))


def sparsification(err, unc, intervals=50):
    unc, true = -unc, -err
    quants = [100.0 / intervals * t for t in range(intervals)]
    xs = [1.0 / intervals * t for t in range(intervals + 1)]
    keep = [unc >= np.percentile(unc, q) for q in quants]
    oracle = [true >= np.percentile(true, q) for q in quants]
    curve = [np.mean(err[k].astype(np.float64)) for k in keep] + [0]
    best = [np.mean(err[k].astype(np.float64)) for k in oracle] + [0]
    return np.trapz(curve, x=xs) - np.trapz(best, x=xs), np.mean(err.astype(np.float64)) - np.trapz(curve, x=xs)


ref['ause'], ref['aurg'] = sparsification(e, s)
E, S = torch.from_numpy(e).double(), torch.from_numpy(s).double()
mu, sd = torch.mean(E), torch.std(E)
inliers = torch.abs(E - mu) < 3 * sd
centres = torch.mean(E[inliers]) + (torch.logspace(0, math.log10(6), 11, dtype=torch.float64) - 1) * torch.std(E[inliers])


def soft_histogram(v):
    return torch.softmax(10 * torch.exp(-(centres[None, :] - v[:, None]) ** 2 / 5), dim=1).sum(0) / len(v)


ref['kl'] = float(F.kl_div(soft_histogram(S).log(), soft_histogram(E), reduction='sum'))

ours = json.load(open(ours_path))
worst = 0.0
for key, value in ref.items():
    rel = abs(float(value) - ours[key]) / max(abs(float(value)), 1e-12)
    worst = max(worst, rel)
    print(f"{key:12s} reference {float(value):.10g}  sedloss {ours[key]:.10g}  relative {rel:.1e}")
for i, (a, b2) in enumerate(zip(c_est, ours['curve_est'])):
    worst = max(worst, abs(a - b2) / max(abs(a), 1e-12))
sys.exit(0 if worst <= tol else 1)
