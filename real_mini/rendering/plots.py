"""Matplotlib plots of the OSeg experiments: score histograms (Fig. 3), PR / ROC
curves (Tab. 1 methods) and hyper-parameter sweeps (Fig. 5). Agg canvas only."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from real_mini.evaluation.metrics import binary_curve
from real_mini.evaluation.scores import SCORES


def _display(method: str) -> str:
    return SCORES[method].display if method in SCORES else method


def _figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def score_histograms(
    scores: Mapping[str, tuple[np.ndarray, np.ndarray]], bins: int = 40
) -> Figure:
    """Fig. 3: per method, the unknown score of old-class vs novel points (densities)."""
    fig = _figure(4.2 * len(scores), 3.4)
    axes = fig.subplots(1, len(scores), squeeze=False)[0]
    for ax, (method, (is_unknown, s)) in zip(axes, scores.items(), strict=True):
        lo, hi = float(np.min(s)), float(np.max(s))
        edges = np.linspace(lo, hi if hi > lo else lo + 1, bins + 1)
        ax.hist(s[~is_unknown], edges, density=True, alpha=0.6, color="tab:blue",
                label="old classes")
        ax.hist(s[is_unknown], edges, density=True, alpha=0.6, color="deeppink",
                label="novel (unknown)")
        ax.set_title(f"({chr(97 + list(scores).index(method))}) {_display(method)}")
        ax.set_xlabel("score of the unknown class")
        ax.set_ylabel("density")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def pr_roc_curves(scores: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> Figure:
    """PR and ROC curves of each method (unknown = positive)."""
    fig = _figure(9.0, 3.8)
    ax_pr, ax_roc = fig.subplots(1, 2)
    for method, (is_unknown, s) in scores.items():
        tp, fp, _ = binary_curve(is_unknown, s)
        n_pos, n_neg = max(int(is_unknown.sum()), 1), max(int((~is_unknown).sum()), 1)
        name = _display(method)
        ax_pr.plot(np.r_[0, tp / n_pos], np.r_[1, tp / (tp + fp)], label=name)
        ax_roc.plot(np.r_[0, fp / n_neg], np.r_[0, tp / n_pos], label=name)
    ax_pr.set(xlabel="recall", ylabel="precision", title="precision-recall", xlim=(0, 1),
              ylim=(0, 1.02))
    ax_roc.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    ax_roc.set(xlabel="false positive rate", ylabel="true positive rate", title="ROC",
               xlim=(0, 1), ylim=(0, 1.02))
    ax_pr.legend(fontsize=8)
    fig.tight_layout()
    return fig


def sweep_plot(sweeps: Mapping[str, Sequence[tuple[float, dict]]]) -> Figure:
    """Fig. 5: AUPR, AUROC and mIoU_old against each swept hyper-parameter."""
    fig = _figure(4.0 * len(sweeps), 3.4)
    axes = fig.subplots(1, len(sweeps), squeeze=False)[0]
    for ax, (param, rows) in zip(axes, sweeps.items(), strict=True):
        rows = sorted(rows, key=lambda r: r[0])
        x = [r[0] for r in rows]
        for key, style in (("aupr", "o-"), ("auroc", "s-"), ("miou_old", "^-")):
            ax.plot(range(len(x)), [r[1][key] for r in rows], style, label=key.upper()
                    .replace("MIOU_OLD", "mIoU_old"))
        ax.set_xticks(range(len(x)), [f"{v:g}" for v in x])
        ax.set_xlabel(param)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("%")
    # one legend under the panels: inside a panel it covered a curve
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig
