#!/usr/bin/python3
"""The Middlebury-style numbers of sedloss-eval's JSON against numpy: bad-t fractions, avgerr,
rms and the error quantiles A50/A90/A95/A99 (numpy.quantile, method 'inverted_cdf': the
ceil(q n)-th smallest error), over every pixel with gt > 0 (and gt < MAX_DISP).

usage: reference_quantiles.py PRED.npy GT.npy OURS.json MAX_DISP THRESHOLDS [TOLERANCE]
Exit 0 on agreement (relative TOLERANCE, default 1e-9), 1 otherwise, 77 without numpy.
"""
import json
import sys

try:
    import numpy as np
except ImportError:
    sys.exit(77)

pred, gt = np.load(sys.argv[1]), np.load(sys.argv[2])
ours = json.load(open(sys.argv[3]))
max_disp = float(sys.argv[4])
thresholds = [float(t) for t in sys.argv[5].split(',')]
tol = float(sys.argv[6]) if len(sys.argv) > 6 else 1e-9
valid = (gt > 0) & (gt < max_disp)
e = np.abs(pred[valid] - gt[valid]).astype(np.float64)
ref = {'n_pixels': e.size, 'epe': float(np.mean(e)), 'rms': float(np.sqrt(np.mean(e * e)))}
for t in thresholds:
    ref['thres%g' % t] = float(np.mean(e > t))
for q in (0.5, 0.9, 0.95, 0.99):
    ref['A%g' % (100 * q)] = float(np.quantile(e, q, method='inverted_cdf'))
bad = []
for key, value in ref.items():
    mine = ours['quantiles'][key] if key.startswith('A') else ours[key]
    rel = abs(mine - value) / max(abs(value), 1e-12)
    print(f'{key:10s} numpy {value!r:24s} sedloss {mine!r:24s} relative {rel:.1e}')
    if not rel <= tol:
        bad.append(key)
sys.exit(1 if bad else 0)
