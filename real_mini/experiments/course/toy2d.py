"""Notebook 3's 2-D toy: REAL's head, L_cal and L_syn where they can be drawn.

Each sample is one *object*, described by two numbers, the log of its length
and of its height: three old classes (car, person, pole) and a never-seen one
(bus: longer and higher than a car, like the KITTI world's other-vehicle).
The network is a two-layer MLP feeding the very
:class:`~real_mini.model.head.RealHead` the LiDAR model uses, trained with the
library's losses (:func:`~real_mini.training.losses.closed_loss`,
:func:`~real_mini.training.losses.oseg_loss`). Unknown-object synthesis
resizes cars by the factors of Sec. 4.2
(:data:`~real_mini.training.synthesis.SHRINK`, :data:`~real_mini.training.synthesis.GROW`);
in log-size space a resize is a shift along the diagonal, which is why grown
cars land where buses are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from torch import nn
from torch.nn import functional as F

from real_mini.data.taxonomy import UNKNOWN, UNKNOWN_RGB
from real_mini.evaluation.metrics import open_set_metrics
from real_mini.model.head import RealHead
from real_mini.training.losses import closed_loss, oseg_loss
from real_mini.training.synthesis import GROW, SHRINK

#: the toy M_o's redundancy classifiers, and the share of cars resized per step (Sec. 4.2)
NUM_REDUNDANT = 2
P_SYN = 0.5

#: model ids as in the LiDAR model: 0 = unknown, 1..3 = the old classes.
CLASS_NAMES = ("unknown", "car", "person", "pole")
#: typical (length, height) in metres of each class; "bus" is never seen in training.
SIZES = {1: (4.3, 1.5), 2: (0.6, 1.75), 3: (0.3, 5.0), "bus": (11.0, 3.2)}
OLD_RGB = ((100, 150, 245), (250, 60, 30), (150, 120, 90))
EXTENT = (np.log(0.08), np.log(40.0), np.log(0.2), np.log(16.0))  # log-size plot window
SYN_CLASS = 1  # K_syn = {car}, as on SemanticKITTI


@dataclass
class ToyData:
    xy: np.ndarray  # (N, 2) float32: log length, log height
    labels: np.ndarray  # (N,) model ids 1..3, or UNKNOWN for the never-seen bus

    @property
    def novel(self) -> np.ndarray:
        return self.labels == UNKNOWN


def make_toy(per_class: int = 200, novel: int = 0, spread: float = 0.15, seed: int = 0,
             novel_size: tuple[float, float] = SIZES["bus"]) -> ToyData:
    """``per_class`` objects of each old class around its typical size (log-normal,
    ``spread`` in log units), and ``novel`` never-seen objects of typical
    ``novel_size`` (length, height in m; a bus by default; test data only)."""
    rng = np.random.default_rng(seed)
    xy, labels = [], []
    for cls, n in [(c, per_class) for c in (1, 2, 3)] + [("bus", novel)]:
        size = novel_size if cls == "bus" else SIZES[cls]
        xy.append(np.log(size) + rng.normal(0, spread, (n, 2)))
        labels.append(np.full(n, UNKNOWN if cls == "bus" else cls))
    return ToyData(np.concatenate(xy).astype(np.float32), np.concatenate(labels))


def resize_objects(data: ToyData, rng: np.random.Generator, p_syn: float = P_SYN
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sec. 4.2 on the toy: each car is picked with probability ``p_syn`` and resized by
    a factor from U[0.25, 0.5] or U[1.5, 3] (each range with probability 1/2); it becomes
    unknown. Returns (xy, labels, synthesized mask), like
    :func:`~real_mini.training.synthesis.synthesize_unknowns` does for a scan."""
    mask = (data.labels == SYN_CLASS) & (rng.random(len(data.labels)) < p_syn)
    k = int(mask.sum())
    grow = rng.random(k) < 0.5
    scale = np.where(grow, rng.uniform(*GROW, k), rng.uniform(*SHRINK, k))
    xy, labels = data.xy.copy(), data.labels.copy()
    xy[mask] += np.log(scale)[:, None].astype(np.float32)
    labels[mask] = UNKNOWN
    return xy, labels, mask


