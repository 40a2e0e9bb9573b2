"""`SEDLoss`: the SEDNet multi-scale loss as a torch.nn.Module (paper eq. 2-6 and its Sec. 3.4).

Per scale k, over the n valid pixels (``mask``, or ``0 < gt < max_disp``), with the error
ε = |d̂ − d| and s = log σ:

    μ = mean ε,  b = unbiased std ε,  C_j = μ + α_j·b                     (bin centres)
    H_x(j) = (1/n) Σ_i softmax_j(λ1·exp(−(C_j − x_i)²/λ2)),  x = ε or σ = e^s
    UC:        loss_k = mean_inliers(ε·e^{−s} + s) + Σ_j H_ε(j)·log(H_ε(j)/H_σ(j))
    KG:        loss_k = mean_inliers(ε·e^{−s} + s)
    smooth_l1: loss_k = mean_inliers smoothL1(d̂ − d)
    total = Σ_k weights[k]·loss_k                                  (scales coarsest first)

α_j = 10^(j·log10(1+α_max)/(m−1)) − 1 ("log") or j·α_max/(m−1) ("line"); inliers: "soft"
|ε − μ| < k·b (the reference), "soft_one_sided" ε < μ + k·b, "hard" ε < k, "none". The
gradient, through μ and b into the moving centres too, is the library's analytic one (C++,
adapters/torch); CPU tensors run the fused kernels, other devices the same formulas in ATen
ops. Defined edge cases (docs/design.md): no valid pixel gives 0, no inlier the mean over the
valid pixels without the KL, b = 0 a KL of 0.
"""
import torch

from . import _C
from . import _checks

LOSS_TYPES = ("UC", "KG", "smooth_l1", "uc", "kg")
BIN_SCALES = ("log", "line", "linear")
INLIER_RULES = ("none", "hard", "soft", "soft_one_sided")
LIKELIHOODS = ("laplace", "gaussian")

#: Per-scale statistics in the stats dict (``"<name>/<k>"``), detached 0-d float64 tensors.
SCALE_STATS = ("loss", "nll", "kl", "inlier_fraction", "mean", "std", "soft_auc")
#: Statistics of the valid pixels and of the inliers (``"valid/<name>/<k>"``,
#: ``"inliers/<name>/<k>"``): the adapter's PixelSetStats (means 0 for an empty set, unbiased
#: standard deviations, 0 below two pixels).
PIXEL_SET_STATS = ("count", "mean_nll", "mean_distance", "mean_log_sigma", "mean_error",
                   "std_error", "std_sigma")


def make_options(max_disp=192.0, loss_type="UC", n_bins=11, bin_scale="log", inliers="soft",
                 k=3.0, lambda1=10.0, lambda2=5.0, weights=(0.5, 0.5, 0.7, 1.0), alpha_max=5.0,
                 likelihood="laplace", detach_centres=False, float32_centres=True,
                 exact_histograms=False, force_aten=False, reducer=None, lambda_auc=0.0,
                 auc_points=21, auc_temperature=0.5):
    """Checks the options and returns the dict the C++ module takes (names as SEDLossOptions)."""
    if weights is None or isinstance(weights, (str, bytes)) or not hasattr(weights, "__len__"):
        raise TypeError(f"weights must be a sequence of numbers, got {type(weights).__name__}")
    if reducer is not None and not callable(reducer):
        raise TypeError(f"reducer must be callable or None, got {type(reducer).__name__}")
    return {
        "max_disp": _checks.real("max_disp", max_disp, positive=True),
        "loss_type": _checks.choice("loss_type", loss_type, LOSS_TYPES),
        "n_bins": _checks.integer("n_bins", n_bins, minimum=2),
        "bin_scale": _checks.choice("bin_scale", bin_scale, BIN_SCALES),
        "inliers": _checks.choice("inliers", inliers, INLIER_RULES),
        "k": _checks.real("k", k),
        "lambda1": _checks.real("lambda1", lambda1),
        "lambda2": _checks.real("lambda2", lambda2),
        "weights": [_checks.real(f"weights[{i}]", w) for i, w in enumerate(weights)],
        "alpha_max": _checks.real("alpha_max", alpha_max),
        "likelihood": _checks.choice("likelihood", likelihood, LIKELIHOODS),
        "detach_centres": _checks.flag("detach_centres", detach_centres),
        "float32_centres": _checks.flag("float32_centres", float32_centres),
        "exact_histograms": _checks.flag("exact_histograms", exact_histograms),
        "force_aten": _checks.flag("force_aten", force_aten),
        "reducer": reducer,
        "lambda_auc": _checks.real("lambda_auc", lambda_auc),
        "auc_points": _checks.integer("auc_points", auc_points, minimum=2),
        "auc_temperature": _checks.real("auc_temperature", auc_temperature),
    }


