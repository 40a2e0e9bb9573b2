"""SEDLoss, sedloss.functional and sedloss.reference.model_loss against the plain-torch oracle
(plain_reference.py) and torch.autograd.gradcheck."""
import itertools
from types import SimpleNamespace

import pytest
import torch

import plain_reference
import sedloss
import sedloss.functional as SF
from sedloss.reference import model_loss

D = torch.float64  # the oracle's and gradcheck's precision
SHAPE = (2, 9, 13)


def make_batch(seed, scales=4, dtype=torch.float64, requires_grad=True):
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    gt = torch.rand(SHAPE, generator=g, dtype=dtype) * 60 + 0.5
    gt[0, :2] = 0.0          # no ground truth
    gt[1, 0, :3] = 250.0     # beyond max_disp
    disp, log_sigma = [], []
    for k in range(scales):
        noise = torch.distributions.Laplace(0.0, 0.6 + 0.3 * k).sample(SHAPE).to(dtype)
        d = (gt + noise).detach().requires_grad_(requires_grad)
        s = (0.4 * torch.randn(SHAPE, generator=g, dtype=dtype) - 0.2).requires_grad_(
            requires_grad)
        disp.append(d)
        log_sigma.append(s)
    mask = (gt > 0) & (gt < 192)
    return disp, log_sigma, gt, mask


def rel(a, b):
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    return float((a - b).abs().max() / max(float(b.abs().max()), 1e-300))


def grads(total, tensors):
    return torch.autograd.grad(total, tensors, allow_unused=True)


LOSS_TYPES = ["UC", "KG", "smooth_l1"]
RULES = [(3, "soft"), (1.5, "hard"), (0, "soft")]
BIN_SCALES = ["log", "line"]


@pytest.mark.parametrize("loss_type,rule,bin_scale",
                         list(itertools.product(LOSS_TYPES, RULES, BIN_SCALES)))
def test_model_loss_matches_plain_reference(loss_type, rule, bin_scale):
    k, mask_kind = rule
    torch.manual_seed(7)
    args = SimpleNamespace(loss_type=loss_type, inliers=k, mask=mask_kind, n_bins=11,
                           bin_scale=bin_scale, maxdisp=192)
    disp, log_sigma, gt, mask = make_batch(11)
    output = {"disp": disp, "uncert": log_sigma}
    ours = model_loss(output, gt, mask, args)
    ref = plain_reference.model_loss(output, gt, mask, args)
    assert set(ours) == set(ref), (sorted(set(ours) ^ set(ref)))
    worst = max(rel(ours[key], ref[key]) for key in ref)
    print(f"{loss_type} {rule} {bin_scale}: {len(ref)} keys, max relative difference {worst:.2e}")
    assert worst <= 1e-9
    inputs = disp + (log_sigma if loss_type != "smooth_l1" else [])
    g_ours = grads(ours["loss"], inputs)
    g_ref = grads(ref["loss"], inputs)
    g_worst = max(rel(a, b) for a, b in zip(g_ours, g_ref))
    print(f"  gradient max relative difference {g_worst:.2e}")
    assert g_worst <= 1e-9
    assert all(not v.requires_grad for key, v in ours.items() if key != "loss")
    assert ours["loss"].requires_grad


def test_model_loss_literal_float32_gradient_path():
    # The literal reference rounds dL/dC_j to float32 in autograd: gradients agree to ~1e-8.
    args = SimpleNamespace(loss_type="UC", inliers=3, mask="soft", n_bins=11, bin_scale="log")
    disp, log_sigma, gt, mask = make_batch(3)
    output = {"disp": disp, "uncert": log_sigma}
    ours = model_loss(output, gt, mask, args)
    ref = plain_reference.model_loss(output, gt, mask, args, double_gradient_centres=False)
    assert rel(ours["loss"], ref["loss"]) <= 1e-12
    g_worst = max(rel(a, b) for a, b in zip(grads(ours["loss"], disp + log_sigma),
                                            grads(ref["loss"], disp + log_sigma)))
    print(f"literal reference: gradient max relative difference {g_worst:.2e}")
    assert g_worst <= 1e-6


def test_model_loss_under_no_grad_and_fewer_scales():
    args = SimpleNamespace(loss_type="UC", inliers=3, mask="soft", n_bins=11, bin_scale="log")
    disp, log_sigma, gt, mask = make_batch(5, scales=1)
    with torch.no_grad():
        ours = model_loss({"disp": disp, "uncert": log_sigma}, gt, mask, args)
        ref = plain_reference.model_loss({"disp": disp, "uncert": log_sigma}, gt, mask, args)
    assert set(ours) == set(ref)
    assert max(rel(ours[key], ref[key]) for key in ref) <= 1e-9  # weight 0.5 for one scale


