"""The reference trainer's loss restated in plain torch ops from the paper's equations and the
reference's conventions (test oracle; written for these tests, shares no code with sedloss).

Per scale, over the valid pixels: ε = |d̂ − d|, σ = e^s, μ = mean ε, b = unbiased std ε,
centres C_j = μ + α_j·b with float32 α_j (torch.logspace(0, log10 6, m) − 1 or
torch.linspace(0, 5, m)); soft histograms H(j) = Σ_i softmax_j(10·exp(−(C_j − x_i)²/5)) / n
for x = ε and x = σ; KL = Σ_j H_ε(j)·(log H_ε(j) − log H_σ(j)); inliers |ε − μ| < k·b (soft),
ε < k (hard) or all (k = 0); scale loss = mean over inliers of ε/σ + s (+ KL for UC); smooth-L1
mean for smooth_l1; total = Σ weights[k]·loss_k with weights 0.5, 0.5, 0.7, 1.0.

`double_gradient_centres=True` keeps the centres' float32 values but lets the gradient flow
through them in double (C = C64 + (C32 − C64).detach()), as sedloss does; the literal
reference rounds ∂L/∂C_j to float32 in its autograd.
"""
import math

import torch
import torch.nn.functional as F


def alphas(n_bins, bin_scale):
    if bin_scale == "log":
        return torch.logspace(0, math.log10(6.0), n_bins) - 1  # float32, as the reference
    return torch.linspace(0, 5, n_bins)


def soft_hist(values, centres):
    logits = 10.0 * torch.exp(-(centres[None, :] - values[:, None]) ** 2 / 5.0)
    return torch.softmax(logits, dim=1).sum(dim=0) / values.numel()


def unbiased_std(v):
    return v.std() if v.numel() > 1 else torch.zeros((), dtype=v.dtype)


def mean_or_zero(v):
    return v.mean() if v.numel() else torch.zeros((), dtype=v.dtype)


def scale_terms(disp, log_sigma, gt, mask, args, double_gradient_centres=True):
    """Loss of one scale and the values the reference logs for it."""
    d, g = disp[mask], gt[mask]
    err = (d - g).abs()
    n = err.numel()
    out = {"n": n}
    k = args.inliers
    if n == 0:
        out["loss"] = torch.zeros((), dtype=disp.dtype)
        return out
    mu, b = err.mean(), unbiased_std(err)
    if k > 0:
        inl = (err - mu).abs() < k * b if args.mask == "soft" else err < k
    else:
        inl = torch.ones_like(err, dtype=torch.bool)
    out["pct"] = inl.double().mean() * 100
    out["n_inl"] = int(inl.sum())
    out["avg_epe"], out["std_epe"] = err.mean(), unbiased_std(err)
    out["avg_epe_in"] = mean_or_zero(err[inl])
    out["std_epe_in"] = unbiased_std(err[inl])
    if args.loss_type == "smooth_l1":
        ell = F.smooth_l1_loss(d, g, reduction="none")
        out["loss"] = ell[inl].mean() if out["n_inl"] else ell.mean()
        return out
    s = log_sigma[mask]
    sigma = torch.exp(s)
    dist = err / sigma
    ell = dist + s
    kl = torch.zeros((), dtype=disp.dtype)
    if args.loss_type == "UC":
        a32 = alphas(args.n_bins, args.bin_scale)
        c32 = (mu + a32 * b)  # float32: the 1-d float32 α wins the type promotion
        assert c32.dtype == torch.float32
        if double_gradient_centres:
            c64 = mu + a32.double() * b
            centres = c64 + (c32.double() - c64).detach()
        else:
            centres = c32
        p, q = soft_hist(err, centres), soft_hist(sigma, centres)
        kl = (p * (p.log() - q.log())).sum()
    out["kl"] = kl
    if out["n_inl"]:
        out["loss"] = ell[inl].mean() + kl
    else:
        out["loss"] = ell.mean()
    out["loss_all"] = ell.mean() + (kl if out["n_inl"] else 0)
    out["loss_in"] = mean_or_zero(ell[inl]) + kl
    out["mdist"], out["mdist_in"] = dist.mean(), mean_or_zero(dist[inl])
    out["logs"], out["logs_in"] = s.mean(), mean_or_zero(s[inl])
    out["std_s"], out["std_s_in"] = unbiased_std(sigma), unbiased_std(sigma[inl])
    return out


def model_loss(output, disp_gt, mask, args, double_gradient_centres=True):
    """The reference's returned dict (for the cases where the reference defines the values)."""
    weights = [0.5, 0.5, 0.7, 1.0]
    disp = output["disp"]
    uncert = output.get("uncert") or [None] * len(disp)
    losses, total, pct_sum, scales = {}, 0, 0, 0
    for k, (dk, sk, w) in enumerate(zip(disp, uncert, weights)):
        t = scale_terms(dk, sk, disp_gt, mask, args, double_gradient_centres)
        total = total + w * t["loss"]
        scales += 1
        if args.loss_type == "UC":
            pct_sum += t["pct"]
            losses[f"% of inliers/{k}"] = t["pct"]
            if t["n_inl"]:
                losses.update({
                    f"std_epe/{k}": t["std_epe"], f"std_epe/inlier/{k}": t["std_epe_in"],
                    f"std_s/{k}": t["std_s"], f"std_s/inlier/{k}": t["std_s_in"],
                    f"loss/{k}": t["loss_all"], f"loss/inlier/{k}": t["loss_in"],
                    f"loss_mdist/{k}": t["mdist"], f"loss_mdist/inlier/{k}": t["mdist_in"],
                    f"loss_logs/{k}": t["logs"], f"loss_logs/inlier/{k}": t["logs_in"],
                    f"loss_kl/{k}": t["kl"], f"loss_kl/inlier/{k}": t["kl"]})
            else:
                losses.update({f"loss/{k}": t["loss_all"], f"loss_mdist/{k}": t["mdist"],
                               f"loss_logs/{k}": t["logs"]})
        elif args.loss_type == "KG":
            if args.inliers > 0:
                losses[f"% of inliers/{k}"] = t["pct"]
                losses.update({
                    f"std_epe/inliers/{k}": t["std_epe_in"], f"std_s/inliers/{k}": t["std_s_in"],
                    f"loss_mdist/inliers/{k}": t["mdist_in"],
                    f"loss_logs/inliers/{k}": t["logs_in"]})
            losses.update({f"std_epe/{k}": t["std_epe"], f"std_s/{k}": t["std_s"],
                           f"loss/{k}": t["loss_all"], f"loss_mdist/{k}": t["mdist"],
                           f"loss_logs/{k}": t["logs"]})
        else:
            if args.inliers > 0:
                losses[f"% of inliers/{k}"] = t["pct"]
                losses[f"avg_epe/inliers/{k}"] = t["avg_epe_in"]
                losses[f"std_epe/inliers/{k}"] = t["std_epe_in"]
            losses[f"avg_epe/{k}"] = t["avg_epe"]
            losses[f"std_epe/{k}"] = t["std_epe"]
    losses["loss"] = total
    if args.loss_type == "UC":
        losses["inliers"] = pct_sum / scales
    return losses
