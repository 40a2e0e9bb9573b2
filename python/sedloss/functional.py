"""The SEDNet loss and its building blocks as functions of tensors.

Each function runs one of the C++ adapter's autograd Functions (adapters/torch,
sedloss/torch/sed_loss.hpp): the result's ``grad_fn`` is that Function, whose backward is the
library's analytic gradient (not autograd of the formula). CPU tensors run the fused kernels,
tensors on other devices the same formulas in ATen ops (``force_aten=True`` picks those on CPU
too). float32 and float64 are computed in their own precision (float16 / bfloat16 in float32).
Double backward (``create_graph=True``) is not supported.
"""
import math

import torch

from . import _C
from . import _checks
from .loss import check_scales, make_options, stats_dict


def sed_loss(disp, log_sigma, gt, mask=None, *, return_stats=False, **options):
    """The SEDNet loss (paper eq. 2-6; the formula is in sedloss.loss).

    ``disp`` / ``log_sigma``: one tensor each (one scale: the loss of that scale, ``weights``
    unused) or equal-length lists (K scales: Σ_k weights[k]·loss_k, one weight per scale).
    ``options`` are SEDLoss's keyword arguments (same defaults). Returns the 0-d loss, or
    ``(loss, stats)`` with ``return_stats=True`` (stats as SEDLoss returns them).
    """
    opts = make_options(**options)
    one_scale = isinstance(disp, torch.Tensor)
    disp_list, sigma_list, mask = check_scales(disp, log_sigma, gt, mask, opts,
                                               one_scale=one_scale)
    if one_scale:
        loss, stats = _C.sed_loss_scale(disp_list[0], sigma_list[0] if sigma_list else None,
                                        gt, mask, opts)
        scales = [stats]
    else:
        loss, scales = _C.sed_loss(disp_list, sigma_list, gt, mask, opts)
    return (loss, stats_dict(scales)) if return_stats else loss


def bin_coefficients(n_bins=11, bin_scale="log", alpha_max=5.0, dtype=torch.float64):
    """α_j of the bin centres C_j = μ + α_j·b (paper Sec. 3.3):
    "log": α_j = 10^(j·log10(1 + α_max)/(m − 1)) − 1, "line": α_j = j·α_max/(m − 1)."""
    m = _checks.integer("n_bins", n_bins, minimum=2)
    _checks.choice("bin_scale", bin_scale, ("log", "line", "linear"))
    a = _checks.real("alpha_max", alpha_max, positive=True)
    j = torch.arange(m, dtype=torch.float64)
    if bin_scale == "log":
        alpha = torch.pow(10.0, j * (math.log10(1.0 + a) / (m - 1))) - 1.0
    else:
        alpha = j * (a / (m - 1))
    return alpha.to(dtype)


def soft_histogram(x, centres, lambda1=10.0, lambda2=5.0, mask=None, *, force_aten=False):
    """Soft histogram of the elements of ``x`` (where ``mask`` is nonzero), paper eq. 4-5:

        H_j = (1/n) Σ_i softmax_j(λ1·exp(−(C_j − x_i)²/λ2)),   defaults λ1 = 10, λ2 = 5.

    ``centres``: the m ≥ 2 centres C_j, 1-D. Returns [m] in x's dtype, differentiable in ``x``
    and ``centres``; no sample gives H = 0.
    """
    _checks.floating("x", x)
    _checks.floating("centres", centres)
    if centres.dim() != 1 or centres.numel() < 2:
        raise ValueError("centres must be 1-D with at least 2 elements, got shape "
                         f"{tuple(centres.shape)}")
    if centres.device != x.device:
        raise ValueError(f"centres is on {centres.device} but x is on {x.device}")
    mask = _checks.mask("mask", mask, "x", x)
    return _C.soft_histogram(x, centres, _checks.real("lambda1", lambda1),
                             _checks.real("lambda2", lambda2), mask,
                             _checks.flag("force_aten", force_aten))


def kl_divergence(p, q, *, force_aten=False):
    """KL(p ‖ q) = Σ_j p_j (log p_j − log q_j) of two 1-D histograms (paper eq. 6; a bin with
    p_j = 0 adds 0). 0-d, differentiable in both."""
    _checks.floating("p", p)
    _checks.floating("q", q)
    if p.dim() != 1:
        raise ValueError(f"p must be 1-D, got shape {tuple(p.shape)}")
    _checks.like("q", q, "p", p)
    return _C.kl_divergence(p, q, _checks.flag("force_aten", force_aten))


def laplace_nll(error, log_sigma, mask=None, *, force_aten=False):
    """Laplace negative log-likelihood mean_i(ε_i·e^{−s_i} + s_i) over the elements where
    ``mask`` is nonzero (all by default), paper eq. 2; 0-d, differentiable in ``error`` and
    ``log_sigma``; no element gives 0."""
    _checks.floating("error", error)
    _checks.floating("log_sigma", log_sigma)
    _checks.like("log_sigma", log_sigma, "error", error)
    mask = _checks.mask("mask", mask, "error", error)
    return _C.laplace_nll(error, log_sigma, mask, _checks.flag("force_aten", force_aten))


def ape_loss(disp, log_sigma, gt, mask=None, *, max_disp=192.0, force_aten=False):
    """The APE mean |ε − σ| over the valid pixels as a loss, ε = |disp − gt|, σ = e^log_sigma
    (subgradient 0 at ε = σ). No valid pixel gives 0."""
    disp_list, sigma_list, mask = check_scales(disp, log_sigma, gt, mask,
                                               make_options(max_disp=max_disp), one_scale=True)
    return _C.ape_loss(disp_list[0], sigma_list[0], gt, mask,
                       _checks.real("max_disp", max_disp), _checks.flag("force_aten", force_aten))


def soft_auc(disp, log_sigma, gt, mask=None, *, points=21, temperature=0.5, max_disp=192.0,
             force_aten=False):
    """The soft density–EPE AUC (×100, the AUC Est. metric made differentiable): at each of the
    ``points`` densities the hard "keep the pixels of smallest σ" becomes a smooth weight of
    log σ around the cut, ``temperature`` τ times the spread of log σ over one density step
    wide; equal to the exact AUC once τ is below half the gap at every cut (the construction and
    its error bound: include/sedloss/losses/soft_auc.hpp). Gradients w.r.t. disp and log_sigma,
    the cuts detached. No valid pixel gives 0."""
    disp_list, sigma_list, mask = check_scales(disp, log_sigma, gt, mask,
                                               make_options(max_disp=max_disp), one_scale=True)
    return _C.soft_auc(disp_list[0], sigma_list[0], gt, mask,
                       _checks.integer("points", points, minimum=2),
                       _checks.real("temperature", temperature),
                       _checks.real("max_disp", max_disp), _checks.flag("force_aten", force_aten))