class ToyNet(nn.Module):
    """f(P): a two-layer MLP on (x, y); then the REAL head (Eq. 2)."""

    def __init__(self, num_redundant: int = 0, hidden: int = 64, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.features = nn.Sequential(nn.Linear(2, hidden), nn.ReLU(),
                                      nn.Linear(hidden, hidden), nn.ReLU())
        self.head = RealHead(hidden, num_classes=3, num_redundant=num_redundant)

    def forward(self, xy: torch.Tensor):
        return self.head(self.features(xy))

    def with_redundant(self, num_redundant: int, seed: int = 0) -> ToyNet:
        """M_o from M_c: every weight copied, ``num_redundant`` fresh RCs (Sec. 4.1)."""
        m = ToyNet(num_redundant, self.head.normal.in_features, seed)
        m.features.load_state_dict(self.features.state_dict())
        m.head.normal.load_state_dict(self.head.normal.state_dict())
        return m


def train_closed(data: ToyData, steps: int = 400, lr: float = 1e-2, seed: int = 0) -> ToyNet:
    """M_c: cross-entropy on the normal classifiers only (Eq. 1)."""
    model = ToyNet(0, seed=seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    xy, target = torch.from_numpy(data.xy), torch.from_numpy(data.labels)
    for _ in range(steps):
        loss, _ = closed_loss(model(xy).normal, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


def train_open(m_c: ToyNet, data: ToyData, synthesis: bool = True,
               num_redundant: int = NUM_REDUNDANT, lambda_cal: float = 0.1,
               lambda_syn: float = 1.0, p_syn: float = P_SYN,
               steps: int = 400, lr: float = 5e-3, seed: int = 0) -> ToyNet:
    """M_o: fine-tune all of M_c with Eq. 8, L_cal + λ_syn·L_syn.

    Every step draws new synthesized unknowns (:func:`resize_objects`);
    ``synthesis=False`` trains with L_cal alone (Tab. 2, row 2).
    """
    model = m_c.with_redundant(num_redundant, seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        xy, labels, syn = data.xy, data.labels, np.zeros(len(data.labels), bool)
        if synthesis:
            xy, labels, syn = resize_objects(data, rng, p_syn)
        out = model(torch.from_numpy(xy))
        loss, _ = oseg_loss(model.head.logits_open(out), torch.from_numpy(labels),
                            torch.from_numpy(syn), lambda_cal, lambda_syn)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


@torch.no_grad()
def scores(model: ToyNet, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(prediction, unknown score) per sample. M_c: argmax g_nm and 1 - max softmax (MSP);
    M_o: argmax of Eq. 2 (0 = unknown) and the softmax probability of its unknown column."""
    out = model(torch.from_numpy(np.asarray(xy, np.float32)))
    if out.redundant is None:
        p = F.softmax(out.normal, 1)
        return p.argmax(1).numpy() + 1, 1.0 - p.max(1).values.numpy()
    p = F.softmax(model.head.logits_open(out), 1)
    return p.argmax(1).numpy(), p[:, UNKNOWN].numpy()


def auroc(model: ToyNet, test: ToyData) -> float:
    """AUROC (in %) of the unknown score, buses positive, old objects negative."""
    return 100 * open_set_metrics(test.novel, scores(model, test.xy)[1])["auroc"]


def _size_axes(ax, log_ticks: list[float]) -> None:
    ax.set_xlim(EXTENT[0], EXTENT[1])
    ax.set_ylim(EXTENT[2], EXTENT[3])
    ticks = [t for t in log_ticks if EXTENT[0] <= np.log(t) <= EXTENT[1]]
    ax.set_xticks(np.log(ticks), [f"{t:g}" for t in ticks], fontsize=8)
    ticks = [t for t in log_ticks if EXTENT[2] <= np.log(t) <= EXTENT[3]]
    ax.set_yticks(np.log(ticks), [f"{t:g}" for t in ticks], fontsize=8)
    ax.set_xlabel("length (m, log scale)", fontsize=8)
    ax.set_ylabel("height (m)", fontsize=8)


def regions_figure(models: dict[str, ToyNet], train: ToyData, test: ToyData,
                   synthesized: np.ndarray | None = None, resolution: int = 240) -> Figure:
    """One column per model. Top: what it predicts everywhere (unknown = pink);
    bottom: its unknown score. Dots: the training objects; pink-rimmed black dots: the
    never-seen buses of ``test``; pink crosses (last column): ``synthesized`` objects."""
    gx, gy = np.meshgrid(np.linspace(EXTENT[0], EXTENT[1], resolution),
                         np.linspace(EXTENT[2], EXTENT[3], resolution))
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    fig = Figure(figsize=(4.0 * len(models), 7.2), layout="constrained")
    axes = fig.subplots(2, len(models), squeeze=False)
    palette = [np.asarray(UNKNOWN_RGB) / 255] + [np.asarray(c) / 255 for c in OLD_RGB]
    regions = ListedColormap(palette)
    pink = ListedColormap(np.linspace([1, 1, 1], palette[0], 256))
    for col, (title, model) in enumerate(models.items()):
        pred, score = scores(model, grid)
        top, bottom = axes[0, col], axes[1, col]
        top.imshow(pred.reshape(gx.shape), origin="lower", extent=EXTENT, cmap=regions,
                   vmin=0, vmax=3, alpha=0.35, aspect="auto", interpolation="nearest")
        im = bottom.imshow(score.reshape(gx.shape), origin="lower", extent=EXTENT, cmap=pink,
                           vmin=0, vmax=1, aspect="auto")
        for ax in (top, bottom):
            for c in (1, 2, 3):
                m = train.labels == c
                ax.scatter(*train.xy[m].T, s=4, color=palette[c],
                           label=CLASS_NAMES[c] if ax is top and col == 0 else None)
            ax.scatter(*test.xy[test.novel].T, s=14, facecolors="black",
                       edgecolors=palette[0], linewidths=0.8,
                       label="never seen" if ax is top and col == 0 else None)
            if synthesized is not None and col == len(models) - 1 and ax is top:
                ax.scatter(*synthesized.T, s=10, marker="x", color=palette[0],
                           linewidths=0.8, label="resized cars (L_syn)")
                ax.legend(loc="upper left", fontsize=8)
            _size_axes(ax, [0.1, 0.25, 0.5, 1, 2, 4, 8, 16, 32])
        kind = "argmax g_nm" if model.head.redundant is None else "argmax of Eq. 2"
        top.set_title(f"{title}\nprediction ({kind})", fontsize=10)
        bottom.set_title(f"unknown score: AUROC {auroc(model, test):.1f} %", fontsize=10)
    axes[0, 0].legend(loc="upper left", fontsize=8, markerscale=2)
    fig.colorbar(im, ax=axes[1, :].tolist(), shrink=0.8, label="unknown score")
    return fig


__all__ = ["CLASS_NAMES", "SIZES", "ToyData", "ToyNet", "auroc", "make_toy", "regions_figure",
           "resize_objects", "scores", "train_closed", "train_open"]
