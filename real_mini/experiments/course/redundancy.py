"""Notebook 3, redundancy classifiers: L_cal on hand-made logits (the 2-D toy: ``toy2d``)."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from real_mini.training.losses import calibration_loss


def fit_logits(logits: torch.Tensor, target: torch.Tensor, lambda_cal: float = 0.1,
               steps: int = 200, lr: float = 0.5) -> torch.Tensor:
    """Minimise L_cal (Eq. 5-7) over the logits themselves: where does it push them?"""
    z = logits.clone().requires_grad_(True)
    opt = torch.optim.SGD([z], lr=lr)
    for _ in range(steps):
        loss, _, _ = calibration_loss(z, target, lambda_cal)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return z.detach()


def describe_logits(logits: torch.Tensor, names: list[str]) -> list[str]:
    """One line per point: softmax probabilities and the ranking of the classes."""
    p = F.softmax(logits, 1)
    lines = []
    for row in p:
        order = torch.argsort(row, descending=True).tolist()
        probs = " ".join(f"{names[j]}={row[j]:.2f}" for j in range(len(names)))
        lines.append(f"{probs}   ranking: {' > '.join(names[j] for j in order)}")
    return lines
