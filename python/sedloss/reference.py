"""A drop-in `model_loss` for the reference SEDNet trainer (its models/loss.py).

``model_loss(output, disp_gt, mask, args)`` takes the same arguments — ``output["disp"]`` and
``output["uncert"]`` (log σ) lists, coarsest first; the bool validity mask; ``args`` with
``loss_type`` ("UC", "KG", "smooth_l1"), ``bin_scale`` ("log", else the linear schedule),
``n_bins``, ``inliers`` (k; 0 = every valid pixel) and ``mask`` ("soft": |ε − μ| < k·b, else
ε < k) — and returns a dict with the same keys: ``"loss"`` (differentiable, the analytic
gradient of sedloss) and the logged per-scale values, here detached 0-d float64 tensors.
The scale weights are the reference's fixed 0.5, 0.5, 0.7, 1.0 (the first len(output["disp"])
of them), the soft assignment its λ1 = 10, λ2 = 5, and the bin coefficients its float32
torch.logspace / torch.linspace values (SEDLoss's float32_centres=True).

Keys, with k the scale index:
  UC:  "% of inliers/k", "std_epe/k", "std_epe/inlier/k", "std_s/k", "std_s/inlier/k",
       "loss/k", "loss/inlier/k", "loss_mdist/k", "loss_mdist/inlier/k", "loss_logs/k",
       "loss_logs/inlier/k", "loss_kl/k", "loss_kl/inlier/k" (a scale without any inlier logs
       only "loss/k", "loss_mdist/k", "loss_logs/k"), "loss", "inliers" (the mean over the
       scales of "% of inliers").
  KG:  "std_epe/k", "std_s/k", "loss/k", "loss_mdist/k", "loss_logs/k", and with k > 0
       "% of inliers/k", "std_epe/inliers/k", "std_s/inliers/k", "loss_mdist/inliers/k",
       "loss_logs/inliers/k"; "loss".
  smooth_l1: "avg_epe/k", "std_epe/k", and with k > 0 "% of inliers/k",
       "avg_epe/inliers/k", "std_epe/inliers/k"; "loss".
Here "loss/k" = mean over the valid pixels of ε/σ + log σ (+ KL for UC), "loss_mdist" the
mean ε/σ, "loss_logs" the mean log σ, "std_epe" / "std_s" the unbiased standard deviations of
ε and σ. Where the reference has no value (no valid pixel: NaN; smooth_l1 with inliers = 0:
an exception) the values follow sedloss's defined edge cases (docs/design.md): means of an
empty set are 0 and the scale adds 0 to the total.
"""
import torch

from . import _C
from .loss import check_scales, make_options

#: The reference's scale weights, coarsest first.
REFERENCE_WEIGHTS = (0.5, 0.5, 0.7, 1.0)


def _options(args, count):
    loss_type = args.loss_type
    k = float(getattr(args, "inliers", 3))
    if k > 0:
        rule = "soft" if getattr(args, "mask", "soft") == "soft" else "hard"
    else:
        rule = "none"
    return make_options(
        loss_type=loss_type, n_bins=int(getattr(args, "n_bins", 11)),
        bin_scale="log" if getattr(args, "bin_scale", "line") == "log" else "line",
        inliers=rule, k=k if k > 0 else 3.0, lambda1=10.0, lambda2=5.0,
        weights=REFERENCE_WEIGHTS[:count], float32_centres=True)


def model_loss(output, disp_gt, mask, args):
    """The reference trainer's loss with sedloss's fused kernels (see the module docstring)."""
    if not isinstance(output, dict) or "disp" not in output:
        raise TypeError("output must be a dict with a 'disp' list (and 'uncert' for UC / KG)")
    if getattr(args, "loss_type", None) not in ("UC", "KG", "smooth_l1"):
        raise ValueError("args.loss_type must be 'UC', 'KG' or 'smooth_l1', got "
                         f"{getattr(args, 'loss_type', None)!r}")
    options = _options(args, 4)
    if mask is None:
        mask = (disp_gt > 0) & (disp_gt < float(getattr(args, "maxdisp", 192)))
    disp = list(output["disp"])
    uncert = list(output["uncert"]) if options["loss_type"] != "smooth_l1" else None
    # zip(disp, uncert, weights): as many scales as the shortest of the three
    count = min(len(disp), len(REFERENCE_WEIGHTS),
                len(uncert) if uncert is not None else len(disp))
    options = _options(args, count)
    disp, log_sigma, mask = check_scales(disp[:count], None if uncert is None else uncert[:count],
                                         disp_gt, mask, options)
    total, scales = _C.sed_loss(disp, log_sigma, disp_gt, mask, options)
    losses = {}
    total_inliers = 0.0
    with_inliers = options["inliers"] != "none"
    for k, st in enumerate(scales):
        valid, inl = st["valid"], st["inliers"]
        pct = 100.0 * st["inlier_fraction"]
        kl = st["kl"]
        if options["loss_type"] == "UC":
            if float(valid["count"]) > 0:
                total_inliers += pct
                losses[f"% of inliers/{k}"] = pct
            if float(inl["count"]) > 0:
                losses[f"std_epe/{k}"] = valid["std_error"]
                losses[f"std_epe/inlier/{k}"] = inl["std_error"]
                losses[f"std_s/{k}"] = valid["std_sigma"]
                losses[f"std_s/inlier/{k}"] = inl["std_sigma"]
                losses[f"loss/{k}"] = valid["mean_nll"] + kl
                losses[f"loss/inlier/{k}"] = inl["mean_nll"] + kl
                losses[f"loss_mdist/{k}"] = valid["mean_distance"]
                losses[f"loss_mdist/inlier/{k}"] = inl["mean_distance"]
                losses[f"loss_logs/{k}"] = valid["mean_log_sigma"]
                losses[f"loss_logs/inlier/{k}"] = inl["mean_log_sigma"]
                losses[f"loss_kl/{k}"] = kl
                losses[f"loss_kl/inlier/{k}"] = kl
            else:
                losses[f"loss/{k}"] = valid["mean_nll"]
                losses[f"loss_mdist/{k}"] = valid["mean_distance"]
                losses[f"loss_logs/{k}"] = valid["mean_log_sigma"]
        elif options["loss_type"] == "KG":
            if with_inliers:
                losses[f"% of inliers/{k}"] = pct
            losses[f"std_epe/{k}"] = valid["std_error"]
            losses[f"std_s/{k}"] = valid["std_sigma"]
            losses[f"loss/{k}"] = valid["mean_nll"]
            losses[f"loss_mdist/{k}"] = valid["mean_distance"]
            losses[f"loss_logs/{k}"] = valid["mean_log_sigma"]
            if with_inliers:
                losses[f"std_epe/inliers/{k}"] = inl["std_error"]
                losses[f"std_s/inliers/{k}"] = inl["std_sigma"]
                losses[f"loss_mdist/inliers/{k}"] = inl["mean_distance"]
                losses[f"loss_logs/inliers/{k}"] = inl["mean_log_sigma"]
        else:
            if with_inliers:
                losses[f"% of inliers/{k}"] = pct
            losses[f"avg_epe/{k}"] = valid["mean_error"]
            losses[f"std_epe/{k}"] = valid["std_error"]
            if with_inliers:
                losses[f"avg_epe/inliers/{k}"] = inl["mean_error"]
                losses[f"std_epe/inliers/{k}"] = inl["std_error"]
    losses["loss"] = total
    if options["loss_type"] == "UC":
        losses["inliers"] = torch.as_tensor(total_inliers, dtype=torch.float64) / len(scales)
    return losses