def uses_sigma(options):
    return options["loss_type"] != "smooth_l1"


def check_scales(disp_ests, log_sigma_ests, gt, mask, options, one_scale=False):
    """The inputs of one call: lists of tensors of gt's shape and device, and the mask."""
    _checks.floating("gt", gt)
    disp = _checks.tensor_list("disp_ests", disp_ests)
    if not disp:
        raise ValueError("disp_ests is empty, need at least one scale")
    sigma = uses_sigma(options)
    if log_sigma_ests is None:
        if sigma:
            raise TypeError(f"log_sigma_ests is None, loss_type {options['loss_type']!r} "
                            "needs one log sigma map per scale")
        log_sigma = []
    else:
        log_sigma = _checks.tensor_list("log_sigma_ests", log_sigma_ests)
    if sigma and len(log_sigma) != len(disp):
        raise ValueError(f"log_sigma_ests has {len(log_sigma)} tensors, disp_ests has {len(disp)}")
    if not one_scale and len(options["weights"]) != len(disp):
        raise ValueError(f"weights has {len(options['weights'])} values, disp_ests has "
                         f"{len(disp)} scales; pass one weight per scale")
    for i, d in enumerate(disp):
        name = "disp_ests" if one_scale else f"disp_ests[{i}]"
        _checks.like(name, _checks.floating(name, d), "gt", gt)
    if sigma:
        for i, s in enumerate(log_sigma):
            name = "log_sigma_ests" if one_scale else f"log_sigma_ests[{i}]"
            _checks.like(name, _checks.floating(name, s), "gt", gt)
    else:
        log_sigma = []
    mask = _checks.mask("mask", mask, "gt", gt)
    return disp, log_sigma, mask


def stats_dict(scales):
    """[{name: tensor}] per scale (from _C) -> the flat dict {"name/k": tensor}."""
    out = {}
    for k, s in enumerate(scales):
        for name in SCALE_STATS:
            out[f"{name}/{k}"] = s[name]
        for pixel_set in ("valid", "inliers"):
            for name in PIXEL_SET_STATS:
                out[f"{pixel_set}/{name}/{k}"] = s[pixel_set][name]
    return out


