"""The data of test_distributed.py, shared by the test and its worker processes."""
import numpy as np
import torch


def accumulator_parts(world):
    """world lists of images (pred, gt, log σ); rank r takes the r-th list."""
    rng = np.random.default_rng(5)
    images = []
    for i in range(2 * world):
        h, w = 20 + 3 * i, 30
        gt = rng.uniform(0.5, 90.0, (h, w)).astype(np.float32)
        gt[0] = 0.0
        s = rng.normal(0.0, 0.5, (h, w)).astype(np.float32)
        pred = (gt + rng.laplace(0.0, 1.0, (h, w)) * np.exp(s)).astype(np.float32)
        images.append((pred, gt, s))
    return [images[r::world] for r in range(world)]


def loss_batch():
    """A batch of 4 images, 4 scales, in double."""
    g = torch.Generator().manual_seed(12)
    gt = torch.rand(4, 8, 10, generator=g, dtype=torch.float64) * 50 + 1
    disp = [gt + torch.randn(gt.shape, generator=g, dtype=torch.float64) * (1 + k)
            for k in range(4)]
    log_sigma = [torch.randn(gt.shape, generator=g, dtype=torch.float64) * 0.3
                 for _ in range(4)]
    return disp, log_sigma, gt
