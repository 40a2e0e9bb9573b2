#!/usr/bin/env python3
"""Coefficients of the float 2^f polynomial of include/sedloss/detail/vector_math.hpp.

2^f on f in [-1/2, 1/2] by a polynomial of degree 6 with float coefficients, c0 = 1: the
relative error is minimised (Lawson's iteratively reweighted least squares on Chebyshev
nodes, which converges to the minimax solution), then the coefficients are rounded to float one
at a time from the lowest, the higher ones refitted after each rounding, so that the rounding
does not leave a systematic error in 2^f (the kernels sum it over millions of samples).
Run with numpy (Debian: python3-numpy): /usr/bin/python3 scripts/fit_exp2_polynomial.py
"""
import numpy as np

DEGREE = 6
nodes = np.cos(np.linspace(0.0, np.pi, 4001)) / 2.0
target = 2.0 ** nodes


def fit(fixed):
    """Minimax-relative fit of the coefficients after `fixed` (a list of leading ones)."""
    k = len(fixed)
    known = np.polyval(np.array(fixed[::-1]), nodes) if fixed else np.zeros_like(nodes)
    basis = np.vander(nodes, DEGREE + 1, increasing=True)[:, k:]
    weight = np.ones_like(nodes)
    for _ in range(300):
        w = np.sqrt(weight) / target
        free, *_ = np.linalg.lstsq(basis * w[:, None], (target - known) * w, rcond=None)
        error = np.abs(known + basis @ free - target) / target
        weight = weight * error
        weight /= weight.sum()
    return list(free)


coefficients = [1.0]
while len(coefficients) <= DEGREE:
    free = fit(coefficients)
    coefficients.append(float(np.float32(free[0])))
c = np.array(coefficients)
fine = np.linspace(-0.5, 0.5, 400001)
rel = (np.polyval(c[::-1], fine) - 2.0 ** fine) / 2.0 ** fine
print("coefficients:", ", ".join("%.9ef" % v for v in c))
print("max relative error with float coefficients (exact arithmetic): %.3g" % np.abs(rel).max())
