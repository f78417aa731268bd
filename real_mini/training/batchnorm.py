"""BatchNorm statistics at one scan per batch: keep the init model's, or recompute them."""

from __future__ import annotations

import numpy as np
import torch

from real_mini.data.dataset import LidarDataset


def _layers(model: torch.nn.Module) -> list[torch.nn.Module]:
    return [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]


def keep_batchnorm_statistics(model: torch.nn.Module) -> None:
    """Normalise with the running statistics of the init model, in training as at test.

    With one scan per batch the running statistics are an average over the last
    few scans only, so fine-tuning with updated statistics makes the model swing
    from epoch to epoch (docs/decisions.md, "BatchNorm statistics"). The affine
    weights still learn; only the statistics stay put.
    """
    for m in _layers(model):
        m.eval()


@torch.no_grad()
def recompute_batchnorm_statistics(model: torch.nn.Module, data: LidarDataset, n_scans: int,
                                   device: str = "cpu") -> None:
    """Precise BatchNorm (Wu & Johnson, "Rethinking 'Batch' in BatchNorm", 2021): replace the
    running statistics by their plain average over one pass of the train scans.

    At one scan per batch the momentum average is dominated by the last few
    scans of the last epoch. The weights do not change. The pass runs in
    training mode, dropout included, as the statistics were collected in training.
    """
    layers = _layers(model)
    if not layers:
        return
    momenta = [m.momentum for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None  # None: cumulative average over every batch seen
    was_training = model.training
    model.train()
    for i in range(n_scans):
        pts = torch.from_numpy(np.ascontiguousarray(data[i].points, dtype=np.float32)).to(device)
        model(pts, torch.zeros(len(pts), dtype=torch.long, device=device), 1)
    for m, momentum in zip(layers, momenta, strict=True):
        m.momentum = momentum
    model.train(was_training)