@pytest.mark.parametrize("inliers,k", [("soft", 3), ("hard", 2), ("none", 3),
                                       ("soft_one_sided", 2.5)])
@pytest.mark.parametrize("bin_scale", BIN_SCALES)
@pytest.mark.parametrize("loss_type", LOSS_TYPES)
def test_module_total_and_stats(inliers, k, bin_scale, loss_type):
    disp, log_sigma, gt, mask = make_batch(21)
    crit = sedloss.SEDLoss(max_disp=192, loss_type=loss_type, inliers=inliers, k=k,
                           bin_scale=bin_scale, n_bins=9)
    total, stats = crit(disp, log_sigma, gt)
    # the oracle, per scale, for this rule
    expect = 0
    for i, (d, s, w) in enumerate(zip(disp, log_sigma, (0.5, 0.5, 0.7, 1.0))):
        e = (d[mask] - gt[mask]).abs()
        mu, b = e.mean(), e.std()
        inl = {"soft": (e - mu).abs() < k * b, "hard": e < k, "none": torch.ones_like(e) > 0,
               "soft_one_sided": e < mu + k * b}[inliers]
        log_s = s[mask]
        sig = torch.exp(log_s)
        if loss_type == "smooth_l1":
            ell = torch.nn.functional.smooth_l1_loss(d[mask], gt[mask], reduction="none")
            log_s, sig = torch.zeros_like(e), torch.zeros_like(e)
        else:
            ell = e / sig + log_s
        kl = torch.zeros((), dtype=D)
        if loss_type == "UC":
            a32 = plain_reference.alphas(9, bin_scale)
            c64 = mu + a32.double() * b
            c = c64 + ((mu + a32 * b).double() - c64).detach()
            p, q = plain_reference.soft_hist(e, c), plain_reference.soft_hist(sig, c)
            kl = (p * (p.log() - q.log())).sum()
        nll = ell[inl].mean()
        expect = expect + w * (nll + kl)
        assert rel(stats[f"kl/{i}"], kl) <= 1e-9
        assert rel(stats[f"nll/{i}"], nll) <= 1e-9
        assert rel(stats[f"loss/{i}"], nll + kl) <= 1e-9
        assert rel(stats[f"mean/{i}"], mu) <= 1e-12
        assert rel(stats[f"std/{i}"], b) <= 1e-12
        assert rel(stats[f"inlier_fraction/{i}"], inl.double().mean()) <= 1e-12
        for name, sel in (("valid", torch.ones_like(inl)), ("inliers", inl)):
            expect_set = {"count": sel.sum().double(), "mean_nll": ell[sel].mean(),
                          # smooth_l1 has no σ: its σ entries are 0 (docs of PixelSetStats)
                          "mean_distance": (ell - log_s)[sel].mean() * (loss_type != "smooth_l1"),
                          "mean_log_sigma": log_s[sel].mean(), "mean_error": e[sel].mean(),
                          "std_error": e[sel].std(), "std_sigma": sig[sel].std()}
            for field, value in expect_set.items():
                got = stats[f"{name}/{field}/{i}"]
                assert got.dtype == torch.float64 and got.dim() == 0 and not got.requires_grad
                assert abs(float(got) - float(value)) <= 1e-9 * max(abs(float(value)), 1e-3), \
                    (name, field, float(got), float(value))
    assert rel(total, expect) <= 1e-9
    inputs = disp + (log_sigma if loss_type != "smooth_l1" else [])
    g1, g2 = grads(total, inputs), grads(expect, inputs)
    assert max(rel(a, b) for a, b in zip(g1, g2)) <= 1e-9


def test_module_aten_path_equals_fused_path():
    disp, log_sigma, gt, mask = make_batch(4)
    t1, s1 = sedloss.SEDLoss()(disp, log_sigma, gt, mask)
    t2, s2 = sedloss.SEDLoss(force_aten=True)(disp, log_sigma, gt, mask)
    assert rel(t1, t2) <= 1e-12
    assert max(rel(a, b) for a, b in zip(grads(t1, disp + log_sigma),
                                         grads(t2, disp + log_sigma))) <= 1e-9


