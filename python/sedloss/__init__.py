"""sedloss: the SEDNet loss (Chen et al., CVPR 2023) for PyTorch, with analytic gradients, and
the evaluation metrics of stereo uncertainty.

    import sedloss
    criterion = sedloss.SEDLoss(max_disp=192)               # UC loss, 11 log bins, soft inliers
    total, stats = criterion(disp_ests, log_sigma_ests, gt)  # lists of K maps, coarsest first
    total.backward()

Modules: ``sedloss.functional`` (sed_loss, soft_histogram, kl_divergence, laplace_nll),
``sedloss.reference`` (model_loss, a drop-in for the reference trainer's) and
``sedloss.metrics`` (evaluate, evaluate_files, Accumulator).
"""
import torch  # noqa: F401  (loads libtorch and its Python bindings before the extension)

from . import _C
from . import functional, metrics, reference
from .loss import SEDLoss, distributed_reducer

__version__ = _C.__version__
__all__ = ["SEDLoss", "distributed_reducer", "functional", "metrics", "reference",
           "__version__"]
