"""Notebook 3, redundancy classifiers: L_cal on hand-made logits, unknown-object synthesis."""

from __future__ import annotations

import numpy as np
import torch
from matplotlib.figure import Figure
from torch.nn import functional as F

from real_mini.data.dataset import model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import Split
from real_mini.experiments.course.common import (
    RENDER_SIZE,
)
from real_mini.rendering.figures import panels
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import (
    focus_camera,
    prediction_colors,
    prediction_legend,
)
from real_mini.training.losses import calibration_loss
from real_mini.training.synthesis import synthesize_unknowns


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


def synthesis_figure(scan: Scan, split: Split, seed: int = 0, p_syn: float = 1.0,
                     mode: str = "plain") -> tuple[Figure, np.ndarray]:
    """Fig. 4 pattern: a scan before / after unknown-object synthesis (Sec. 4.2), pink = unknown.

    Returns the figure and the scale factor of every synthesized object.
    """
    labels = model_labels(scan, split, "closed")
    res = synthesize_unknowns(scan.points, labels, scan.instance, split.model_ids(split.k_syn),
                              np.random.default_rng(seed), p_syn=p_syn, mode=mode)
    cam = focus_camera(scan.xyz, res.mask, distance=30.0)
    images = [render_points(scan.xyz, prediction_colors(labels, split), cam, point_size=3.0,
                            **RENDER_SIZE),
              render_points(res.points[:, :3], prediction_colors(res.labels, split), cam,
                            point_size=3.0, **RENDER_SIZE)]
    legend = prediction_legend([labels, res.labels], split)
    fig = panels(images, ["before: training labels (novel class void = light grey)",
                          f"after: {res.scales.size} car(s) rescaled -> unknown (pink)"],
                 legend=legend)
    return fig, res.scales