def test_float32_inputs():
    disp, log_sigma, gt, mask = make_batch(8)
    t64, _ = sedloss.SEDLoss()(disp, log_sigma, gt)
    d32 = [d.detach().float().requires_grad_() for d in disp]
    s32 = [s.detach().float().requires_grad_() for s in log_sigma]
    t32, stats = sedloss.SEDLoss()(d32, s32, gt.float())
    assert t32.dtype == torch.float32
    assert rel(t32, t64) <= 1e-5
    t32.backward()
    assert d32[0].grad.dtype == torch.float32 and torch.isfinite(d32[0].grad).all()


# ------------------------------------------------------------------ gradcheck, in double

def gradcheck(fn, inputs):
    ok = torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-8, rtol=1e-5)
    assert ok


@pytest.mark.parametrize("force_aten", [False, True])
def test_gradcheck_soft_histogram(force_aten):
    g = torch.Generator().manual_seed(1)
    x = (torch.rand(40, generator=g, dtype=D) * 6).requires_grad_()
    centres = torch.linspace(0.2, 5.5, 7, dtype=D).requires_grad_()
    mask = torch.rand(40, generator=g, dtype=D) > 0.3
    gradcheck(lambda a, c: SF.soft_histogram(a, c, 10.0, 5.0, mask, force_aten=force_aten),
              (x, centres))
    gradcheck(lambda a, c: SF.soft_histogram(a, c, 4.0, 2.0, force_aten=force_aten),
              (x, centres))
    h = SF.soft_histogram(x, centres)
    assert "SoftHistogramFunction" in h.grad_fn.name()
    assert abs(float(h.sum()) - 1.0) <= 1e-12


@pytest.mark.parametrize("force_aten", [False, True])
def test_gradcheck_kl_divergence(force_aten):
    g = torch.Generator().manual_seed(2)
    p = torch.softmax(torch.randn(9, generator=g, dtype=D), 0).requires_grad_()
    q = torch.softmax(torch.randn(9, generator=g, dtype=D), 0).requires_grad_()
    gradcheck(lambda a, b: SF.kl_divergence(a, b, force_aten=force_aten), (p, q))
    value = SF.kl_divergence(p, q, force_aten=force_aten)
    assert "KLDivergenceFunction" in value.grad_fn.name()
    assert rel(value, (p * (p / q).log()).sum()) <= 1e-12


@pytest.mark.parametrize("force_aten", [False, True])
def test_gradcheck_laplace_nll(force_aten):
    g = torch.Generator().manual_seed(3)
    e = (torch.rand(5, 7, generator=g, dtype=D) * 3).requires_grad_()
    s = torch.randn(5, 7, generator=g, dtype=D).requires_grad_()
    mask = torch.rand(5, 7, generator=g, dtype=D) > 0.4
    gradcheck(lambda a, b: SF.laplace_nll(a, b, mask, force_aten=force_aten), (e, s))
    value = SF.laplace_nll(e, s, mask, force_aten=force_aten)
    assert "LaplaceNLLFunction" in value.grad_fn.name()
    assert rel(value, (e / s.exp() + s)[mask].mean()) <= 1e-12


@pytest.mark.parametrize("loss_type,inliers,bin_scale,force_aten", [
    ("UC", "soft", "log", False), ("UC", "hard", "line", False), ("UC", "none", "log", True),
    ("UC", "soft_one_sided", "line", False), ("KG", "soft", "log", False),
    ("smooth_l1", "soft", "log", False)])
def test_gradcheck_sed_loss(loss_type, inliers, bin_scale, force_aten):
    # Exact double centres: the float32-rounded ones are piecewise constant in μ and b, which
    # finite differences cannot see through; the analytic gradient is the same formula.
    g = torch.Generator().manual_seed(4)
    gt = torch.rand(3, 10, generator=g, dtype=D) * 20 + 1
    pred = (gt + torch.randn(3, 10, generator=g, dtype=D) * 1.5).requires_grad_()
    log_sigma = (torch.randn(3, 10, generator=g, dtype=D) * 0.3).requires_grad_()
    opts = dict(loss_type=loss_type, inliers=inliers, k=2.0 if inliers == "hard" else 3.0,
                bin_scale=bin_scale, float32_centres=False, force_aten=force_aten)
    gradcheck(lambda p, s: SF.sed_loss(p, s, gt, **opts), (pred, log_sigma))
    # several scales, with weights
    pred2 = (gt + torch.randn(3, 10, generator=g, dtype=D)).requires_grad_()
    gradcheck(lambda p, q, s: SF.sed_loss([p, q], [s, s * 0.5], gt, weights=(0.3, 1.2), **opts),
              (pred, pred2, log_sigma))
    # the module
    crit = sedloss.SEDLoss(weights=(0.3, 1.2), **opts)
    gradcheck(lambda p, q, s: crit([p, q], [s, s * 0.5], gt)[0], (pred, pred2, log_sigma))


