"""Run by pip_install.py with the virtual environment's interpreter: the installed sedloss
(not a build tree) against the plain-torch oracle, gradcheck and the metrics.

usage: pip_check.py TESTS_DIR   (the folder of plain_reference.py)
"""
import os
import re
import sys
from types import SimpleNamespace

sys.path.append(sys.argv[1])
import numpy as np  # noqa: E402
import torch  # noqa: E402

import plain_reference  # noqa: E402
import sedloss  # noqa: E402
import sedloss.functional as SF  # noqa: E402

assert "site-packages" in sedloss.__file__, sedloss.__file__
with open(os.path.join(sys.argv[1], "..", "..", "CMakeLists.txt")) as f:
    assert sedloss.__version__ == re.search(r"project\(sedloss VERSION ([0-9.]+)", f.read())[1]

g = torch.Generator().manual_seed(1)
gt = torch.rand(2, 7, 9, generator=g, dtype=torch.float64) * 40 + 1
disp = [(gt + torch.randn(gt.shape, generator=g, dtype=torch.float64)).requires_grad_()
        for _ in range(4)]
log_sigma = [(0.3 * torch.randn(gt.shape, generator=g, dtype=torch.float64)).requires_grad_()
             for _ in range(4)]
mask = gt < 192
args = SimpleNamespace(loss_type="UC", inliers=3, mask="soft", n_bins=11, bin_scale="log")
ours = sedloss.reference.model_loss({"disp": disp, "uncert": log_sigma}, gt, mask, args)
ref = plain_reference.model_loss({"disp": disp, "uncert": log_sigma}, gt, mask, args)
worst = max(float((ours[k] - ref[k]).abs() / ref[k].abs().clamp_min(1e-300)) for k in ref)
print(f"installed model_loss: {len(ref)} keys, max relative difference {worst:.2e}")
assert set(ours) == set(ref) and worst <= 1e-9

x = (torch.rand(20, generator=g, dtype=torch.float64) * 5).requires_grad_()
c = torch.linspace(0, 5, 6, dtype=torch.float64).requires_grad_()
assert torch.autograd.gradcheck(lambda a, b: SF.soft_histogram(a, b), (x, c))
truth = torch.rand(3, 5, generator=g, dtype=torch.float64) * 10 + 1
pred = truth + torch.randn(3, 5, generator=g, dtype=torch.float64)
assert torch.autograd.gradcheck(
    lambda d, s: SF.sed_loss(d, s, truth, float32_centres=False),
    (pred.requires_grad_(), torch.zeros(3, 5, dtype=torch.float64, requires_grad=True)))

e = sedloss.metrics.evaluate(np.full((4, 4), 2.0), np.full((4, 4), 3.0), np.ones((4, 4)))
assert e["epe"] == 1.0 and e["n_pixels"] == 16
print("installed package OK:", sedloss.__file__)
