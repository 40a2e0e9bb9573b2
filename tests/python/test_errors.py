"""Bad input: TypeError / ValueError naming the argument, never a crash or a silent result."""
from types import SimpleNamespace

import pytest
import torch

import sedloss
import sedloss.functional as SF
from sedloss.reference import model_loss

D = torch.float64


def batch(scales=4):
    gt = torch.rand(2, 5, 6, dtype=D) * 20 + 1
    disp = [gt + torch.randn(gt.shape, dtype=D) for _ in range(scales)]
    log_sigma = [torch.zeros(gt.shape, dtype=D) for _ in range(scales)]
    return disp, log_sigma, gt


@pytest.mark.parametrize("kwargs,error,pattern", [
    (dict(loss_type="L1"), ValueError, "loss_type"),
    (dict(n_bins=1), ValueError, "n_bins"),
    (dict(n_bins=2.5), TypeError, "n_bins"),
    (dict(bin_scale="cubic"), ValueError, "bin_scale"),
    (dict(inliers="median"), ValueError, "inliers"),
    (dict(k=float("nan")), ValueError, "k"),
    (dict(k=-1.0), ValueError, "k"),
    (dict(lambda2=0.0), ValueError, "lambda"),
    (dict(max_disp=0), ValueError, "max_disp"),
    (dict(weights="0.5"), TypeError, "weights"),
    (dict(weights=(1.0, "a")), TypeError, r"weights\[1\]"),
    (dict(likelihood="cauchy"), ValueError, "likelihood"),
    (dict(detach_centres=1), TypeError, "detach_centres"),
    (dict(reducer=3), TypeError, "reducer"),
])
def test_bad_options(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        sedloss.SEDLoss(**kwargs)


def test_bad_module_inputs():
    disp, log_sigma, gt = batch()
    crit = sedloss.SEDLoss()
    with pytest.raises(ValueError, match="weights"):
        crit(disp[:3], log_sigma[:3], gt)
    with pytest.raises(ValueError, match="log_sigma_ests"):
        crit(disp, log_sigma[:2], gt)
    with pytest.raises(TypeError, match="log_sigma_ests"):
        crit(disp, None, gt)
    with pytest.raises(ValueError, match="empty"):
        crit([], [], gt)
    with pytest.raises(TypeError, match=r"disp_ests\[2\]"):
        crit(disp[:2] + [disp[2].numpy()] + disp[3:], log_sigma, gt)
    with pytest.raises(TypeError, match=r"disp_ests\[0\]"):
        crit([disp[0].long()] + disp[1:], log_sigma, gt)
    with pytest.raises(ValueError, match=r"log_sigma_ests\[1\] has shape"):
        crit(disp, [log_sigma[0], log_sigma[1][:1]] + log_sigma[2:], gt)
    with pytest.raises(TypeError, match="gt"):
        crit(disp, log_sigma, gt.int())
    with pytest.raises(TypeError, match="mask"):
        crit(disp, log_sigma, gt, mask=torch.ones(gt.shape))
    with pytest.raises(ValueError, match="mask"):
        crit(disp, log_sigma, gt, mask=torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"disp_ests\[0\] is on meta"):
        crit([disp[0].to("meta")] + disp[1:], log_sigma, gt)
    with pytest.raises(TypeError, match="disp_ests"):
        crit("disp", log_sigma, gt)
    # smooth_l1 needs no log sigma
    total, _ = sedloss.SEDLoss(loss_type="smooth_l1")(disp, None, gt)
    assert torch.isfinite(total)


def test_bad_functional_inputs():
    x = torch.rand(10, dtype=D)
    c = torch.linspace(0, 1, 5, dtype=D)
    with pytest.raises(ValueError, match="centres"):
        SF.soft_histogram(x, c[:1])
    with pytest.raises(ValueError, match="centres"):
        SF.soft_histogram(x, c.reshape(1, 5))
    with pytest.raises(TypeError, match="x"):
        SF.soft_histogram([1.0], c)
    with pytest.raises(ValueError, match="lambda"):
        SF.soft_histogram(x, c, lambda2=0.0)
    with pytest.raises(ValueError, match="mask"):
        SF.soft_histogram(x, c, mask=torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="centres is on meta"):
        SF.soft_histogram(x, c.to("meta"))
    with pytest.raises(ValueError, match="q has shape"):
        SF.kl_divergence(c, c[:3])
    with pytest.raises(ValueError, match="p must be 1-D"):
        SF.kl_divergence(c.reshape(1, 5), c.reshape(1, 5))
    with pytest.raises(TypeError, match="log_sigma"):
        SF.laplace_nll(x, x.int())
    with pytest.raises(ValueError, match="log_sigma has shape"):
        SF.laplace_nll(x, x[:2])
    disp, log_sigma, gt = batch(1)
    with pytest.raises(ValueError, match="log_sigma_ests has shape"):
        SF.sed_loss(disp[0], log_sigma[0][:1], gt)
    with pytest.raises(TypeError, match="unexpected keyword"):
        SF.sed_loss(disp[0], log_sigma[0], gt, bins=3)


def test_double_backward_is_refused():
    disp, log_sigma, gt = batch(1)
    d = disp[0].requires_grad_()
    loss = SF.sed_loss(d, log_sigma[0], gt)
    with pytest.raises(RuntimeError, match="double backward"):
        torch.autograd.grad(loss, d, create_graph=True)


def test_model_loss_bad_arguments():
    disp, log_sigma, gt = batch()
    args = SimpleNamespace(loss_type="L2", inliers=3, mask="soft", n_bins=11, bin_scale="log")
    with pytest.raises(ValueError, match="loss_type"):
        model_loss({"disp": disp, "uncert": log_sigma}, gt, gt > 0, args)
    args.loss_type = "UC"
    with pytest.raises(TypeError, match="output"):
        model_loss(disp, gt, gt > 0, args)
    with pytest.raises(ValueError, match="mask"):
        model_loss({"disp": disp, "uncert": log_sigma}, gt, torch.ones(2, dtype=torch.bool), args)