class SEDLoss(torch.nn.Module):
    r"""The SEDNet loss over K scales (see the module docstring for the formula).

    Args (defaults = the published SEDNet configuration):
        max_disp: validity rule 0 < gt < max_disp when no mask is passed (192).
        loss_type: "UC" (NLL + KL, SEDNet), "KG" (NLL only) or "smooth_l1" (GwcNet).
        n_bins: number m of histogram bins (11).
        bin_scale: "log" or "line" schedule of the α_j ("log").
        inliers: "soft" (|ε − μ| < k·b), "soft_one_sided", "hard" (ε < k) or "none".
        k: the inlier threshold (3).
        lambda1, lambda2: soft-assignment scale and kernel width of eq. 4 (10, 5).
        weights: one weight per scale, coarsest first ((0.5, 0.5, 0.7, 1.0)).
        alpha_max: the largest bin coefficient α_{m−1} (5).
        likelihood: "laplace" (ε/σ + log σ) or "gaussian" (ε²/(2σ²) + log σ).
        detach_centres: no gradient through μ and b into the centres (False).
        float32_centres: the reference's float32 bin coefficients and centres (True), see
            adapters/torch/README.md.
        exact_histograms: evaluate every (pixel, bin) exponential even for float32 (False).
        force_aten: run the ATen implementation on CPU tensors too (False).
        reducer: None, or a callable that sums a float64 CPU tensor in place over the
            processes of a data-parallel job (see :func:`sedloss.distributed_reducer`); then
            every process gets the loss of the whole batch and the gradient of its part.
        lambda_auc: weight λ of an extra soft density–EPE AUC term λ·A per scale
            (:func:`sedloss.functional.soft_auc`; 0, the default, is the published loss).
        auc_points, auc_temperature: that term's densities P (21) and temperature τ (0.5).

    ``forward(disp_ests, log_sigma_ests, gt, mask=None)`` takes K disparity and K log σ maps
    (lists or tuples, each of gt's shape; log_sigma_ests may be None for smooth_l1) and an
    optional bool/uint8 mask, and returns ``(total, stats)``: the 0-d total, differentiable
    with the analytic gradient, and a dict of detached 0-d float64 tensors ``"loss/k"``,
    ``"nll/k"``, ``"kl/k"``, ``"inlier_fraction/k"``, ``"mean/k"``, ``"std/k"`` (and
    ``"valid/.../k"``, ``"inliers/.../k"``, see PIXEL_SET_STATS) for scale k, coarsest first.
    """

    def __init__(self, max_disp=192, loss_type="UC", n_bins=11, bin_scale="log",
                 inliers="soft", k=3, lambda1=10, lambda2=5, weights=(0.5, 0.5, 0.7, 1.0),
                 alpha_max=5, likelihood="laplace", detach_centres=False, float32_centres=True,
                 exact_histograms=False, force_aten=False, reducer=None, lambda_auc=0.0,
                 auc_points=21, auc_temperature=0.5):
        super().__init__()
        self._options = make_options(
            max_disp=max_disp, loss_type=loss_type, n_bins=n_bins, bin_scale=bin_scale,
            inliers=inliers, k=k, lambda1=lambda1, lambda2=lambda2, weights=weights,
            alpha_max=alpha_max, likelihood=likelihood, detach_centres=detach_centres,
            float32_centres=float32_centres, exact_histograms=exact_histograms,
            force_aten=force_aten, reducer=reducer, lambda_auc=lambda_auc,
            auc_points=auc_points, auc_temperature=auc_temperature)
        # The numeric ranges (n_bins, lambda1, lambda2, k, alpha_max) are the core's checks.
        try:
            _C.sed_loss([torch.zeros(1)], [torch.zeros(1)], torch.zeros(1), None,
                        dict(self._options, weights=[1.0], reducer=None))
        except ValueError as e:
            raise ValueError(str(e)) from None

    @property
    def options(self):
        """A copy of the checked options (SEDLossOptions' names)."""
        return dict(self._options)

    def forward(self, disp_ests, log_sigma_ests, gt, mask=None):
        disp, log_sigma, mask = check_scales(disp_ests, log_sigma_ests, gt, mask,
                                             self._options)
        total, scales = _C.sed_loss(disp, log_sigma, gt, mask, self._options)
        return total, stats_dict(scales)

    def extra_repr(self):
        o = self._options
        return (f"loss_type={o['loss_type']!r}, n_bins={o['n_bins']}, "
                f"bin_scale={o['bin_scale']!r}, inliers={o['inliers']!r}, k={o['k']}, "
                f"max_disp={o['max_disp']}, weights={tuple(o['weights'])}")


def distributed_reducer(group=None):
    """A `reducer` for SEDLoss: torch.distributed.all_reduce (sum) over `group`.

    The loss statistics are a few dozen doubles per scale; with a NCCL group they travel
    through the current CUDA device.
    """
    import torch.distributed as dist

    def reduce(values):
        if dist.get_backend(group) == "nccl":
            moved = values.to(torch.device("cuda", torch.cuda.current_device()))
            dist.all_reduce(moved, group=group)
            values.copy_(moved.cpu())
        else:
            dist.all_reduce(values, group=group)

    return reduce