def test_functional_sed_loss_stats_and_grad_fn():
    disp, log_sigma, gt, mask = make_batch(9, scales=1)
    loss, stats = SF.sed_loss(disp[0], log_sigma[0], gt, mask, return_stats=True)
    assert "SEDLossScaleFunction" in loss.grad_fn.next_functions[0][0].name() or \
        "SEDLossScaleFunction" in loss.grad_fn.name()
    assert set(f"{n}/0" for n in sedloss.loss.SCALE_STATS) <= set(stats)
    total, _ = sedloss.SEDLoss(weights=(1.0,))(disp, log_sigma, gt, mask)
    assert rel(loss, total) <= 1e-15


def test_reducer_identity_changes_nothing():
    calls = []

    def reducer(values):
        assert values.dtype == torch.float64
        calls.append(values.numel())

    disp, log_sigma, gt, _ = make_batch(6)
    t1, _ = sedloss.SEDLoss(reducer=reducer)(disp, log_sigma, gt)
    t2, _ = sedloss.SEDLoss()(disp, log_sigma, gt)
    assert calls and rel(t1, t2) <= 1e-15


def test_version_is_the_projects():
    import os
    import re
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "..", "..", "CMakeLists.txt")) as f:
        version = re.search(r"project\(sedloss VERSION ([0-9.]+)", f.read()).group(1)
    assert sedloss.__version__ == version


def _plain_soft_auc(disp, log_sigma, gt, points=21, tau=0.5):
    """The soft AUC by its definition in plain torch (autograd), the cuts from a sort."""
    valid = (gt > 0) & (gt < 192)
    e = (disp - gt)[valid].abs()
    s = log_sigma[valid]
    key = torch.sort(s.detach()).values
    n = s.numel()
    steps, a = points - 1, 100.0 / (points - 1)
    h = max(1, n // (2 * steps))

    def phi(x):
        u = (0.5 * x + 0.5).clamp(0.0, 1.0)
        return u ** 3 * (10.0 + u * (6.0 * u - 15.0))

    auc = 0.5 * a * e.mean()
    for i in range(1, steps):
        c = i * n // steps
        if c == 0:
            continue
        lo, hi = key[c - 1].item(), key[c].item()
        assert lo < hi  # distinct keys in this test
        t = lo + 0.5 * (hi - lo)
        spread = key[min(c + h, n - 1)].item() - key[max(c - 1 - h, 0)].item()
        g = phi((t - s) / (tau * spread))
        auc = auc + a * (g * e).sum() / g.sum()
    return auc


def test_soft_auc_and_ape_against_plain_torch():
    torch.manual_seed(4)
    gt = torch.rand(2, 20, 24, dtype=torch.float64) * 60 + 1
    disp = (gt + torch.randn_like(gt)).requires_grad_(True)
    log_sigma = (torch.randn_like(gt) * 0.5).requires_grad_(True)
    want = _plain_soft_auc(disp, log_sigma, gt)
    want_grads = torch.autograd.grad(want, (disp, log_sigma))
    got = sedloss.functional.soft_auc(disp, log_sigma, gt)
    got_grads = torch.autograd.grad(got, (disp, log_sigma))
    assert abs(got.item() - want.item()) <= 1e-12 * abs(want.item())
    for g, w in zip(got_grads, want_grads):
        assert (g - w).abs().max().item() <= 1e-9 * w.abs().max().item()
    plain_ape = ((disp - gt).abs() - log_sigma.exp()).abs().mean()
    ape = sedloss.functional.ape_loss(disp, log_sigma, gt)
    assert abs(ape.item() - plain_ape.item()) <= 1e-13 * plain_ape.item()
    # the module's optional term: λ·A per scale on top of the published loss
    base, _ = sedloss.SEDLoss(weights=(1.0,))([disp], [log_sigma], gt)
    total, stats = sedloss.SEDLoss(weights=(1.0,), lambda_auc=0.1)([disp], [log_sigma], gt)
    assert abs(stats["soft_auc/0"].item() - got.item()) <= 1e-12 * got.item()
    assert abs(total.item() - (base.item() + 0.1 * got.item())) <= 1e-12 * abs(total.item())
